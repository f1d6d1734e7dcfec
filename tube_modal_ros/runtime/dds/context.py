"""Process-wide entry of the Cyclone DDS runtime: contexts, domains and name rules.

A :class:`Context` owns one DDS domain participant (as a ROS 2 context does since Humble),
the parsed ``--ros-args``, a guard condition that wakes executors and the participant's
``ros_discovery_info`` writer (:mod:`.graph`). ``ROS_DOMAIN_ID`` selects the domain
(Cyclone itself does not read it).

Discovery is configured as rmw_cyclonedds_cpp configures it (:func:`discovery_config`):
``ROS_LOCALHOST_ONLY=1`` (Humble and later), ``ROS_AUTOMATIC_DISCOVERY_RANGE`` and
``ROS_STATIC_PEERS`` (Iron and later) give the same Cyclone configuration fragments, followed
by ``CYCLONEDDS_URI``. Where none of these is set, all traffic stays on the loopback interface
without multicast, with the local host as the only peer. ``TUBE_MODAL_DDS_INTERFACE`` names
the one interface to use instead, multicast on (:mod:`.network`), to reach other hosts.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import weakref
from collections.abc import Mapping
from typing import Any

from cyclonedds.core import DDSException, GuardCondition
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.qos import Policy, Qos

from ...errors import ConfigError, InterfaceError
from ..distro import ros_distro
from ..parameters import RosArguments, parse_ros_arguments
from .graph import ENCLAVE_USER_DATA, GraphInfo
from .network import INTERFACE_ENV, interface_config

__all__ = [
    "LOOPBACK_CONFIG",
    "Context",
    "default_context",
    "discovery_config",
    "expand_topic_name",
    "init",
    "ok",
    "shutdown",
    "validate_node_name",
]

MAX_DOMAIN_ID = 232

# A receive buffer of up to 4 MiB (what Linux allows by default) holds about 0.2 s of a
# 1 MHz five-section stream, so a briefly descheduled reader (a bag recorder writing
# sqlite3) asks for retransmission while the writer still has the blocks.
LOOPBACK_CONFIG = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <MaxMessageSize>65000B</MaxMessageSize>
      <FragmentSize>63000B</FragmentSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>{max_participants}</MaxAutoParticipantIndex>
      <Peers><Peer address="localhost"/></Peers>
    </Discovery>
    <Internal>
      <SocketReceiveBufferSize min="default" max="4MiB"/>
      <Watermarks><WhcHigh>{whc_high}</WhcHigh></Watermarks>
    </Internal>
  </Domain>
</CycloneDDS>
"""

# Cyclone lets a process create a domain once; every context on that domain shares it.
_domains: dict[int, Domain] = {}
_domains_lock = threading.Lock()

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


_RANGES = ("OFF", "LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")


def discovery_config(environ: dict[str, str] | None = None, distro: str | None = None) -> str:
    """Cyclone DDS configuration of a domain, from the environment as rmw_cyclonedds_cpp.

    Returns the configuration text (XML fragments and ``CYCLONEDDS_URI``, comma separated);
    ``""`` means Cyclone's own defaults. Humble's ``ROS_LOCALHOST_ONLY=1`` and a
    ``LOCALHOST`` discovery range without static peers give the loopback configuration:
    rmw_cyclonedds_cpp names only the interface 127.0.0.1 (Humble), and the Cyclone DDS 0.10
    under it finds ``lo`` unable to multicast and falls back to unicast to localhost with
    participant indices; the Cyclone DDS 11 of this runtime would multicast on ``lo``, so it
    is told the same explicitly.
    """
    env = dict(os.environ if environ is None else environ)
    distro = distro or ros_distro()
    uri = env.get("CYCLONEDDS_URI", "")
    localhost_only = env.get("ROS_LOCALHOST_ONLY", "").strip()
    range_text = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip()
    peers_text = env.get("ROS_STATIC_PEERS", "").strip()
    interface = env.get(INTERFACE_ENV, "").strip()
    if interface:
        if localhost_only == "1" or range_text.upper() == "LOCALHOST":
            setting = "ROS_LOCALHOST_ONLY=1" if localhost_only == "1" else "LOCALHOST"
            message = (
                f"{INTERFACE_ENV}={interface} (another host's reach) contradicts {setting} "
                "(this host only): unset one of them"
            )
            raise ConfigError(message)
        config = interface_config(interface, env)
        if uri and _file_text(uri) != config:
            message = (
                f"{INTERFACE_ENV}={interface} and CYCLONEDDS_URI={uri} both configure the "
                "network: give one (the file of tube-modal dds-config names the interface)"
            )
            raise ConfigError(message)
        return config
    loopback = LOOPBACK_CONFIG.format(
        max_participants=max_participant_index(env, distro),
        whc_high=env.get("TUBE_MODAL_WHC_HIGH", "8MB"),
    )
    if distro == "humble":
        if localhost_only == "1":
            return loopback + ("," + uri if uri else "")
        return uri if (localhost_only or uri) else loopback
    if localhost_only == "1":
        range_text, peers_text = "LOCALHOST", ""
    if range_text.upper() == "LOCALHOST" and not peers_text:
        # rmw_cyclonedds_cpp turns multicast off and names localhost as the peer but keeps
        # the first non-loopback interface; Cyclone DDS 11 on that interface does not take
        # the SPDP of a Cyclone DDS 0.10 participant sent over loopback, so this side binds
        # to loopback, which reaches the same participants.
        return loopback + ("," + uri if uri else "")
    if range_text or peers_text or localhost_only or uri:
        return _range_config(range_text or "SUBNET", peers_text) + uri
    return loopback


def _file_text(uri: str) -> str:
    """The text of a ``file://`` configuration, ``""`` for anything else."""
    if not uri.startswith("file://"):
        return ""
    try:
        with open(uri.removeprefix("file://"), encoding="utf-8") as handle:
            return handle.read()
    except OSError:
        return ""


def max_participant_index(environ: Any = None, distro: str | None = None) -> int:
    """The largest participant index this runtime takes on loopback.

    ``TUBE_MODAL_MAX_PARTICIPANTS`` if set; else 8 under Humble with ``ROS_LOCALHOST_ONLY=1``,
    where Humble's rmw_cyclonedds (Cyclone DDS 0.10) sends discovery only to the ports of
    indices 0-8: a participant at 9 or above would be seen but never called, so it is
    refused at start instead. Otherwise 32.
    """
    env = os.environ if environ is None else environ
    text = env.get("TUBE_MODAL_MAX_PARTICIPANTS", "").strip()
    if text:
        return int(text)
    humble = (distro or ros_distro()) == "humble"
    return 8 if humble and env.get("ROS_LOCALHOST_ONLY", "").strip() == "1" else 32


def _range_config(range_text: str, peers_text: str) -> str:
    kind = range_text.upper()
    if kind not in _RANGES:
        kind = "LOCALHOST"  # rcl warns and assumes localhost only
    peers = [p.strip() for p in peers_text.split(";") if p.strip()]
    localhost = kind == "LOCALHOST"
    static = kind in ("LOCALHOST", "SUBNET")
    no_multicast = kind in ("LOCALHOST", "OFF")
    if not (localhost or static or no_multicast):
        return ""
    config = "<CycloneDDS><Domain>"
    if no_multicast:
        config += "<General><AllowMulticast>false</AllowMulticast></General>"
    if no_multicast and not localhost and not static:
        config += (
            "<Discovery><ParticipantIndex>none</ParticipantIndex>"
            f"<Tag>ros_discovery_off_{os.getpid()}</Tag>"
        )
    else:
        config += (
            "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
            "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
        )
    listed = (["localhost"] if localhost else []) + (peers if static else [])
    if listed:
        config += "<Peers>" + "".join(f'<Peer address="{p}"/>' for p in listed) + "</Peers>"
    return config + "</Discovery></Domain></CycloneDDS>,"


def _domain(domain_id: int) -> Domain | None:
    config = discovery_config()
    if not config:
        return None
    with _domains_lock:
        if domain_id not in _domains:
            _domains[domain_id] = Domain(domain_id, config)
        return _domains[domain_id]


def validate_node_name(name: str) -> str:
    """Return ``name`` if it is a valid ROS 2 node name, else raise :class:`InterfaceError`."""
    if not _NAME.fullmatch(name):
        message = (
            f"invalid node name {name!r}: use letters, digits and '_', not starting with a digit"
        )
        raise InterfaceError(message)
    return name


def normalize_namespace(namespace: str | None) -> str:
    """ROS 2 namespace with one leading slash and none trailing (``""`` -> ``/``)."""
    text = (namespace or "").strip()
    tokens = [token for token in text.split("/") if token]
    for token in tokens:
        if not _NAME.fullmatch(token):
            message = f"invalid namespace {namespace!r}: token {token!r} is not a ROS 2 name"
            raise InterfaceError(message)
    return "/" + "/".join(tokens)


def expand_topic_name(name: str, node_name: str, namespace: str) -> str:
    """Fully qualified ROS 2 name of a topic or service (``name``, ``/name``, ``~/name``)."""
    if name.startswith("~"):
        base = namespace.rstrip("/") + "/" + node_name
        name = base + name[1:]
    elif not name.startswith("/"):
        name = namespace.rstrip("/") + "/" + name
    tokens = [token for token in name.split("/") if token]
    if not tokens or any(not _NAME.fullmatch(token) for token in tokens):
        message = f"invalid topic or service name {name!r}"
        raise InterfaceError(message)
    return "/" + "/".join(tokens)


_SECURITY_WARNED = threading.Event()


def check_security(environ: Mapping[str, str] | None = None) -> None:
    """What ``ROS_SECURITY_ENABLE`` asks of this runtime, read as rcl reads it (``true``
    turns security on; ``ROS_SECURITY_STRATEGY`` ``Enforce``, else permissive). Its Cyclone
    DDS (the PyPI wheel) has no DDS Security: under ``Enforce`` it refuses to start rather
    than join unsecured; under ``Permissive`` it says so once and runs unsecured.

    :raises InterfaceError: security enabled and enforced.
    """
    env = os.environ if environ is None else environ
    if env.get("ROS_SECURITY_ENABLE", "") != "true":
        return
    why = (
        "this runtime's Cyclone DDS (the cyclonedds wheel from PyPI) has no DDS Security "
        "plugins, so it cannot authenticate or encrypt"
    )
    if env.get("ROS_SECURITY_STRATEGY", "") == "Enforce":
        message = (
            f"ROS_SECURITY_ENABLE=true with ROS_SECURITY_STRATEGY=Enforce: {why}; run the "
            "node under rclpy on a ROS 2 with security (ros2 run, with its enclave), or unset "
            "ROS_SECURITY_ENABLE"
        )
        raise InterfaceError(message)
    if not _SECURITY_WARNED.is_set():
        _SECURITY_WARNED.set()
        sys.stderr.write(
            f"[WARN] [tube_modal_ros.runtime]: ROS_SECURITY_ENABLE=true, strategy "
            f"Permissive: {why}; the node runs unsecured\n"
        )


class Context:
    """State of one ROS 2 context: arguments, domain participant, wake-up condition."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._ok = False
        self._participant: DomainParticipant | None = None
        self._guard: GuardCondition | None = None
        self._domain: Domain | None = None
        # Strong references: a node whose constructor failed half way is still destroyed at
        # shutdown, so none of its DDS entities outlives the participant (see shutdown).
        self._nodes: list[Any] = []
        self._executors: weakref.WeakSet[Any] = weakref.WeakSet()
        self._topics: dict[str, Any] = {}
        self._graph: GraphInfo | None = None
        self._csid = 0
        self.distro = ros_distro()
        self.domain_id = 0
        self.ros_arguments = RosArguments()
        self.remaining_arguments: list[str] = []
        self.generation = 0
        # Set by a signal handler: a write blocked on a slow reader gives up at once.
        self.interrupted = threading.Event()

    def init(self, args: list[str] | None = None, *, domain_id: int | None = None) -> None:
        """Start the context; ``args`` may hold a ``--ros-args`` section."""
        with self._lock:
            if self._ok:
                message = "context is already initialised"
                raise InterfaceError(message)
            self.ros_arguments, self.remaining_arguments = parse_ros_arguments(args)
            check_security()
            discovery_config()  # a bad interface or setting stops the start, with its reason
            self.distro = ros_distro()
            if domain_id is None:
                text = os.environ.get("ROS_DOMAIN_ID", "0").strip() or "0"
                try:
                    domain_id = int(text)
                except ValueError:
                    message = f"ROS_DOMAIN_ID={text!r} is not an integer"
                    raise ConfigError(message) from None
            if not 0 <= domain_id <= MAX_DOMAIN_ID:
                message = (
                    f"domain id {domain_id} is outside the allowed range [0, {MAX_DOMAIN_ID}]"
                )
                raise ConfigError(message)
            self.domain_id = domain_id
            self._ok = True

    def ok(self) -> bool:
        """True between :meth:`init` and :meth:`shutdown`."""
        return self._ok

    def interrupt(self) -> None:
        """Let every write that waits for a slow reader give up (SIGINT, SIGTERM)."""
        self.interrupted.set()
        self.wake()

    @property
    def participant(self) -> DomainParticipant:
        """The domain participant, created on first use."""
        with self._lock:
            if not self._ok:
                message = "context is not initialised (call init() first) or was shut down"
                raise InterfaceError(message)
            if self._participant is None:
                try:
                    self._domain = _domain(self.domain_id)
                    self._participant = DomainParticipant(
                        self.domain_id, qos=Qos(Policy.Userdata(data=ENCLAVE_USER_DATA))
                    )
                except DDSException as exc:
                    if os.environ.get(INTERFACE_ENV, "").strip():
                        message = (
                            f"cannot join DDS domain {self.domain_id} ({exc}) on interface "
                            f"{os.environ[INTERFACE_ENV]}: Cyclone DDS's own line above says why"
                        )
                        raise InterfaceError(message) from exc
                    limit = max_participant_index()
                    message = (
                        f"cannot join DDS domain {self.domain_id} ({exc}): on loopback without "
                        f"multicast each process takes a participant index, at most "
                        f"{limit + 1} per domain (TUBE_MODAL_MAX_PARTICIPANTS={limit}); "
                        "stop other processes on the domain or raise the limit on every one"
                    )
                    raise InterfaceError(message) from exc
                self._guard = GuardCondition(self._participant)
                self._graph = GraphInfo(
                    self._participant, self.topic, self.distro, self.type_hash_user_data
                )
            return self._participant

    def type_hash_user_data(self, typename: str) -> str:
        """``typehash=RIHS01_...;`` for an endpoint of ``typename``, as rmw_cyclonedds_cpp
        writes it from Iron on; empty under Humble, whose tools know no type hashes."""
        if self.distro == "humble":
            return ""
        from ..interfaces import type_descriptions

        return f"typehash={type_descriptions.type_hash(typename)};"

    def next_client_service_id(self) -> bytes:
        """A new 16-byte client/service id: GUID prefix of the participant and a counter."""
        with self._lock:
            self._csid += 1
            prefix = self.participant.guid.bytes[:12]
            return prefix + self._csid.to_bytes(4, "big")

    def graph_nodes(self) -> list[tuple[str, str, list[bytes], list[bytes]]]:
        """Every node on the domain as ``ros_discovery_info`` announces them
        (:meth:`.graph.GraphInfo.nodes`)."""
        self.participant  # noqa: B018 - creates the participant and the graph on first use
        graph = self._graph
        return [] if graph is None else graph.nodes()

    def publish_graph(self) -> None:
        """Write ``ros_discovery_info`` with every live node of this context."""
        with self._lock:
            graph = self._graph
            if graph is None or not self._ok:
                return
            nodes = [node.graph_entry() for node in list(self._nodes)]
            graph.publish([entry for entry in nodes if entry is not None])

    @property
    def guard(self) -> GuardCondition:
        """Guard condition that executors wait on beside their readers."""
        _ = self.participant
        assert self._guard is not None
        return self._guard

    def topic(self, name: str, data_type: type) -> Any:
        """The DDS topic ``name`` of ``data_type`` (one object per participant and name)."""
        from cyclonedds.topic import Topic

        with self._lock:
            known = self._topics.get(name)
            if known is not None:
                if known.data_type is not data_type:
                    message = (
                        f"topic {name!r} already has type {known.data_type.__idl_typename__}, "
                        f"not {data_type.__idl_typename__}"  # type: ignore[attr-defined]
                    )
                    raise InterfaceError(message)
                return known
            topic: Any = Topic(self.participant, name, data_type)
            self._topics[name] = topic
            return topic

    def register_executor(self, executor: Any) -> None:
        """Track ``executor`` so that shutdown waits for its running spin and callbacks."""
        self._executors.add(executor)

    def register_node(self, node: Any) -> None:
        """Track ``node`` so that shutdown destroys it."""
        if node not in self._nodes:
            self._nodes.append(node)
        self.changed()

    def changed(self) -> None:
        """Note that endpoints were added or removed and wake the executors."""
        self.generation += 1
        self.wake()

    def wake(self) -> None:
        """Wake every executor waiting on this context."""
        guard = self._guard
        if guard is not None:
            guard.set(True)

    def shutdown(self) -> None:
        """Destroy every node of the context and release the participant."""
        with self._lock:
            if not self._ok:
                return
            self._ok = False
            self.wake()
        # Endpoints are deleted only once no executor is inside a wait or a callback.
        for executor in list(self._executors):
            executor.quiesce(2.0)
        # Every entity is deleted through its own Python object before the participant:
        # an object left to the garbage collector would later delete its handle again, and
        # Cyclone may have given that handle to a new entity by then.
        for executor in list(self._executors):
            executor.release()
        with self._lock:
            for node in list(self._nodes):
                node.destroy_node()
            self._nodes.clear()
            graph, self._graph = self._graph, None
            if graph is not None:
                graph.destroy()
            for topic in self._topics.values():
                topic.__del__()
            self._topics.clear()
            participant, self._participant = self._participant, None
            guard, self._guard = self._guard, None
            for entity in (guard, participant):
                if entity is not None:
                    entity.__del__()


_default = Context()


def default_context() -> Context:
    """The process's default context, as rclpy's."""
    return _default


def init(
    args: list[str] | None = None,
    *,
    context: Context | None = None,
    domain_id: int | None = None,
) -> Context:
    """Initialise ``context`` (the default one if none) and return it.

    ``args=None`` reads the process's command line, as ``rclpy.init`` does.
    """
    if args is None:
        args = sys.argv[1:]
    target = context if context is not None else _default
    if target is _default and not target.ok() and target.generation:
        target.__init__()  # type: ignore[misc]
    target.init(args, domain_id=domain_id)
    return target


def ok(*, context: Context | None = None) -> bool:
    """True while ``context`` (default one if none) is initialised."""
    return (context if context is not None else _default).ok()


def shutdown(*, context: Context | None = None) -> None:
    """Shut ``context`` (default one if none) down."""
    (context if context is not None else _default).shutdown()

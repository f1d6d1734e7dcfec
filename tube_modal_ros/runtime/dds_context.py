"""Process-wide entry of the Cyclone DDS runtime: contexts, domains and name rules.

A :class:`Context` owns one DDS domain participant (as a ROS 2 context does since Humble),
the parsed ``--ros-args`` and a guard condition that wakes executors. Unless the user sets
``CYCLONEDDS_URI``, the domain is created from a generated configuration that keeps all
traffic on the loopback interface without multicast, with the local host as the only peer.
``ROS_DOMAIN_ID`` selects the domain (Cyclone itself does not read it).
"""

from __future__ import annotations

import os
import re
import sys
import threading
import weakref
from typing import Any

from cyclonedds.core import GuardCondition
from cyclonedds.domain import Domain, DomainParticipant

from ..errors import ConfigError, InterfaceError
from .parameters import RosArguments, parse_ros_arguments

__all__ = [
    "LOOPBACK_CONFIG",
    "Context",
    "default_context",
    "expand_topic_name",
    "init",
    "ok",
    "shutdown",
    "validate_node_name",
]

MAX_DOMAIN_ID = 232

LOOPBACK_CONFIG = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>{max_participants}</MaxAutoParticipantIndex>
      <Peers><Peer address="localhost"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
"""

# Cyclone lets a process create a domain once; every context on that domain shares it.
_domains: dict[int, Domain] = {}
_domains_lock = threading.Lock()

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _domain(domain_id: int) -> Domain | None:
    if os.environ.get("CYCLONEDDS_URI"):
        return None
    with _domains_lock:
        if domain_id not in _domains:
            config = LOOPBACK_CONFIG.format(
                max_participants=int(os.environ.get("TUBE_MODAL_MAX_PARTICIPANTS", "32"))
            )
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


class Context:
    """State of one ROS 2 context: arguments, domain participant, wake-up condition."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._ok = False
        self._participant: DomainParticipant | None = None
        self._guard: GuardCondition | None = None
        self._domain: Domain | None = None
        self._nodes: weakref.WeakSet[Any] = weakref.WeakSet()
        self._executors: weakref.WeakSet[Any] = weakref.WeakSet()
        self._topics: dict[str, Any] = {}
        self.domain_id = 0
        self.ros_arguments = RosArguments()
        self.remaining_arguments: list[str] = []
        self.generation = 0

    def init(self, args: list[str] | None = None, *, domain_id: int | None = None) -> None:
        """Start the context; ``args`` may hold a ``--ros-args`` section."""
        with self._lock:
            if self._ok:
                message = "context is already initialised"
                raise InterfaceError(message)
            self.ros_arguments, self.remaining_arguments = parse_ros_arguments(args)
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

    @property
    def participant(self) -> DomainParticipant:
        """The domain participant, created on first use."""
        with self._lock:
            if not self._ok:
                message = "context is not initialised (call init() first) or was shut down"
                raise InterfaceError(message)
            if self._participant is None:
                self._domain = _domain(self.domain_id)
                self._participant = DomainParticipant(self.domain_id)
                self._guard = GuardCondition(self._participant)
            return self._participant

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
        self._nodes.add(node)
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
        with self._lock:
            for node in list(self._nodes):
                node.destroy_node()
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

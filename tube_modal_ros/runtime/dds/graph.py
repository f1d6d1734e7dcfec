"""The ROS 2 graph protocol of the Cyclone DDS runtime: ``ros_discovery_info`` and ids.

ROS 2 tools learn which nodes exist, and which readers and writers belong to which node,
from two things that rmw_cyclonedds_cpp writes and that this module writes the same way:

- the participant's user data ``enclave=/;`` (a participant without it is not a ROS one);
- a latched ``rmw_dds_common/msg/ParticipantEntitiesInfo`` on the DDS topic
  ``ros_discovery_info`` (no ``rt/`` prefix; reliable, transient local, keep last 1), listing
  every node of the participant with the GUIDs of its readers and writers as ``Gid``
  (24 bytes on Humble, 16 from Iron on; :mod:`.distro`).

Service endpoints carry ``clientid=<id>;`` / ``serviceid=<id>;`` in their user data: 16 bytes,
the participant's GUID prefix and a big-endian counter, written as rmw_cyclonedds_cpp's
``csid_to_string`` does (hex, dot separated, the first byte padded to two characters). A
server answers a request once it has matched the reply reader whose id equals that of the
request's writer.
"""

from __future__ import annotations

import dataclasses
import threading
import uuid
from typing import Any

from cyclonedds.idl import make_idl_struct
from cyclonedds.idl import types as _idl_types
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy
from cyclonedds.sub import DataReader

from ..distro import gid_size
from .qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, to_cyclone

__all__ = [
    "ENCLAVE_USER_DATA",
    "GraphInfo",
    "csid_to_string",
    "gid_bytes",
    "matched",
    "user_data_value",
]

idl: Any = _idl_types

ENCLAVE_USER_DATA = b"enclave=/;"
DISCOVERY_TOPIC = "ros_discovery_info"
DISCOVERY_TYPE = "rmw_dds_common/msg/ParticipantEntitiesInfo"
_MATCH_TRIES = 20


def matched(endpoint: Any) -> list[int]:
    """The handles of the endpoints matched with a ``DataReader`` (its writers) or a
    ``DataWriter`` (its readers). cyclonedds asks the number, then the list: a match made
    in between makes it index past its buffer (``IndexError``), and then it is asked again."""
    get = (
        endpoint.get_matched_subscriptions
        if isinstance(endpoint, DataWriter)
        else endpoint.get_matched_publications
    )
    for _ in range(_MATCH_TRIES - 1):
        try:
            return list(get())
        except IndexError:
            continue
    return list(get())


def csid_to_string(data: bytes) -> str:
    """rmw_cyclonedds_cpp's text form of a client or service id."""
    return f"{data[0]:2x}" + "".join(f".{b:x}" for b in data[1:])


def user_data_value(qos: Any, key: str) -> str | None:
    """The value of ``key=value;`` in an endpoint's user data, if present."""
    try:
        raw = qos[Policy.Userdata].data
    except (KeyError, AttributeError, TypeError):
        return None
    text = bytes(raw or b"").decode("utf-8", "replace")
    for item in text.split(";"):
        name, sep, value = item.partition("=")
        if sep and name == key:
            return value
    return None


def gid_bytes(guid: uuid.UUID, size: int) -> list[int]:
    """A DDS GUID as the ``data`` of ``rmw_dds_common/msg/Gid`` (zero padded)."""
    raw = guid.bytes
    return list(raw[:size].ljust(size, b"\0"))


def _struct(name: str, fields: dict[str, Any], defaults: dict[str, Any]) -> Any:
    cls = make_idl_struct(name, f"rmw_dds_common.msg.dds_.{name}_", fields, dataclassify=False)
    for field_name, factory in defaults.items():
        setattr(cls, field_name, dataclasses.field(default_factory=factory))
    return dataclasses.dataclass(cls)


def discovery_types(size: int) -> tuple[Any, Any, Any]:
    """``Gid``, ``NodeEntitiesInfo`` and ``ParticipantEntitiesInfo`` with ``size``-byte Gids."""
    gid = _struct("Gid", {"data": idl.array[idl.uint8, size]}, {"data": lambda: [0] * size})
    node = _struct(
        "NodeEntitiesInfo",
        {
            "node_namespace": idl.bounded_str[256],
            "node_name": idl.bounded_str[256],
            "reader_gid_seq": idl.sequence[gid],
            "writer_gid_seq": idl.sequence[gid],
        },
        {"node_namespace": str, "node_name": str, "reader_gid_seq": list, "writer_gid_seq": list},
    )
    participant = _struct(
        "ParticipantEntitiesInfo",
        {"gid": gid, "node_entities_info_seq": idl.sequence[node]},
        {"gid": gid, "node_entities_info_seq": list},
    )
    return gid, node, participant


_TYPES: dict[int, tuple[Any, Any, Any]] = {}
_TYPES_LOCK = threading.Lock()


def _types(size: int) -> tuple[Any, Any, Any]:
    with _TYPES_LOCK:
        if size not in _TYPES:
            _TYPES[size] = discovery_types(size)
        return _TYPES[size]


_DISCOVERY_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


_CACHE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class GraphInfo:
    """The ``ros_discovery_info`` writer of one participant, and a reader of everyone's.

    The reader keeps, per writing participant, the nodes it last announced (the topic has
    no key, so each writer's latest sample is kept here rather than in the reader's history)
    and forgets a participant once its writer is gone, as rmw_dds_common's graph cache does.

    Parameters
    ----------
    participant
        The context's domain participant.
    topic
        Callable ``(name, data_type) -> Topic`` of the context.
    distro
        Distribution whose ``Gid`` layout to write (:mod:`.distro`).
    type_hash
        Callable ``typename -> "typehash=...;"`` (or ``""``) for the writer's user data.
    """

    def __init__(
        self,
        participant: Any,
        topic: Any,
        distro: str | None = None,
        type_hash: Any = None,
    ) -> None:
        self.size = gid_size(distro)
        self.gid_type, self.node_type, self.info_type = _types(self.size)
        self.participant_gid = gid_bytes(participant.guid, self.size)
        tag = type_hash(DISCOVERY_TYPE) if type_hash is not None else ""
        self._writer = DataWriter(
            participant,
            topic(DISCOVERY_TOPIC, self.info_type),
            to_cyclone(_DISCOVERY_QOS, user_data=tag.encode() if tag else None),
        )
        # The reader carries the type hash too: Jazzy's rmw warns of every endpoint without.
        self._reader = DataReader(
            participant,
            topic(DISCOVERY_TOPIC, self.info_type),
            to_cyclone(_CACHE_QOS, user_data=tag.encode() if tag else None),
        )
        self._lock = threading.Lock()
        self._known: dict[int, Any] = {}  # publication handle -> ParticipantEntitiesInfo
        self._matched: set[int] = set()

    def nodes(self) -> list[tuple[str, str, list[bytes], list[bytes]]]:
        """Every node on the domain: ``(namespace, name, reader gids, writer gids)``."""
        with self._lock:
            for sample in self._reader.take(N=4096):
                if not isinstance(sample, InvalidSample):
                    self._known[sample.sample_info.publication_handle] = sample
            # A writer is forgotten once it was matched and is no longer: a sample can arrive
            # before its writer shows as matched, and must not be dropped for that.
            alive = set(matched(self._reader))
            for handle in [h for h in self._known if h in self._matched and h not in alive]:
                del self._known[handle]
            self._matched = alive
            infos = list(self._known.values())
        return [
            (
                entry.node_namespace,
                entry.node_name,
                [bytes(g.data) for g in entry.reader_gid_seq],
                [bytes(g.data) for g in entry.writer_gid_seq],
            )
            for info in infos
            for entry in info.node_entities_info_seq
        ]

    def writer_guid(self) -> uuid.UUID:
        """GUID of the discovery writer itself."""
        return self._writer.guid

    def publish(self, nodes: list[tuple[str, str, list[uuid.UUID], list[uuid.UUID]]]) -> None:
        """Write the participant's nodes: ``(namespace, name, reader guids, writer guids)``."""
        gid = self.gid_type
        entries = [
            self.node_type(
                node_namespace=namespace,
                node_name=name,
                reader_gid_seq=[gid(data=gid_bytes(g, self.size)) for g in readers],
                writer_gid_seq=[gid(data=gid_bytes(g, self.size)) for g in writers],
            )
            for namespace, name, readers, writers in nodes
        ]
        sample = self.info_type(
            gid=gid(data=list(self.participant_gid)), node_entities_info_seq=entries
        )
        with self._lock:
            self._writer.write(sample)

    def destroy(self) -> None:
        """Delete the reader and the writer."""
        self._reader.__del__()
        self._writer.__del__()

"""What an executor waits on: an endpoint with a reader, and what endpoints share
(their type-hash user data, the ids of matched service endpoints)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState
from cyclonedds.internal import InvalidSample
from cyclonedds.sub import DataReader

from .callback_groups import CallbackGroup
from .context import (
    Context,
)
from .graph import user_data_value

if TYPE_CHECKING:
    from .node import Node

_ANY_NEW = SampleState.NotRead | ViewState.Any | InstanceState.Any
_TAKE_BATCH = 64


class _Waitable:
    """An endpoint with a reader that an executor waits on."""

    reader: DataReader
    condition: ReadCondition
    callback_group: CallbackGroup
    node: Node
    description: str

    def take(self) -> list[Any]:
        # Instance-state changes (a writer leaving) arrive as samples without data.
        return [s for s in self.reader.take(N=_TAKE_BATCH) if not isinstance(s, InvalidSample)]

    def handle(self, sample: Any) -> None:
        raise NotImplementedError


# Reading a matched endpoint's QoS through cyclonedds is not safe from several threads at
# once (it fails with "Callfunc cqos errored"): one lookup at a time, and each endpoint's
# id is read once and kept (an endpoint's user data never changes).
_LOOKUP_LOCK = threading.Lock()
_HANDLE_MASK = 0xFFFFFFFFFFFFFFFF
_UNKNOWN = object()


class _EndpointIds:
    """``key`` (clientid / serviceid) of matched endpoints, by instance handle."""

    def __init__(self, key: str) -> None:
        self.key = key
        self._known: dict[int, str | None] = {}

    def get(self, lookup: Callable[[int], Any], handle: int) -> Any:
        """The id (``None`` if it has none), or ``_UNKNOWN`` if it cannot be read now."""
        if handle in self._known:
            return self._known[handle]
        with _LOOKUP_LOCK:
            try:
                data = lookup(handle)
            except Exception:  # DDSException, or "Callfunc cqos errored"
                return _UNKNOWN
        if data is None:
            return _UNKNOWN
        value = user_data_value(data.qos, self.key)
        self._known[handle] = value
        return value

    def keep(self, handles: list[int]) -> None:
        """Forget endpoints that are no longer matched."""
        live = set(handles)
        for handle in [h for h in self._known if h not in live]:
            del self._known[handle]


def _type_tag(context: Context, data_type: type, prefix: str = "") -> bytes | None:
    """Endpoint user data: ``prefix`` (client or service id) and the type hash, if any."""
    typename = getattr(data_type, "__ros_typename__", None)
    text = prefix + (context.type_hash_user_data(typename) if typename else "")
    return text.encode() if text else None

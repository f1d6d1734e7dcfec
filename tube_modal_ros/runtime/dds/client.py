"""Service clients, as ``rclpy.client.Client``: ``call_async``, ``call``, ``wait_for_service``."""

from __future__ import annotations

import itertools
import threading
import time
from typing import TYPE_CHECKING, Any

from cyclonedds.core import ReadCondition
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader

from ...errors import InterfaceError, ServiceTimeoutError
from .callback_groups import CallbackGroup
from .graph import csid_to_string, matched
from .qos import (
    QoSProfile,
    to_cyclone,
)
from .service import _service_qos
from .task import Future
from .type_support import ServiceType
from .waitable import _ANY_NEW, _UNKNOWN, _EndpointIds, _type_tag, _Waitable

if TYPE_CHECKING:
    from .node import Node

__all__ = ["Client"]


class Client(_Waitable):
    """Sends requests to one service and routes its own replies to futures."""

    def __init__(
        self,
        node: Node,
        srv_type: ServiceType,
        name: str,
        qos: QoSProfile,
        callback_group: CallbackGroup,
    ) -> None:
        self.node = node
        self.srv_type = srv_type
        self.srv_name = name
        self.callback_group = callback_group
        self.description = f"client of {name}"
        context = node.context
        self.client_id = csid_to_string(context.next_client_service_id())
        ident = f"clientid={self.client_id};"
        request_topic = context.topic("rq" + name + "Request", srv_type.request_wire)
        reply_topic = context.topic("rr" + name + "Reply", srv_type.response_wire)
        self._writer = DataWriter(
            context.participant,
            request_topic,
            to_cyclone(_service_qos(qos), user_data=_type_tag(context, srv_type.Request, ident)),
        )
        self.guid = int(self._writer.get_instance_handle()) & 0xFFFFFFFFFFFFFFFF
        self.reader = DataReader(
            context.participant,
            reply_topic,
            to_cyclone(_service_qos(qos), user_data=_type_tag(context, srv_type.Response, ident)),
        )
        self._reader_ids = _EndpointIds("serviceid")
        self._writer_ids = _EndpointIds("serviceid")
        self.condition = ReadCondition(self.reader, _ANY_NEW)
        self._sequence = itertools.count(1)
        self._pending: dict[int, Future] = {}
        self._lock = threading.Lock()

    def guids(self) -> tuple[list[Any], list[Any]]:
        """GUIDs of the endpoint's (readers, writers), for ``ros_discovery_info``."""
        return [self.reader.guid], [self._writer.guid]

    def service_is_ready(self) -> bool:
        """True when one server's request reader and reply writer are both matched (paired
        by their ``serviceid``, as rmw_cyclonedds; servers without one by presence)."""
        readers = matched(self._writer)
        writers = matched(self.reader)
        self._reader_ids.keep(readers)
        self._writer_ids.keep(writers)
        ids = set()
        for handle in readers:
            value = self._reader_ids.get(self._writer.get_matched_subscription_data, handle)
            if value is _UNKNOWN:
                return False  # not readable yet: ask again
            if value is not None:
                ids.add(value)
        if not ids:
            return bool(readers) and bool(writers)
        for handle in writers:
            if self._writer_ids.get(self.reader.get_matched_publication_data, handle) in ids:
                return True
        return False

    def wait_for_service(self, timeout_sec: float | None = None) -> bool:
        """Wait until :meth:`service_is_ready`; False after ``timeout_sec`` seconds."""
        deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
        pause = threading.Event()
        while not self.service_is_ready():
            if not self.node.context.ok():
                return False
            if deadline is not None and time.monotonic() >= deadline:
                return False
            pause.wait(0.005)
        return True

    def call_async(self, request: Any) -> Future:
        """Send ``request``; the future completes with the response."""
        if not isinstance(request, self.srv_type.Request):
            message = (
                f"client of {self.srv_name} takes {self.srv_type.Request.__name__}, "
                f"got {type(request).__name__}"
            )
            raise InterfaceError(message)
        future = Future(self.node.context)
        with self._lock:
            seq = next(self._sequence)
            self._pending[seq] = future
        future.add_done_callback(lambda _f: self._forget(seq))
        self._writer.write(self.srv_type.request_wire(guid=self.guid, seq=seq, body=request))
        return future

    def _forget(self, seq: int) -> None:
        with self._lock:
            self._pending.pop(seq, None)

    def call(self, request: Any, timeout_sec: float | None = None) -> Any:
        """Send ``request`` and block for the response (an executor must spin elsewhere).

        Raises
        ------
        ServiceTimeoutError
            No response within ``timeout_sec`` seconds; names the service and whether any
            server was matched.
        """
        future = self.call_async(request)
        if not future.wait(timeout_sec):
            future.cancel()
            state = "a server is matched" if self.service_is_ready() else "no server is matched"
            message = f"service {self.srv_name} did not reply within {timeout_sec} s ({state})"
            raise ServiceTimeoutError(message)
        return future.result()

    def handle(self, sample: Any) -> None:
        if sample.guid != self.guid:
            return
        with self._lock:
            future = self._pending.get(sample.seq)
        if future is not None:
            future.set_result(sample.body)

    def destroy(self) -> None:
        """Delete the DDS endpoints and cancel pending calls."""
        with self._lock:
            pending = list(self._pending.values())
        for future in pending:
            future.cancel()
        self.condition.__del__()
        self.reader.__del__()
        self._writer.__del__()

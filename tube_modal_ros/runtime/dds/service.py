"""Service servers, as ``rclpy.service.Service``, with the request header of
rmw_cyclonedds_cpp (see :mod:`.node`)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from cyclonedds.core import ReadCondition
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader

from ...errors import InterfaceError
from .callback_groups import CallbackGroup
from .graph import csid_to_string, matched
from .qos import (
    HistoryPolicy,
    QoSProfile,
    to_cyclone,
)
from .type_support import ServiceType
from .waitable import _ANY_NEW, _HANDLE_MASK, _UNKNOWN, _EndpointIds, _type_tag, _Waitable

if TYPE_CHECKING:
    from .node import Node

__all__ = ["DeferredReply", "Service"]


class DeferredReply:
    """Returned by a service callback that answers later: :meth:`send` replies then (from any
    thread), at once if it was sent before the service bound it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._sender: Callable[[Any], None] | None = None
        self._response: Any = None

    def bind(self, sender: Callable[[Any], None]) -> None:
        with self._lock:
            self._sender = sender
            response = self._response
        if response is not None:
            sender(response)

    def send(self, response: Any) -> None:
        with self._lock:
            sender = self._sender
            self._response = response if sender is None else None
        if sender is not None:
            sender(response)


_REPLY_READER_WAIT_S = 0.5  # how long a server waits for the reply reader of a request


def _service_qos(qos: QoSProfile) -> QoSProfile:
    # Requests and replies must not be overwritten by a burst of calls, whatever the depth.
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        depth=qos.depth,
        reliability=qos.reliability,
        durability=qos.durability,
    )


class Service(_Waitable):
    """Answers requests with ``callback(request, response) -> response``."""

    def __init__(
        self,
        node: Node,
        srv_type: ServiceType,
        name: str,
        callback: Callable[[Any, Any], Any],
        qos: QoSProfile,
        callback_group: CallbackGroup,
    ) -> None:
        self.node = node
        self.srv_type = srv_type
        self.service_name = name
        self.callback = callback
        self.callback_group = callback_group
        self.description = f"service {name}"
        context = node.context
        self.service_id = csid_to_string(context.next_client_service_id())
        ident = f"serviceid={self.service_id};"
        request_topic = context.topic("rq" + name + "Request", srv_type.request_wire)
        reply_topic = context.topic("rr" + name + "Reply", srv_type.response_wire)
        self.reader = DataReader(
            context.participant,
            request_topic,
            to_cyclone(_service_qos(qos), user_data=_type_tag(context, srv_type.Request, ident)),
        )
        self._writer = DataWriter(
            context.participant,
            reply_topic,
            to_cyclone(_service_qos(qos), user_data=_type_tag(context, srv_type.Response, ident)),
        )
        self._writer_ids = _EndpointIds("clientid")
        self._reader_ids = _EndpointIds("clientid")
        self.condition = ReadCondition(self.reader, _ANY_NEW)

    def guids(self) -> tuple[list[Any], list[Any]]:
        """GUIDs of the endpoint's (readers, writers), for ``ros_discovery_info``."""
        return [self.reader.guid], [self._writer.guid]

    def _client_state(self, writer_handle: int) -> str:
        """``yes``, ``maybe`` (reply reader not matched yet) or ``gone``, as rmw_cyclonedds."""
        writers = matched(self.reader)
        self._writer_ids.keep(writers)
        # Sample infos give instance handles unsigned, the matched lists signed.
        by_value = {h & _HANDLE_MASK: h for h in writers}
        writer = by_value.get(writer_handle & _HANDLE_MASK)
        if writer is None:
            return "gone"
        client_id = self._writer_ids.get(self.reader.get_matched_publication_data, writer)
        if client_id is _UNKNOWN:
            return "maybe"
        if client_id is None:
            return "yes"  # a client without an id: nothing to wait for
        readers = matched(self._writer)
        self._reader_ids.keep(readers)
        for handle in readers:
            if (
                self._reader_ids.get(self._writer.get_matched_subscription_data, handle)
                == client_id
            ):
                return "yes"
        return "maybe"

    def handle(self, sample: Any) -> None:
        response = self.callback(sample.body, self.srv_type.Response())
        if isinstance(response, DeferredReply):
            response.bind(lambda later: self.reply(sample, later))
            return
        self.reply(sample, response)

    def reply(self, sample: Any, response: Any) -> None:
        """Answer the request ``sample`` with ``response``."""
        if not isinstance(response, self.srv_type.Response):
            message = (
                f"service {self.service_name} callback returned {type(response).__name__}, "
                f"not {self.srv_type.Response.__name__}; no reply sent"
            )
            raise InterfaceError(message)
        # A reply written before the client's reply reader is discovered would be lost.
        info = getattr(sample, "sample_info", None)
        writer_handle = int(info.publication_handle) if info is not None else 0
        deadline = time.monotonic() + _REPLY_READER_WAIT_S
        state = self._client_state(writer_handle)
        while state == "maybe" and time.monotonic() < deadline:
            threading.Event().wait(0.001)
            state = self._client_state(writer_handle)
        if state == "gone":
            return
        self._writer.write(
            self.srv_type.response_wire(guid=sample.guid, seq=sample.seq, body=response)
        )

    def destroy(self) -> None:
        """Delete the DDS endpoints."""
        self.condition.__del__()
        self.reader.__del__()
        self._writer.__del__()

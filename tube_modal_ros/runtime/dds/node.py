"""Nodes of the Cyclone DDS runtime, with the subset of ``rclpy.node.Node`` the suite uses.

Names on the wire follow ROS 2: topic ``/ns/name`` is DDS topic ``rt/ns/name``; service
``/ns/name`` is ``rq/ns/nameRequest`` and ``rr/ns/nameReply``. A service request carries the
client's request-writer instance handle and a sequence number ahead of the body (16 bytes,
as rmw_cyclonedds_cpp); the server copies them into the reply and each client keeps the
replies that carry its own handle. Client and service endpoints carry rmw_cyclonedds_cpp's
``clientid``/``serviceid`` user data (:mod:`.graph`), so a server answers as soon as the
reply reader of the requesting client is matched, whichever implementation wrote it.

A node is a ROS node for the ROS 2 tools: it is listed in its context's
``ros_discovery_info`` with all its readers and writers, offers the ``rcl_interfaces``
parameter services (:mod:`.parameter_service`) and logs to ``/rosout``
(:mod:`.logging`). Topic and service names are remapped as rcl does: each ``from:=to``
rule (optionally ``node:from:=to``) has both sides expanded in the node's namespace, and the
first rule whose ``from`` equals the expanded name wins.

The implemented API: ``create_publisher``, ``create_subscription``, ``create_service``,
``create_client`` (``call_async``, ``call``, ``wait_for_service``), ``create_timer``,
``declare_parameter``, ``get_parameter``, ``set_parameters``, ``has_parameter``,
``resolve_topic_name``, ``resolve_service_name``,
``add_on_set_parameters_callback``, ``get_logger``, ``get_clock``, ``get_name``,
``get_namespace``, ``get_fully_qualified_name``, ``count_subscribers``,
``count_publishers``, ``describe_parameter``, ``set_parameters_atomically``,
``destroy_node``.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from collections.abc import Callable
from typing import Any

from cyclonedds.core import DDSException, InstanceState, ReadCondition, SampleState, ViewState
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader

from ...errors import InterfaceError, ParameterError, ServiceTimeoutError
from ..parameters import (
    Parameter,
    ParameterDescriptor,
    SetParametersResult,
    check_value,
)
from .context import (
    Context,
    default_context,
    expand_topic_name,
    normalize_namespace,
    validate_node_name,
)
from .graph import csid_to_string, user_data_value
from .logging import RcutilsLogger
from .qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    as_profile,
    qos_profile_services_default,
    to_cyclone,
)
from .type_support import FAST_PATH, SendBuffer, ServiceType

try:  # the C call behind DataWriter.write, which takes any buffer; write() copies first
    from cyclonedds._clayer import ddspy_write as _ddspy_write
except ImportError:  # pragma: no cover - another cyclonedds layout: DataWriter.write
    _ddspy_write = None

__all__ = [
    "CallbackGroup",
    "Client",
    "Future",
    "MutuallyExclusiveCallbackGroup",
    "Node",
    "Publisher",
    "ReentrantCallbackGroup",
    "Service",
    "Subscription",
    "Timer",
]

_ANY_NEW = SampleState.NotRead | ViewState.Any | InstanceState.Any
_TAKE_BATCH = 64
_TIMEOUT = -10  # DDS_RETCODE_TIMEOUT: a reliable writer's max_blocking_time ran out
_REPLY_READER_WAIT_S = 0.5
_ROSOUT_QOS = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class CallbackGroup:
    """Callbacks of one group run one at a time unless the group is reentrant."""

    reentrant = False


class MutuallyExclusiveCallbackGroup(CallbackGroup):
    """At most one callback of the group runs at any time (the default group's kind)."""


class ReentrantCallbackGroup(CallbackGroup):
    """Callbacks of the group may run in parallel in a multi-threaded executor."""

    reentrant = True


class Future:
    """Result of an asynchronous operation, as ``rclpy.task.Future``."""

    def __init__(self, context: Context | None = None) -> None:
        self._done = threading.Event()
        self._lock = threading.Lock()
        self._result: Any = None
        self._exception: BaseException | None = None
        self._cancelled = False
        self._callbacks: list[Callable[[Future], None]] = []
        self._context = context

    def done(self) -> bool:
        """True once a result, an exception or a cancellation is set."""
        return self._done.is_set()

    def cancelled(self) -> bool:
        """True if :meth:`cancel` was called before completion."""
        return self._cancelled

    def result(self) -> Any:
        """The result; raises the exception if one was set; ``None`` while pending."""
        if self._exception is not None:
            raise self._exception
        return self._result

    def exception(self) -> BaseException | None:
        """The exception set, if any."""
        return self._exception

    def wait(self, timeout_sec: float | None = None) -> bool:
        """Block until done or ``timeout_sec`` passes; True if done."""
        return self._done.wait(timeout_sec)

    def _finish(self) -> None:
        self._done.set()
        if self._context is not None:
            self._context.wake()
        for callback in self._callbacks:
            callback(self)

    def set_result(self, result: Any) -> None:
        """Complete with ``result``."""
        with self._lock:
            if self._done.is_set():
                return
            self._result = result
        self._finish()

    def set_exception(self, exception: BaseException) -> None:
        """Complete with ``exception``."""
        with self._lock:
            if self._done.is_set():
                return
            self._exception = exception
        self._finish()

    def cancel(self) -> None:
        """Cancel a pending future."""
        with self._lock:
            if self._done.is_set():
                return
            self._cancelled = True
        self._finish()

    def add_done_callback(self, callback: Callable[[Future], None]) -> None:
        """Call ``callback(self)`` on completion (at once if already done)."""
        with self._lock:
            if not self._done.is_set():
                self._callbacks.append(callback)
                return
        callback(self)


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


@dataclasses.dataclass(frozen=True)
class TopicEndpointInfo:
    """One writer of a topic (the fields of rclpy's ``TopicEndpointInfo`` the suite reads)."""

    node_name: str
    node_namespace: str
    topic_name: str
    endpoint_gid: str


class Publisher:
    """Writes messages of one type to one topic."""

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile) -> None:
        self.msg_type = msg_type
        self.topic_name = topic
        self.qos_profile = qos
        dds_topic = node.context.topic("rt" + topic, msg_type)
        tag = _type_tag(node.context, msg_type)
        self._writer = DataWriter(
            node.context.participant, dds_topic, to_cyclone(qos, user_data=tag)
        )
        direct = FAST_PATH and _ddspy_write is not None and hasattr(self._writer, "_ref")
        self._buffer = SendBuffer() if direct else None
        self._buffer_lock = threading.Lock()
        self._context = node.context
        self._waits = (
            qos.history == HistoryPolicy.KEEP_ALL
            and qos.reliability != ReliabilityPolicy.BEST_EFFORT
        )
        self.blocked_s = 0.0
        self.blocked_writes = 0

    @property
    def topic(self) -> str:
        """Fully qualified topic name."""
        return self.topic_name

    def publish(self, msg: Any) -> None:
        """Write ``msg``; it must be an instance of the publisher's message type.

        A reliable ``KEEP_ALL`` writer waits, as under rmw_cyclonedds_cpp, until every
        matched reliable reader has room for the message (Cyclone throttles the writer once
        its unacknowledged data passes the high-water mark): a slow reader slows the stream
        down instead of losing messages. The wait ends when the context shuts down or is
        interrupted; it is counted in :attr:`blocked_s` and :attr:`blocked_writes`.
        """
        if not isinstance(msg, self.msg_type):
            message = (
                f"publisher on {self.topic_name} takes {self.msg_type.__name__}, "
                f"got {type(msg).__name__}"
            )
            raise InterfaceError(message)
        start = 0.0
        while True:
            code = self._write(msg)
            if code != _TIMEOUT or not self._waits:
                break
            if not start:
                start = time.monotonic()
                self.blocked_writes += 1
            if self._context.interrupted.is_set() or not self._context.ok():
                self.blocked_s += time.monotonic() - start
                message = (
                    f"publishing on {self.topic_name} interrupted after "
                    f"{time.monotonic() - start:.1f} s waiting for a reader to acknowledge"
                )
                raise InterfaceError(message)
        if start:
            self.blocked_s += time.monotonic() - start
        if code < 0:
            text = f"Occurred while writing sample in {self._writer!r}"
            message = f"publishing on {self.topic_name} failed: {DDSException(code, text)}"
            raise InterfaceError(message)

    def _write(self, msg: Any) -> int:
        """One write attempt: 0, or Cyclone's negative return code."""
        try:
            if self._buffer is None:
                self._writer.write(msg)
                return 0
            with self._buffer_lock:  # one kept buffer, written into by one thread at a time
                view = self._buffer.message(msg, self._writer._use_version_2)
                try:
                    return int(_ddspy_write(self._writer._ref, view))  # copied before it returns
                finally:
                    view.release()
        except DDSException as exc:
            return int(exc.code) if exc.code < 0 else -1

    def guids(self) -> tuple[list[Any], list[Any]]:
        """GUIDs of the endpoint's (readers, writers), for ``ros_discovery_info``."""
        return [], [self._writer.guid]

    def get_subscription_count(self) -> int:
        """Number of matched subscriptions (from DDS discovery)."""
        return len(self._writer.get_matched_subscriptions())

    def wait_for_acknowledgments(self, timeout_sec: float) -> bool:
        """Block until every reliable reader has acknowledged what was written."""
        return bool(self._writer.wait_for_acks(int(timeout_sec * 1e9)))

    def destroy(self) -> None:
        """Delete the DDS writer."""
        self._writer.__del__()


class Subscription(_Waitable):
    """Calls ``callback(msg)`` for every message received on one topic."""

    def __init__(
        self,
        node: Node,
        msg_type: type,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile,
        callback_group: CallbackGroup,
    ) -> None:
        self.node = node
        self.msg_type = msg_type
        self.topic_name = topic
        self.callback = callback
        self.callback_group = callback_group
        self.qos_profile = qos
        self.description = f"subscription on {topic}"
        dds_topic = node.context.topic("rt" + topic, msg_type)
        tag = _type_tag(node.context, msg_type)
        self.reader = DataReader(
            node.context.participant, dds_topic, to_cyclone(qos, user_data=tag, reader=True)
        )
        self.condition = ReadCondition(self.reader, _ANY_NEW)

    def handle(self, sample: Any) -> None:
        self.callback(sample)

    def guids(self) -> tuple[list[Any], list[Any]]:
        """GUIDs of the endpoint's (readers, writers), for ``ros_discovery_info``."""
        return [self.reader.guid], []

    def get_publisher_count(self) -> int:
        """Number of matched publishers (from DDS discovery)."""
        return len(self.reader.get_matched_publications())

    def destroy(self) -> None:
        """Delete the DDS reader."""
        self.condition.__del__()
        self.reader.__del__()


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
        writers = self.reader.get_matched_publications()
        self._writer_ids.keep(writers)
        # Sample infos give instance handles unsigned, the matched lists signed.
        by_value = {h & _HANDLE_MASK: h for h in writers}
        matched = by_value.get(writer_handle & _HANDLE_MASK)
        if matched is None:
            return "gone"
        client_id = self._writer_ids.get(self.reader.get_matched_publication_data, matched)
        if client_id is _UNKNOWN:
            return "maybe"
        if client_id is None:
            return "yes"  # a client without an id: nothing to wait for
        readers = self._writer.get_matched_subscriptions()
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
        readers = self._writer.get_matched_subscriptions()
        writers = self.reader.get_matched_publications()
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


class Timer:
    """Calls ``callback()`` every ``timer_period_sec`` seconds of wall time."""

    def __init__(
        self, period_sec: float, callback: Callable[[], None], callback_group: CallbackGroup
    ) -> None:
        if not period_sec > 0:
            message = f"timer period must be > 0 s, got {period_sec!r}"
            raise InterfaceError(message)
        self.timer_period_ns = int(period_sec * 1e9)
        self.callback = callback
        self.callback_group = callback_group
        self._canceled = False
        self.next_due = time.monotonic() + period_sec

    def cancel(self) -> None:
        """Stop calling back."""
        self._canceled = True

    def is_canceled(self) -> bool:
        """True after :meth:`cancel`."""
        return self._canceled

    def reset(self) -> None:
        """Restart the period from now."""
        self._canceled = False
        self.next_due = time.monotonic() + self.timer_period_ns / 1e9

    def advance(self, now: float) -> None:
        """Schedule the next call after ``now`` (skipping missed periods)."""
        period = self.timer_period_ns / 1e9
        self.next_due += period
        if self.next_due <= now:
            self.next_due = now + period


class _Time:
    def __init__(self, nanoseconds: int, msg_type: type) -> None:
        self.nanoseconds = nanoseconds
        self._msg_type = msg_type

    def to_msg(self) -> Any:
        sec, nanosec = divmod(self.nanoseconds, 1_000_000_000)
        return self._msg_type(sec=sec, nanosec=nanosec)


class _Clock:
    def __init__(self, msg_type: type) -> None:
        self._msg_type = msg_type

    def now(self) -> _Time:
        return _Time(time.time_ns(), self._msg_type)


class Node:
    """A ROS 2 node on the Cyclone DDS runtime.

    Parameters
    ----------
    node_name
        ROS 2 name; ``-r __node:=name`` in the context's arguments overrides it.
    namespace
        Namespace; ``-r __ns:=/ns`` overrides it.
    context
        Context to use; the default context if none.
    parameter_overrides
        Values that win over parameter files and ``-p`` arguments.
    enable_rosout
        Publish the node's log on ``/rosout``.
    start_parameter_services
        Offer the ``rcl_interfaces`` parameter services and publish ``/parameter_events``.
    """

    def __init__(
        self,
        node_name: str,
        *,
        namespace: str | None = None,
        context: Context | None = None,
        parameter_overrides: list[Parameter] | None = None,
        enable_rosout: bool = True,
        start_parameter_services: bool = True,
    ) -> None:
        self.context = context if context is not None else default_context()
        arguments = self.context.ros_arguments
        name, chosen_namespace = arguments.node_identity(node_name, namespace)
        self._name = validate_node_name(name)
        self._namespace = normalize_namespace(chosen_namespace)
        self._remaps = arguments.remap_rules(node_name)
        self._logger = RcutilsLogger(self.get_fully_qualified_name().lstrip("/").replace("/", "."))
        self._parameters: dict[str, Any] = {}
        self._descriptors: dict[str, ParameterDescriptor] = {}
        self._overrides = arguments.parameters(self.get_fully_qualified_name())
        for parameter in parameter_overrides or []:
            self._overrides[parameter.name] = parameter.value
        self._set_callbacks: list[Callable[[list[Parameter]], SetParametersResult]] = []
        self.default_callback_group = MutuallyExclusiveCallbackGroup()
        self.publishers: list[Publisher] = []
        self.subscriptions: list[Subscription] = []
        self.services: list[Service] = []
        self.clients: list[Client] = []
        self.timers: list[Timer] = []
        self._destroyed = False
        _ = self.context.participant
        self.parameter_callback_group = MutuallyExclusiveCallbackGroup()
        self._parameter_service: Any = None
        self._type_service: Any = None
        self._used_types: set[str] = set()
        self._rosout: Publisher | None = None
        self.context.register_node(self)
        if enable_rosout:
            from ..interfaces import dds_interfaces

            self._log_type = dds_interfaces.message("rcl_interfaces/msg/Log")
            self._rosout = self.create_publisher(self._log_type, "/rosout", _ROSOUT_QOS)
            self._logger.set_sink(self._to_rosout)
        if start_parameter_services:
            from .parameter_service import ParameterService

            self._parameter_service = ParameterService(self)
        if self.context.distro != "humble":
            from .type_description_service import TypeDescriptionService

            self._type_service = TypeDescriptionService(self)
            self._type_service.types.update(self._used_types)
        self.context.publish_graph()

    def _to_rosout(self, level: int, name: str, text: str, function: str, line: int) -> None:
        rosout = self._rosout
        if rosout is None or self._destroyed:
            return
        rosout.publish(
            self._log_type(
                stamp=self.get_clock().now().to_msg(),
                level=level,
                name=name,
                msg=text,
                file="",
                function=function,
                line=line,
            )
        )

    def _uses(self, typename: str | None) -> None:
        """Note a type an endpoint uses, for ``~/get_type_description``."""
        if typename:
            self._used_types.add(typename)
            if self._type_service is not None:
                self._type_service.types.add(typename)

    def graph_entry(self) -> tuple[str, str, list[Any], list[Any]] | None:
        """``(namespace, name, reader guids, writer guids)`` for ``ros_discovery_info``."""
        if self._destroyed:
            return None
        readers: list[Any] = []
        writers: list[Any] = []
        endpoints: list[Any] = [*self.publishers, *self.subscriptions, *self.services]
        for endpoint in [*endpoints, *self.clients]:
            r, w = endpoint.guids()
            readers.extend(r)
            writers.extend(w)
        return self._namespace, self._name, readers, writers

    # names ------------------------------------------------------------------------------
    def get_name(self) -> str:
        """Node name."""
        return self._name

    def get_namespace(self) -> str:
        """Node namespace, ``/`` for the root."""
        return self._namespace

    def get_fully_qualified_name(self) -> str:
        """``/ns/name``."""
        return self._namespace.rstrip("/") + "/" + self._name

    def resolve_name(self, name: str) -> str:
        """Fully qualified name of a topic or service as seen by this node (remaps applied)."""
        resolved = expand_topic_name(name, self._name, self._namespace)
        for match, replacement in self._remaps:
            if expand_topic_name(match, self._name, self._namespace) == resolved:
                return expand_topic_name(replacement, self._name, self._namespace)
        return resolved

    def resolve_topic_name(self, topic: str, *, only_expand: bool = False) -> str:
        """As ``rclpy.node.Node.resolve_topic_name``."""
        if only_expand:
            return expand_topic_name(topic, self._name, self._namespace)
        return self.resolve_name(topic)

    def resolve_service_name(self, service: str, *, only_expand: bool = False) -> str:
        """As ``rclpy.node.Node.resolve_service_name``."""
        return self.resolve_topic_name(service, only_expand=only_expand)

    def get_logger(self) -> RcutilsLogger:
        """Logger named after the node, called as rclpy's (one message string)."""
        return self._logger

    def get_clock(self) -> _Clock:
        """Wall clock with ``now().to_msg()`` giving ``builtin_interfaces/Time``."""
        from ..interfaces import builtin_interfaces

        return _Clock(builtin_interfaces.Time)

    # endpoints --------------------------------------------------------------------------
    def _check_alive(self) -> None:
        if self._destroyed:
            message = f"node {self.get_fully_qualified_name()} was destroyed"
            raise InterfaceError(message)

    def create_publisher(
        self,
        msg_type: type,
        topic: str,
        qos_profile: QoSProfile | int,
        *,
        callback_group: CallbackGroup | None = None,
    ) -> Publisher:
        """Publisher of ``msg_type`` on ``topic`` (relative names resolve in the namespace)."""
        self._check_alive()
        publisher = Publisher(self, msg_type, self.resolve_name(topic), as_profile(qos_profile))
        self.publishers.append(publisher)
        self._uses(getattr(msg_type, "__ros_typename__", None))
        self.context.publish_graph()
        return publisher

    def create_subscription(
        self,
        msg_type: type,
        topic: str,
        callback: Callable[[Any], None],
        qos_profile: QoSProfile | int,
        *,
        callback_group: CallbackGroup | None = None,
    ) -> Subscription:
        """Subscription calling ``callback(msg)`` in an executor."""
        self._check_alive()
        subscription = Subscription(
            self,
            msg_type,
            self.resolve_name(topic),
            callback,
            as_profile(qos_profile),
            callback_group or self.default_callback_group,
        )
        self.subscriptions.append(subscription)
        self._uses(getattr(msg_type, "__ros_typename__", None))
        self.context.changed()
        self.context.publish_graph()
        return subscription

    def create_service(
        self,
        srv_type: ServiceType,
        srv_name: str,
        callback: Callable[[Any, Any], Any],
        *,
        qos_profile: QoSProfile = qos_profile_services_default,
        callback_group: CallbackGroup | None = None,
    ) -> Service:
        """Service server; ``callback(request, response)`` returns the response."""
        self._check_alive()
        service = Service(
            self,
            srv_type,
            self.resolve_name(srv_name),
            callback,
            qos_profile,
            callback_group or self.default_callback_group,
        )
        self.services.append(service)
        self._uses(srv_type.name)
        self.context.changed()
        self.context.publish_graph()
        return service

    def create_client(
        self,
        srv_type: ServiceType,
        srv_name: str,
        *,
        qos_profile: QoSProfile = qos_profile_services_default,
        callback_group: CallbackGroup | None = None,
    ) -> Client:
        """Service client."""
        self._check_alive()
        client = Client(
            self,
            srv_type,
            self.resolve_name(srv_name),
            qos_profile,
            callback_group or self.default_callback_group,
        )
        self.clients.append(client)
        self._uses(srv_type.name)
        self.context.changed()
        self.context.publish_graph()
        return client

    def create_timer(
        self,
        timer_period_sec: float,
        callback: Callable[[], None],
        callback_group: CallbackGroup | None = None,
    ) -> Timer:
        """Timer calling ``callback()`` every ``timer_period_sec`` seconds."""
        self._check_alive()
        timer = Timer(timer_period_sec, callback, callback_group or self.default_callback_group)
        self.timers.append(timer)
        self.context.changed()
        return timer

    def destroy_timer(self, timer: Timer) -> None:
        """Stop and forget ``timer``."""
        timer.cancel()
        if timer in self.timers:
            self.timers.remove(timer)
        self.context.changed()

    def count_subscribers(self, topic: str) -> int:
        """Matched subscriptions of this node's publishers on ``topic``."""
        name = self.resolve_name(topic)
        return sum(p.get_subscription_count() for p in self.publishers if p.topic_name == name)

    def count_publishers(self, topic: str) -> int:
        """Matched publishers of this node's subscriptions on ``topic``."""
        name = self.resolve_name(topic)
        return sum(s.get_publisher_count() for s in self.subscriptions if s.topic_name == name)

    def get_node_names_and_namespaces(self) -> list[tuple[str, str]]:
        """``(name, namespace)`` of every node on the domain, this one included (a name
        listed twice is two nodes of that name, as ``ros2 node list`` warns)."""
        return [(name, namespace) for namespace, name, _, _ in self.context.graph_nodes()]

    def get_publishers_info_by_topic(self, topic: str) -> list[TopicEndpointInfo]:
        """The writers on ``topic``, by node, as far as a subscription of this node on it
        sees them (rclpy's call reads the whole graph; the suite asks only about its own
        inputs). A writer that no node announces is listed with an empty node name."""
        name = self.resolve_topic_name(topic)
        gids = {  # a Gid is the GUID (16 bytes), zero padded to 24 on Humble
            gid[:16]: (namespace, node)
            for namespace, node, _, writers in self.context.graph_nodes()
            for gid in writers
        }
        found = []
        for subscription in self.subscriptions:
            if subscription.topic_name != name:
                continue
            for handle in subscription.reader.get_matched_publications():
                data = subscription.reader.get_matched_publication_data(handle)
                if data is None:
                    continue
                namespace, node = gids.get(data.key.bytes, ("", ""))
                found.append(TopicEndpointInfo(node, namespace, name, str(data.key)))
            break
        return found

    def waitables(self) -> list[_Waitable]:
        """Subscriptions, services and clients, for executors."""
        if self._destroyed:
            return []
        return [*self.subscriptions, *self.services, *self.clients]

    # parameters -------------------------------------------------------------------------
    def declare_parameter(
        self,
        name: str,
        value: Any = None,
        descriptor: ParameterDescriptor | None = None,
        ignore_override: bool = False,
    ) -> Parameter:
        """Declare ``name`` with default ``value``; an override from files or arguments wins.

        Raises
        ------
        ParameterError
            Already declared, or the (overridden) value has the wrong type or is out of range.
        """
        if name in self._parameters:
            message = (
                f"parameter {name!r} of {self.get_fully_qualified_name()} is already declared"
            )
            raise ParameterError(message)
        descriptor = descriptor or ParameterDescriptor()
        chosen = value
        if not ignore_override and name in self._overrides:
            chosen = self._overrides[name]
        if chosen is None:
            message = f"parameter {name!r} of {self.get_fully_qualified_name()} has no value"
            raise ParameterError(message)
        stored = check_value(name, chosen, descriptor, value if value is not None else chosen)
        self._parameters[name] = stored
        self._descriptors[name] = descriptor
        if self._parameter_service is not None:
            self._parameter_service.publish_event([Parameter(name, stored)], [])
        return Parameter(name, stored)

    def parameter_names(self) -> list[str]:
        """Names of the declared parameters, in declaration order."""
        return list(self._parameters)

    def describe_parameter(self, name: str) -> ParameterDescriptor:
        """The descriptor of the declared parameter ``name``."""
        if name not in self._descriptors:
            message = f"parameter {name!r} of {self.get_fully_qualified_name()} is not declared"
            raise ParameterError(message)
        return self._descriptors[name]

    def has_parameter(self, name: str) -> bool:
        """True if ``name`` is declared."""
        return name in self._parameters

    def get_parameter(self, name: str) -> Parameter:
        """The declared parameter ``name``."""
        if name not in self._parameters:
            message = f"parameter {name!r} of {self.get_fully_qualified_name()} is not declared"
            raise ParameterError(message)
        return Parameter(name, self._parameters[name])

    def get_parameters(self, names: list[str]) -> list[Parameter]:
        """Several declared parameters."""
        return [self.get_parameter(name) for name in names]

    def add_on_set_parameters_callback(
        self, callback: Callable[[list[Parameter]], SetParametersResult]
    ) -> None:
        """Let ``callback`` accept or refuse every later :meth:`set_parameters` call."""
        self._set_callbacks.append(callback)

    def set_parameters(self, parameters: list[Parameter]) -> list[SetParametersResult]:
        """Set declared parameters one by one; a refused one keeps its old value."""
        return [self.set_parameters_atomically([parameter]) for parameter in parameters]

    def set_parameters_atomically(self, parameters: list[Parameter]) -> SetParametersResult:
        """Set all of ``parameters`` or, if any is refused, none of them."""
        checked = []
        for parameter in parameters:
            name = parameter.name
            if name not in self._parameters:
                return SetParametersResult(False, f"parameter {name!r} is not declared")
            descriptor = self._descriptors[name]
            if descriptor.read_only:
                return SetParametersResult(False, f"parameter {name!r} is read-only")
            try:
                value = check_value(name, parameter.value, descriptor, self._parameters[name])
            except ParameterError as exc:
                return SetParametersResult(False, str(exc))
            checked.append(Parameter(name, value))
        for callback in self._set_callbacks:
            result = callback(checked)
            if not result.successful:
                return result
        for parameter in checked:
            self._parameters[parameter.name] = parameter.value
        if self._parameter_service is not None:
            self._parameter_service.publish_event([], checked)
        return SetParametersResult(True, "")

    # life cycle -------------------------------------------------------------------------
    def destroy_node(self) -> None:
        """Delete every endpoint of the node."""
        if self._destroyed:
            return
        self._destroyed = True
        for timer in self.timers:
            timer.cancel()
        endpoints: list[Any] = [*self.subscriptions, *self.services, *self.clients]
        for endpoint in [*endpoints, *self.publishers]:
            try:
                endpoint.destroy()
            except Exception as exc:  # a context shut down first already deleted them
                self._logger.debug(f"destroying {endpoint}: {exc!r}")
        self.subscriptions.clear()
        self.services.clear()
        self.clients.clear()
        self.publishers.clear()
        self.timers.clear()
        self._rosout = None
        self.context.changed()
        self.context.publish_graph()

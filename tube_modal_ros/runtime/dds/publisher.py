"""Publishers, as ``rclpy.publisher.Publisher``."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

from cyclonedds.core import DDSException
from cyclonedds.pub import DataWriter

from ...errors import InterfaceError
from .graph import matched
from .qos import (
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    incompatible_qos_listener,
    to_cyclone,
)
from .type_support import FAST_PATH, SendBuffer
from .waitable import _type_tag

if TYPE_CHECKING:
    from .node import Node

try:  # the C call behind DataWriter.write, which takes any buffer; write() copies first
    from cyclonedds._clayer import ddspy_write as _ddspy_write
except ImportError:  # pragma: no cover - another cyclonedds layout: DataWriter.write
    _ddspy_write = None

__all__ = ["Publisher"]

_TIMEOUT = -10  # DDS_RETCODE_TIMEOUT: a reliable writer's max_blocking_time ran out


class Publisher:
    """Writes messages of one type to one topic."""

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile) -> None:
        self.msg_type = msg_type
        self.topic_name = topic
        self.qos_profile = qos
        dds_topic = node.context.topic("rt" + topic, msg_type)
        tag = _type_tag(node.context, msg_type)
        self._writer = DataWriter(
            node.context.participant,
            dds_topic,
            to_cyclone(qos, user_data=tag),
            listener=incompatible_qos_listener(node.get_logger(), topic, writer=True),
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
        return len(matched(self._writer))

    def wait_for_acknowledgments(self, timeout_sec: float) -> bool:
        """Block until every reliable reader has acknowledged what was written."""
        return bool(self._writer.wait_for_acks(int(timeout_sec * 1e9)))

    def destroy(self) -> None:
        """Delete the DDS writer."""
        self._writer.__del__()

"""Node loggers of the Cyclone DDS runtime, called as rclpy's ``RcutilsLogger``.

``node.get_logger().warning("text")`` takes one message string (no format arguments), as
rclpy does, so node code logs the same way under both runtimes. Each record goes to Python's
``logging`` (the console) and, when the node has a ``/rosout`` publisher, to ``/rosout`` as
``rcl_interfaces/msg/Log`` (what ``ros2 topic echo /rosout`` and rqt show). ``once``,
``skip_first`` and ``throttle_duration_sec`` behave as in rclpy.

The console lines are rcutils': ``RCUTILS_CONSOLE_OUTPUT_FORMAT`` (default
``[{severity}] [{time}] [{name}]: {message}``, with ``{time}`` seconds since the epoch to
the nanosecond) and its tokens ``{severity}``, ``{name}``, ``{message}``,
``{function_name}``, ``{file_name}``, ``{line_number}``, ``{time}`` and
``{time_as_nanoseconds}``, on stderr (stdout with ``RCUTILS_LOGGING_USE_STDOUT=1``).
"""

from __future__ import annotations

import enum
import logging
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["ConsoleFormatter", "LoggingSeverity", "RcutilsLogger", "console_handler"]

DEFAULT_CONSOLE_FORMAT = "[{severity}] [{time}] [{name}]: {message}"
_SEVERITY = {
    logging.DEBUG: "DEBUG",
    logging.INFO: "INFO",
    logging.WARNING: "WARN",
    logging.ERROR: "ERROR",
    logging.CRITICAL: "FATAL",
}


class ConsoleFormatter(logging.Formatter):
    """Python log records as rcutils writes its console lines."""

    def __init__(self, template: str | None = None) -> None:
        super().__init__()
        self.template = template or DEFAULT_CONSOLE_FORMAT

    def format(self, record: logging.LogRecord) -> str:
        stamp = int(record.created * 1e9)
        seconds, nanoseconds = divmod(stamp, 1_000_000_000)
        values = {
            "severity": _SEVERITY.get(record.levelno, record.levelname),
            "name": record.name,
            "message": record.getMessage(),
            "function_name": record.funcName,
            "file_name": record.pathname,
            "line_number": str(record.lineno),
            "time": f"{seconds}.{nanoseconds:09d}",
            "time_as_nanoseconds": str(stamp),
        }
        text = self.template
        for key, value in values.items():
            text = text.replace("{" + key + "}", value)
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        return text


def console_handler() -> logging.Handler:
    """A handler that writes rcutils' console lines (see the module documentation)."""
    stream = sys.stdout if os.environ.get("RCUTILS_LOGGING_USE_STDOUT") == "1" else sys.stderr
    handler = logging.StreamHandler(stream)
    handler.setFormatter(ConsoleFormatter(os.environ.get("RCUTILS_CONSOLE_OUTPUT_FORMAT")))
    return handler


class LoggingSeverity(enum.IntEnum):
    """Severities of rcutils (and of ``rcl_interfaces/msg/Log.level``)."""

    UNSET = 0
    DEBUG = 10
    INFO = 20
    WARN = 30
    ERROR = 40
    FATAL = 50


_TO_PYTHON = {
    LoggingSeverity.DEBUG: logging.DEBUG,
    LoggingSeverity.INFO: logging.INFO,
    LoggingSeverity.WARN: logging.WARNING,
    LoggingSeverity.ERROR: logging.ERROR,
    LoggingSeverity.FATAL: logging.CRITICAL,
}


class RcutilsLogger:
    """A named logger with rclpy's call style.

    Parameters
    ----------
    name
        Dotted logger name (``tube.amplifier`` for node ``/tube/amplifier``).
    sink
        Called with ``(severity, name, message, function, line)`` for every emitted record;
        the node's ``/rosout`` publisher.
    """

    def __init__(
        self,
        name: str,
        sink: Callable[[int, str, str, str, int], None] | None = None,
    ) -> None:
        self.name = name
        self._python = logging.getLogger(name or "root")
        self._sink = sink
        self.console = True  # --disable-stdout-logs: False
        self._level = LoggingSeverity.UNSET
        self._lock = threading.Lock()
        self._seen: dict[tuple[str, int], float] = {}
        self._skipped: set[tuple[str, int]] = set()

    def set_sink(self, sink: Callable[[int, str, str, str, int], None] | None) -> None:
        """Send later records to ``sink`` as well (``None`` stops it)."""
        self._sink = sink

    def get_child(self, name: str) -> RcutilsLogger:
        """Logger ``<this>.<name>`` with the same sink."""
        return RcutilsLogger(f"{self.name}.{name}" if self.name else name, self._sink)

    def set_level(self, level: int) -> None:
        """Emit records of ``level`` and above only."""
        self._level = LoggingSeverity(level)
        self._python.setLevel(_TO_PYTHON.get(self._level, logging.NOTSET))

    def get_effective_level(self) -> LoggingSeverity:
        """The threshold in force (INFO unless set)."""
        if self._level != LoggingSeverity.UNSET:
            return self._level
        python = self._python.getEffectiveLevel()
        for severity, value in sorted(_TO_PYTHON.items(), key=lambda kv: kv[1]):
            if python <= value:
                return severity
        return LoggingSeverity.FATAL

    def is_enabled_for(self, severity: int) -> bool:
        """True if a record of ``severity`` would be emitted."""
        return severity >= self.get_effective_level()

    def _filtered(self, key: tuple[str, int], once: bool, skip_first: bool, every: float) -> bool:
        with self._lock:
            if skip_first and key not in self._skipped:
                self._skipped.add(key)
                return True
            now = time.monotonic()
            last = self._seen.get(key)
            if once and last is not None:
                return True
            if every > 0 and last is not None and now - last < every:
                return True
            self._seen[key] = now
            return False

    def log(
        self,
        message: str,
        level: int,
        *,
        once: bool = False,
        skip_first: bool = False,
        throttle_duration_sec: float = 0.0,
        throttle_time_source_type: Any = None,
    ) -> bool:
        """Emit ``message`` at ``level``; True if it was emitted."""
        severity = LoggingSeverity(level)
        if not self.is_enabled_for(severity):
            return False
        frame = sys._getframe(2) if hasattr(sys, "_getframe") else None
        function = frame.f_code.co_name if frame is not None else ""
        line = frame.f_lineno if frame is not None else 0
        filename = frame.f_code.co_filename if frame is not None else ""
        if (once or skip_first or throttle_duration_sec) and self._filtered(
            (filename, line), once, skip_first, float(throttle_duration_sec)
        ):
            return False
        text = str(message)
        if self.console:
            self._python.log(_TO_PYTHON[severity], text)
        sink = self._sink
        if sink is not None:
            try:
                sink(int(severity), self.name, text, function, line)
            except Exception as exc:  # a closed /rosout must not take logging down with it
                self._python.debug(f"/rosout: {exc!r}")
        return True

    def debug(self, message: str, **kwargs: Any) -> bool:
        """Log at DEBUG."""
        return self.log(message, LoggingSeverity.DEBUG, **kwargs)

    def info(self, message: str, **kwargs: Any) -> bool:
        """Log at INFO."""
        return self.log(message, LoggingSeverity.INFO, **kwargs)

    def warning(self, message: str, **kwargs: Any) -> bool:
        """Log at WARN."""
        return self.log(message, LoggingSeverity.WARN, **kwargs)

    warn = warning

    def error(self, message: str, **kwargs: Any) -> bool:
        """Log at ERROR."""
        return self.log(message, LoggingSeverity.ERROR, **kwargs)

    def fatal(self, message: str, **kwargs: Any) -> bool:
        """Log at FATAL."""
        return self.log(message, LoggingSeverity.FATAL, **kwargs)

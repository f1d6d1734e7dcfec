"""Futures, as ``rclpy.task.Future``: the result of a service call or of spinning."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from .context import (
    Context,
)

__all__ = ["Future"]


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

"""Timers, as ``rclpy.timer.Timer``."""

from __future__ import annotations

import time
from collections.abc import Callable

from ...errors import InterfaceError
from .callback_groups import CallbackGroup

__all__ = ["Timer"]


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

"""The node clock, as much of ``rclpy.clock.Clock`` as the suite uses: system time, or with
``use_sim_time`` the time of the last ``/clock`` message (0 until one arrives), as rclpy's
TimeSource gives it. Timers keep running on system time."""

from __future__ import annotations

import time
from typing import Any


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
        self.sim_ns: int | None = None  # None: system time

    def now(self) -> _Time:
        if self.sim_ns is not None:
            return _Time(self.sim_ns, self._msg_type)
        return _Time(time.time_ns(), self._msg_type)

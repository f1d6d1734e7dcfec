"""The node clock (system time), as much of ``rclpy.clock.Clock`` as the suite uses."""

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

    def now(self) -> _Time:
        return _Time(time.time_ns(), self._msg_type)

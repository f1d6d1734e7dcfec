"""Runtime-independent names for node code: ``from tube_modal_ros.runtime import api``.

Everything here comes from :mod:`.rclpy_api` under ROS 2 and from :mod:`.dds` otherwise
(:func:`.selection.runtime_name`). Beyond rclpy's names both give ``PARAMETER_ERRORS`` (the
exceptions a refused parameter declaration raises) and ``widen_override(node, name,
default)`` (an integer from a parameter file or ``-p`` for a double parameter is taken as a
double, under rclpy too). This module adds the suite's QoS profiles:
``LATCHED`` (reliable, transient local, depth 1) for state that late joiners need, and
``SIGNAL`` (reliable, volatile, keep all) for sample streams under flow control. A keep-last
writer overwrites what a slow reader has not acknowledged yet (Cyclone never blocks it), so a
recorder that was descheduled for a second lost blocks without a word. A keep-all writer
instead waits once its unacknowledged data passes Cyclone's high-water mark
(``Internal/Watermarks/WhcHigh``, set in the loopback configuration): every reliable reader
gets every block, a slow one slows the sweep down, and the mark bounds each writer's memory.
"""

from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from .selection import runtime_name

RUNTIME = runtime_name()

if RUNTIME == "rclpy":
    try:
        from .rclpy_api import *  # noqa: F403
        from .rclpy_api import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from .rclpy_api import __all__ as _names
    except ImportError as exc:
        message = (
            f"the rclpy runtime was selected but cannot be imported ({exc}); source a ROS 2 "
            "installation or set TUBE_MODAL_RUNTIME=dds"
        )
        raise ConfigError(message) from exc
else:
    from .dds import *  # noqa: F403
    from .dds import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from .dds import __all__ as _names

LATCHED: Any = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
SIGNAL: Any = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

__all__ = [*_names, "LATCHED", "RUNTIME", "SIGNAL"]  # noqa: PLE0604

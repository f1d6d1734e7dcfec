"""Runtime-independent names for node code: ``from tube_modal_ros.runtime import api``.

Everything here comes from :mod:`.rclpy_api` under ROS 2 and from :mod:`.dds_api` otherwise
(:func:`.selection.runtime_name`). Beyond rclpy's names both give ``PARAMETER_ERRORS`` (the
exceptions a refused parameter declaration raises) and ``widen_override(node, name,
default)`` (an integer from a parameter file or ``-p`` for a double parameter is taken as a
double, under rclpy too). This module adds the suite's QoS profiles:
``LATCHED`` (reliable, transient local, depth 1) for state that late joiners need, and
``SIGNAL`` (reliable, volatile, depth 50) for sample streams under flow control; the depth
lets a reader that was descheduled for a moment (a bag recorder) have lost fragments resent
while the writer still holds them: 1 s of a 1 MHz stream in the default 20000-sample blocks.
A writer keeps its last ``depth`` samples whether or not they were acknowledged, so the depth
also bounds each writer's memory: 50 five-channel blocks of 20000 samples are 40 MB.
"""

from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from .selection import runtime_name

RUNTIME = runtime_name()

if RUNTIME == "rclpy":
    try:
        from .rclpy_api import *  # noqa: F403
        from .rclpy_api import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from .rclpy_api import __all__ as _names
    except ImportError as exc:
        message = (
            f"the rclpy runtime was selected but cannot be imported ({exc}); source a ROS 2 "
            "installation or set TUBE_MODAL_RUNTIME=dds"
        )
        raise ConfigError(message) from exc
else:
    from .dds_api import *  # noqa: F403
    from .dds_api import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from .dds_api import __all__ as _names

LATCHED: Any = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
SIGNAL: Any = QoSProfile(
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

__all__ = [*_names, "LATCHED", "RUNTIME", "SIGNAL"]  # noqa: PLE0604

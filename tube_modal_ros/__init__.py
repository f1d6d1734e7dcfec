"""Model, simulate, identify and tune the piezoelectric tube scanner of an AFM.

The package is layered: ``physics``, ``identification``, ``tuning`` and ``devices`` hold the
numerical core and know nothing of messages; ``runtime`` carries the ROS 2 interfaces and the
middleware (Cyclone DDS or rclpy); ``nodes`` wraps the core as ROS 2 nodes; ``cli`` is the
``tube-modal`` command.
"""

from __future__ import annotations

from pkgutil import extend_path

# Under ROS 2 the rosidl-generated ``msg`` and ``srv`` modules may live in another copy of
# this package (an install prefix on PYTHONPATH); a source checkout then finds them there.
__path__ = extend_path(__path__, __name__)

__all__ = ["__version__"]

__version__ = "0.1.0"

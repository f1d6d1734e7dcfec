"""The same names as :mod:`tube_modal_ros.runtime.dds_api`, taken from rclpy.

This module only re-exports rclpy; it runs on a machine with ROS 2 (Humble or newer) and the
package built with colcon, so that the rosidl-generated ``tube_modal_ros.msg`` and
``tube_modal_ros.srv`` exist. It cannot be exercised where rclpy is not installed.
"""

from __future__ import annotations

from rcl_interfaces.msg import (  # type: ignore[import-not-found]
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy import init, ok, shutdown, spin, spin_once, spin_until_future_complete  # type: ignore[import-not-found]
from rclpy.callback_groups import (  # type: ignore[import-not-found]
    CallbackGroup,
    MutuallyExclusiveCallbackGroup,
    ReentrantCallbackGroup,
)
from rclpy.client import Client  # type: ignore[import-not-found]
from rclpy.context import Context  # type: ignore[import-not-found]
from rclpy.executors import (  # type: ignore[import-not-found]
    Executor,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node  # type: ignore[import-not-found]
from rclpy.parameter import Parameter  # type: ignore[import-not-found]
from rclpy.publisher import Publisher  # type: ignore[import-not-found]
from rclpy.qos import (  # type: ignore[import-not-found]
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
    qos_profile_services_default,
    qos_profile_system_default,
)
from rclpy.service import Service  # type: ignore[import-not-found]
from rclpy.subscription import Subscription  # type: ignore[import-not-found]
from rclpy.task import Future  # type: ignore[import-not-found]
from rclpy.timer import Timer  # type: ignore[import-not-found]
from rclpy.utilities import get_default_context as default_context  # type: ignore[import-not-found]

__all__ = [
    "CallbackGroup",
    "Client",
    "Context",
    "DurabilityPolicy",
    "Executor",
    "FloatingPointRange",
    "Future",
    "HistoryPolicy",
    "IntegerRange",
    "MultiThreadedExecutor",
    "MutuallyExclusiveCallbackGroup",
    "Node",
    "Parameter",
    "ParameterDescriptor",
    "Publisher",
    "QoSProfile",
    "ReentrantCallbackGroup",
    "ReliabilityPolicy",
    "Service",
    "SetParametersResult",
    "SingleThreadedExecutor",
    "Subscription",
    "Timer",
    "default_context",
    "init",
    "ok",
    "qos_profile_sensor_data",
    "qos_profile_services_default",
    "qos_profile_system_default",
    "shutdown",
    "spin",
    "spin_once",
    "spin_until_future_complete",
]

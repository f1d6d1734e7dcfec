"""The same names as :mod:`tube_modal_ros.runtime.dds`, taken from rclpy.

It runs on a machine with ROS 2 (Humble or newer) and the package's interfaces built (colcon
or CMake), so that the rosidl-generated ``tube_modal_ros.msg`` and ``tube_modal_ros.srv``
exist; the ROS 2 tests run it against a real Humble.
"""

from __future__ import annotations

import array

from rcl_interfaces.msg import (  # type: ignore[import-not-found]
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy import init, ok, shutdown, spin, spin_once, spin_until_future_complete  # type: ignore[import-not-found]
from rclpy.action import ActionServer, CancelResponse, GoalResponse  # type: ignore[import-not-found]
from rclpy.action.server import ServerGoalHandle  # type: ignore[import-not-found]
from rclpy.callback_groups import (  # type: ignore[import-not-found]
    CallbackGroup,
    MutuallyExclusiveCallbackGroup,
    ReentrantCallbackGroup,
)
from rclpy.client import Client  # type: ignore[import-not-found]
from rclpy.context import Context  # type: ignore[import-not-found]
from rclpy.exceptions import ParameterException  # type: ignore[import-not-found]
from rclpy.executors import (  # type: ignore[import-not-found]
    Executor,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.lifecycle import (  # type: ignore[import-not-found]
    LifecycleNodeMixin,
    LifecycleState,
    TransitionCallbackReturn,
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

PARAMETER_ERRORS: tuple[type[Exception], ...] = (ParameterException,)


def parameter_overrides(node: Node) -> dict[str, object]:
    """Values given to ``node`` by parameter files and ``-p``, declared or not."""
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    return {name: parameter.value for name, parameter in overrides.items()}


def wait_for_acknowledgments(publisher: Publisher, timeout_sec: float) -> bool:
    """Block until every reliable reader acknowledged what ``publisher`` wrote."""
    from rclpy.duration import Duration  # type: ignore[import-not-found]

    return bool(publisher.wait_for_all_acked(Duration(seconds=timeout_sec)))


def widen_override(node: Node, name: str, default: object) -> None:
    """Take an integer override of a double parameter (``1000000`` for ``1e6``) as a double.

    rcl types a value from a parameter file or ``-p`` by how it is written, and rclpy refuses
    an integer for a parameter declared with a float default; users write both.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict) or name not in overrides:
        return
    value = overrides[name].value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(value))
    elif (
        isinstance(default, list)
        and default
        and all(isinstance(v, float) for v in default)
        and isinstance(value, (list, tuple, array.array))
        and value
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in value])


__all__ = [
    "PARAMETER_ERRORS",
    "ActionServer",
    "CallbackGroup",
    "CancelResponse",
    "Client",
    "Context",
    "DurabilityPolicy",
    "Executor",
    "FloatingPointRange",
    "Future",
    "GoalResponse",
    "HistoryPolicy",
    "IntegerRange",
    "LifecycleNodeMixin",
    "LifecycleState",
    "MultiThreadedExecutor",
    "MutuallyExclusiveCallbackGroup",
    "Node",
    "Parameter",
    "ParameterDescriptor",
    "Publisher",
    "QoSProfile",
    "ReentrantCallbackGroup",
    "ReliabilityPolicy",
    "ServerGoalHandle",
    "Service",
    "SetParametersResult",
    "SingleThreadedExecutor",
    "Subscription",
    "Timer",
    "TransitionCallbackReturn",
    "default_context",
    "init",
    "ok",
    "parameter_overrides",
    "qos_profile_sensor_data",
    "qos_profile_services_default",
    "qos_profile_system_default",
    "shutdown",
    "spin",
    "spin_once",
    "spin_until_future_complete",
    "wait_for_acknowledgments",
    "widen_override",
]

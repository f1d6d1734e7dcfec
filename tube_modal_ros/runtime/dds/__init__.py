"""The rclpy-shaped API of the Cyclone DDS runtime, gathered in one module."""

from __future__ import annotations

from ...errors import ParameterError
from ..parameters import (
    FloatingPointRange,
    IntegerRange,
    Parameter,
    ParameterDescriptor,
    SetParametersResult,
)
from .action import ActionServer, CancelResponse, GoalResponse, ServerGoalHandle
from .callback_groups import (
    CallbackGroup,
    MutuallyExclusiveCallbackGroup,
    ReentrantCallbackGroup,
)
from .client import Client
from .context import Context, default_context, init, ok, shutdown
from .executors import (
    Executor,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
    spin,
    spin_once,
    spin_until_future_complete,
)
from .lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from .node import Node
from .publisher import Publisher
from .qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
    qos_profile_services_default,
    qos_profile_system_default,
)
from .service import Service
from .subscription import Subscription
from .task import Future
from .timer import Timer

PARAMETER_ERRORS: tuple[type[Exception], ...] = (ParameterError,)


def parameter_overrides(node: Node) -> dict[str, object]:
    """Values given to ``node`` by parameter files and ``-p``, declared or not."""
    return dict(node._overrides)


def wait_for_acknowledgments(publisher: Publisher, timeout_sec: float) -> bool:
    """Block until every reliable reader acknowledged what ``publisher`` wrote."""
    return publisher.wait_for_acknowledgments(timeout_sec)


def widen_override(node: Node, name: str, default: object) -> None:
    """Nothing to do: the DDS runtime widens integers for double parameters itself."""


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

"""Managed (lifecycle) nodes on the DDS runtime, as rclpy's ``LifecycleNodeMixin`` has them.

The state machine is rcl_lifecycle's default one (its states, transitions, ids and labels,
as a Humble rclpy node's ``get_transition_graph`` lists them); the node serves
``~/change_state``, ``~/get_state``, ``~/get_available_states``,
``~/get_available_transitions`` and ``~/get_transition_graph`` (``lifecycle_msgs``) and
publishes every state change on ``~/transition_event``, so ``ros2 lifecycle`` drives it as it
drives an rclpy node. The callbacks (``on_configure`` ... ``on_error``) take the previous
state and return a :class:`TransitionCallbackReturn`; an exception in one counts as ERROR,
which leads through ``errorprocessing`` (``on_error``) to ``unconfigured`` or ``finalized``.
A change asked for that the current state does not have is refused (``success`` false).
"""

from __future__ import annotations

import enum
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = ["LifecycleNodeMixin", "LifecycleState", "TransitionCallbackReturn"]


class TransitionCallbackReturn(enum.Enum):
    """What a transition callback returns (rclpy's ``TransitionCallbackReturn``)."""

    SUCCESS = "transition_success"
    FAILURE = "transition_failure"
    ERROR = "transition_error"

    def to_label(self) -> str:
        """The label of the transition that follows."""
        return str(self.value)


class LifecycleState(NamedTuple):
    """A state as the callbacks get it."""

    label: str
    state_id: int


STATES = {
    0: "unknown",
    1: "unconfigured",
    2: "inactive",
    3: "active",
    4: "finalized",
    10: "configuring",
    11: "cleaningup",
    12: "shuttingdown",
    13: "activating",
    14: "deactivating",
    15: "errorprocessing",
}
# rcl_lifecycle's default graph: (id, label, start state, goal state), in its order.
GRAPH = (
    (1, "configure", 1, 10),
    (10, "transition_success", 10, 2),
    (11, "transition_failure", 10, 1),
    (12, "transition_error", 10, 15),
    (2, "cleanup", 2, 11),
    (20, "transition_success", 11, 1),
    (21, "transition_failure", 11, 2),
    (22, "transition_error", 11, 15),
    (3, "activate", 2, 13),
    (30, "transition_success", 13, 3),
    (31, "transition_failure", 13, 2),
    (32, "transition_error", 13, 15),
    (4, "deactivate", 3, 14),
    (40, "transition_success", 14, 2),
    (41, "transition_failure", 14, 3),
    (42, "transition_error", 14, 15),
    (5, "shutdown", 1, 12),
    (6, "shutdown", 2, 12),
    (7, "shutdown", 3, 12),
    (50, "transition_success", 12, 4),
    (51, "transition_failure", 12, 4),
    (52, "transition_error", 12, 15),
    (60, "transition_success", 15, 1),
    (61, "transition_failure", 15, 4),
    (62, "transition_error", 15, 4),
)
CALLBACKS = {
    10: "on_configure",
    11: "on_cleanup",
    12: "on_shutdown",
    13: "on_activate",
    14: "on_deactivate",
    15: "on_error",
}


class LifecycleNodeMixin:
    """The lifecycle of a :class:`~.node.Node` (mix in, then call this ``__init__`` after the
    node's own)."""

    def __init__(
        self, *, enable_communication_interface: bool = True, callback_group: Any = None
    ) -> None:
        from ..interfaces import dds_interfaces

        node: Any = self
        self._lifecycle_lock = threading.RLock()
        self._state_id = 1
        types = dds_interfaces
        self._lc_state = types.message("lifecycle_msgs/msg/State")
        self._lc_transition = types.message("lifecycle_msgs/msg/Transition")
        self._lc_description = types.message("lifecycle_msgs/msg/TransitionDescription")
        self._lc_event = types.message("lifecycle_msgs/msg/TransitionEvent")
        self._transition_events: Any = None
        if not enable_communication_interface:
            return
        group = callback_group or node.default_callback_group
        services: dict[str, tuple[str, Callable[[Any, Any], Any]]] = {
            "change_state": ("ChangeState", self._on_change_state),
            "get_state": ("GetState", self._on_get_state),
            "get_available_states": ("GetAvailableStates", self._on_get_available_states),
            "get_available_transitions": (
                "GetAvailableTransitions",
                self._on_get_available_transitions,
            ),
            "get_transition_graph": ("GetAvailableTransitions", self._on_get_transition_graph),
        }
        for suffix, (kind, callback) in services.items():
            node.create_service(
                types.service(f"lifecycle_msgs/srv/{kind}"),
                f"~/{suffix}",
                callback,
                callback_group=group,
            )
        self._transition_events = node.create_publisher(self._lc_event, "~/transition_event", 10)

    # the state machine ------------------------------------------------------------------
    @property
    def current_state(self) -> LifecycleState:
        """The state the node is in."""
        return LifecycleState(STATES[self._state_id], self._state_id)

    def _state_msg(self, state_id: int) -> Any:
        return self._lc_state(id=state_id, label=STATES[state_id])

    def _step(self, transition_id: int) -> None:
        entry = next(t for t in GRAPH if t[0] == transition_id)
        start, goal = entry[2], entry[3]
        self._state_id = goal
        if self._transition_events is not None:
            self._transition_events.publish(
                self._lc_event(
                    timestamp=time.time_ns(),
                    transition=self._lc_transition(id=entry[0], label=entry[1]),
                    start_state=self._state_msg(start),
                    goal_state=self._state_msg(goal),
                )
            )

    def _follow(self, label: str) -> None:
        """Take the transition ``label`` out of the transition state the node is in."""
        entry = next(t for t in GRAPH if t[2] == self._state_id and t[1] == label)
        self._step(entry[0])

    def _run_callback(self, previous: LifecycleState) -> TransitionCallbackReturn:
        name = CALLBACKS[self._state_id]
        try:
            outcome = getattr(self, name)(previous)
        except Exception as exc:  # a callback that raises: ERROR, as rclpy counts it
            logger = getattr(self, "get_logger", None)
            if logger is not None:
                logger().error(f"{name} raised {type(exc).__name__}: {exc}")
            return TransitionCallbackReturn.ERROR
        if not isinstance(outcome, TransitionCallbackReturn):
            return TransitionCallbackReturn.ERROR
        return outcome

    def _change_state(self, transition_id: int) -> TransitionCallbackReturn | None:
        """Take a primary transition; ``None`` if the current state has none of that id."""
        with self._lifecycle_lock:
            if not any(t[0] == transition_id and t[2] == self._state_id for t in GRAPH):
                return None
            previous = self.current_state
            self._step(transition_id)
            outcome = self._run_callback(previous)
            self._follow(outcome.to_label())
            if outcome is TransitionCallbackReturn.ERROR:  # now in errorprocessing
                self._follow(self._run_callback(previous).to_label())
            return outcome

    def _available(self) -> list[tuple[int, str, int, int]]:
        return [t for t in GRAPH if t[2] == self._state_id]

    def trigger_configure(self) -> TransitionCallbackReturn | None:
        return self._change_state(1)

    def trigger_cleanup(self) -> TransitionCallbackReturn | None:
        return self._change_state(2)

    def trigger_activate(self) -> TransitionCallbackReturn | None:
        return self._change_state(3)

    def trigger_deactivate(self) -> TransitionCallbackReturn | None:
        return self._change_state(4)

    def trigger_shutdown(self) -> TransitionCallbackReturn | None:
        return self._change_state({1: 5, 2: 6, 3: 7}.get(self._state_id, 0))

    # the callbacks (the node overrides them) --------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        return TransitionCallbackReturn.SUCCESS

    # the services -----------------------------------------------------------------------
    def _description(self, entry: tuple[int, str, int, int]) -> Any:
        return self._lc_description(
            transition=self._lc_transition(id=entry[0], label=entry[1]),
            start_state=self._state_msg(entry[2]),
            goal_state=self._state_msg(entry[3]),
        )

    def _on_change_state(self, request: Any, response: Any) -> Any:
        transition_id = int(request.transition.id)
        with self._lifecycle_lock:
            if request.transition.label:
                found = [t for t in self._available() if t[1] == request.transition.label]
                transition_id = found[0][0] if found else -1
            outcome = self._change_state(transition_id)
        if outcome is None:
            logger = getattr(self, "get_logger", None)
            if logger is not None:
                logger().warning(
                    f"No transition matching {request.transition.id or request.transition.label} "
                    f"found for current state {self.current_state.label}"
                )
        response.success = outcome is TransitionCallbackReturn.SUCCESS
        return response

    def _on_get_state(self, request: Any, response: Any) -> Any:
        response.current_state = self._state_msg(self._state_id)
        return response

    def _on_get_available_states(self, request: Any, response: Any) -> Any:
        response.available_states = [self._state_msg(s) for s in STATES]
        return response

    def _on_get_available_transitions(self, request: Any, response: Any) -> Any:
        with self._lifecycle_lock:  # a transition under way ends first
            available = self._available()
        response.available_transitions = [self._description(t) for t in available]
        return response

    def _on_get_transition_graph(self, request: Any, response: Any) -> Any:
        response.available_transitions = [self._description(t) for t in GRAPH]
        return response

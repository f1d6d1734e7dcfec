"""Action servers, as ``rclpy.action.ActionServer``, speaking rcl_action's protocol.

An action ``name`` is three services and two topics under ``name/_action/``:
``send_goal`` (``goal_id`` and the goal -> ``accepted``, ``stamp``), ``cancel_goal``
(``action_msgs/srv/CancelGoal``), ``get_result`` (``goal_id`` -> ``status`` and the result,
answered once the goal has ended), ``feedback`` (``goal_id`` and the feedback) and
``status`` (``action_msgs/msg/GoalStatusArray``; reliable, transient local, depth 1, as
``rcl_action_qos_profile_status_default``). A goal's result is kept ``result_timeout``
seconds after it ended (rclpy's default 900), then forgotten, by a timer of the server as
rcl_action's expiry timer does, whether or not anyone asks for it; and at most
:data:`MAX_ENDED_GOALS` ended goals are kept (the oldest forgotten first), so that a flood of
goals costs bounded memory. ``status`` carries the live goals and the
:data:`STATUS_ENDED_GOALS` that ended last (a client watching it sees each goal's end), not
every goal kept: its size, and the cost of each status change, stay flat.

Each accepted goal runs ``execute_callback(goal_handle)`` in a thread of its own, as
rclpy's multithreaded executor would with a reentrant callback group; the callback ends the
goal with ``succeed()``, ``abort()`` or ``canceled()`` and returns the result (a goal left
active is aborted, as rclpy does).
"""

from __future__ import annotations

import collections
import enum
import itertools
import threading
import time
import traceback
import uuid as uuid_module
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ...errors import InterfaceError
from .callback_groups import CallbackGroup, ReentrantCallbackGroup
from .qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from .service import DeferredReply
from .type_support import ActionType

if TYPE_CHECKING:
    from .node import Node

__all__ = ["ActionServer", "CancelResponse", "GoalResponse", "ServerGoalHandle"]

# action_msgs/msg/GoalStatus
STATUS_UNKNOWN, ACCEPTED, EXECUTING, CANCELING, SUCCEEDED, CANCELED, ABORTED = range(7)
_TERMINAL = {SUCCEEDED, CANCELED, ABORTED}
# action_msgs/srv/CancelGoal return codes
_ERROR_NONE, _ERROR_REJECTED, _ERROR_UNKNOWN_GOAL_ID, _ERROR_GOAL_TERMINATED = range(4)

MAX_ENDED_GOALS = 1000
"""Ended goals whose results are kept (besides ``result_timeout``)."""
STATUS_ENDED_GOALS = 8
"""Ended goals that ``status`` still lists, the latest first to go."""
EXPIRY_PERIOD_S = 1.0

STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
FEEDBACK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


class GoalResponse(enum.Enum):
    """What ``goal_callback`` answers, as rclpy."""

    REJECT = 1
    ACCEPT = 2


class CancelResponse(enum.Enum):
    """What ``cancel_callback`` answers, as rclpy."""

    REJECT = 1
    ACCEPT = 2


class ServerGoalHandle:
    """One goal: its request, state, feedback and end, as rclpy's ``ServerGoalHandle``."""

    def __init__(self, server: ActionServer, goal_id: Any, request: Any, stamp: Any) -> None:
        self._server = server
        self.goal_id = goal_id
        self.request = request
        self.stamp = stamp
        self._status = ACCEPTED
        self._lock = threading.Lock()
        self.result: Any = None
        self.ended_at: float | None = None  # monotonic time the goal ended
        self.waiting: list[DeferredReply] = []

    @property
    def status(self) -> int:
        return self._status

    @property
    def is_active(self) -> bool:
        return self._status in {ACCEPTED, EXECUTING, CANCELING}

    @property
    def is_cancel_requested(self) -> bool:
        return self._status == CANCELING

    def _move(self, to: int, allowed: set[int]) -> None:
        with self._lock:
            if self._status not in allowed:
                message = (
                    f"goal {uuid_module.UUID(bytes=bytes(self.goal_id.uuid))}: cannot go from "
                    f"status {self._status} to {to}"
                )
                raise InterfaceError(message)
            self._status = to
        self._server._publish_status()

    def execute(self) -> None:
        self._move(EXECUTING, {ACCEPTED})

    def _cancel(self) -> None:
        self._move(CANCELING, {ACCEPTED, EXECUTING})

    def succeed(self) -> None:
        self._move(SUCCEEDED, {EXECUTING, CANCELING})

    def abort(self) -> None:
        self._move(ABORTED, {EXECUTING, CANCELING})

    def canceled(self) -> None:
        self._move(CANCELED, {CANCELING})

    def publish_feedback(self, feedback: Any) -> None:
        """Publish ``feedback`` (the action's Feedback) for this goal."""
        kind = self._server.action_type
        if not isinstance(feedback, kind.Feedback):
            message = f"publish_feedback takes {kind.Feedback.__name__}, got {type(feedback)}"
            raise InterfaceError(message)
        self._server._feedback.publish(
            kind.FeedbackMessage(goal_id=self.goal_id, feedback=feedback)
        )


class ActionServer:
    """Serves ``action_type`` under ``action_name`` (see the module documentation)."""

    def __init__(
        self,
        node: Node,
        action_type: ActionType,
        action_name: str,
        execute_callback: Callable[[ServerGoalHandle], Any],
        *,
        callback_group: CallbackGroup | None = None,
        goal_callback: Callable[[Any], GoalResponse] | None = None,
        cancel_callback: Callable[[ServerGoalHandle], CancelResponse] | None = None,
        result_timeout: float = 900.0,
    ) -> None:
        from ..interfaces import dds_interfaces

        if not isinstance(action_type, ActionType):
            message = f"ActionServer takes an action type, got {action_type!r}"
            raise InterfaceError(message)
        self.node = node
        self.action_type = action_type
        self.action_name = action_name
        self.execute_callback = execute_callback
        self.goal_callback = goal_callback or (lambda _goal: GoalResponse.ACCEPT)
        self.cancel_callback = cancel_callback or (lambda _handle: CancelResponse.REJECT)
        self.result_timeout = float(result_timeout)
        group = callback_group or ReentrantCallbackGroup()
        self._goals: dict[bytes, ServerGoalHandle] = {}
        self._ended: collections.OrderedDict[bytes, None] = collections.OrderedDict()
        self._lock = threading.Lock()
        self._status_type = dds_interfaces.message("action_msgs/msg/GoalStatusArray")
        self._goal_status = dds_interfaces.message("action_msgs/msg/GoalStatus")
        self._goal_info = dds_interfaces.message("action_msgs/msg/GoalInfo")
        cancel = dds_interfaces.service("action_msgs/srv/CancelGoal")
        base = f"{action_name}/_action/"
        self._feedback = node.create_publisher(
            action_type.FeedbackMessage, base + "feedback", FEEDBACK_QOS
        )
        self._status = node.create_publisher(self._status_type, base + "status", STATUS_QOS)
        # The runtime's own create_service: a subclass may wrap callbacks, and get_result
        # answers later (a DeferredReply), which such a wrapper would not pass on.
        from .node import Node

        self._services = [
            Node.create_service(
                node,
                action_type.SendGoal,
                base + "send_goal",
                self._send_goal,
                callback_group=group,
            ),
            Node.create_service(
                node, cancel, base + "cancel_goal", self._cancel_goal, callback_group=group
            ),
            Node.create_service(
                node,
                action_type.GetResult,
                base + "get_result",
                self._get_result,
                callback_group=group,
            ),
        ]
        self._threads: list[threading.Thread] = []
        self._timer = node.create_timer(EXPIRY_PERIOD_S, self._expire, callback_group=group)
        self._publish_status()

    # protocol -----------------------------------------------------------------------------
    def _send_goal(self, request: Any, response: Any) -> Any:
        key = bytes(request.goal_id.uuid)
        with self._lock:
            known = key in self._goals
        if known:
            self.node.get_logger().warn(
                f"action {self.action_name}: goal {uuid_module.UUID(bytes=key)} already known"
            )
            response.accepted = False
            return response
        try:
            answer = self.goal_callback(request.goal)
        except Exception:  # a goal callback that raised rejects the goal, node goes on
            self.node.get_logger().error(
                f"action {self.action_name}: goal callback raised\n{traceback.format_exc()}"
            )
            answer = GoalResponse.REJECT
        response.stamp = self.node.get_clock().now().to_msg()
        response.accepted = answer == GoalResponse.ACCEPT
        if not response.accepted:
            return response
        handle = ServerGoalHandle(self, request.goal_id, request.goal, response.stamp)
        with self._lock:
            self._goals[key] = handle
        self._publish_status()
        thread = threading.Thread(
            target=self._execute, args=(handle,), name=f"goal {self.action_name}", daemon=True
        )
        with self._lock:  # threads of ended goals are done: forget them
            self._threads = [t for t in self._threads if t.is_alive()]
            self._threads.append(thread)
        thread.start()
        return response

    def _execute(self, handle: ServerGoalHandle) -> None:
        result = None
        try:
            handle.execute()
            result = self.execute_callback(handle)
        except Exception:  # the goal aborts, the node goes on
            self.node.get_logger().error(
                f"action {self.action_name}: execute callback raised\n{traceback.format_exc()}"
            )
        if handle.is_active:
            if result is None or not isinstance(result, self.action_type.Result):
                result = self.action_type.Result()
            handle.abort()
        if not isinstance(result, self.action_type.Result):
            result = self.action_type.Result()
        self._finish(handle, result)

    def _finish(self, handle: ServerGoalHandle, result: Any) -> None:
        with self._lock:
            handle.result = result
            handle.ended_at = time.monotonic()
            waiting, handle.waiting = handle.waiting, []
            self._ended[bytes(handle.goal_id.uuid)] = None
            while len(self._ended) > MAX_ENDED_GOALS:
                oldest, _ = self._ended.popitem(last=False)
                self._goals.pop(oldest, None)
        for deferred in waiting:
            deferred.send(self._result_response(handle))

    def _result_response(self, handle: ServerGoalHandle) -> Any:
        return self.action_type.GetResult.Response(status=handle.status, result=handle.result)

    def _get_result(self, request: Any, response: Any) -> Any:
        self._expire()
        key = bytes(request.goal_id.uuid)
        with self._lock:
            handle = self._goals.get(key)
            if handle is None:
                response.status = STATUS_UNKNOWN
                return response
            if handle.ended_at is None:
                deferred = DeferredReply()
                handle.waiting.append(deferred)
                return deferred
        return self._result_response(handle)

    def _cancel_goal(self, request: Any, response: Any) -> Any:
        self._expire()
        wanted = bytes(request.goal_info.goal_id.uuid)
        stamp = request.goal_info.stamp
        before = stamp.sec * 1_000_000_000 + stamp.nanosec
        with self._lock:
            goals = list(self._goals.items())
        if any(wanted):
            chosen = [h for k, h in goals if k == wanted]
            if not chosen and not before:
                response.return_code = _ERROR_UNKNOWN_GOAL_ID
                return response
        else:
            chosen = []
        if before or not any(wanted):
            chosen += [
                h
                for _, h in goals
                if h not in chosen
                and (not before or h.stamp.sec * 1_000_000_000 + h.stamp.nanosec <= before)
            ]
        active = [h for h in chosen if h.is_active]
        if chosen and not active:
            response.return_code = _ERROR_GOAL_TERMINATED
            return response
        canceling = []
        for handle in active:
            if handle.is_cancel_requested:
                canceling.append(handle)
                continue
            try:
                answer = self.cancel_callback(handle)
            except Exception:
                self.node.get_logger().error(
                    f"action {self.action_name}: cancel callback raised\n{traceback.format_exc()}"
                )
                answer = CancelResponse.REJECT
            if answer == CancelResponse.ACCEPT:
                try:
                    handle._cancel()
                except InterfaceError:  # it ended meanwhile
                    continue
                canceling.append(handle)
        response.goals_canceling = [
            self._goal_info(goal_id=h.goal_id, stamp=h.stamp) for h in canceling
        ]
        response.return_code = _ERROR_NONE if canceling else _ERROR_REJECTED
        return response

    def _expire(self) -> None:
        now = time.monotonic()
        with self._lock:
            gone = []
            for key in self._ended:  # in the order they ended
                handle = self._goals.get(key)
                if handle is not None and now - (handle.ended_at or now) <= self.result_timeout:
                    break
                gone.append(key)
            for key in gone:
                del self._ended[key]
                self._goals.pop(key, None)
        if gone:
            self._publish_status()

    def _publish_status(self) -> None:
        with self._lock:
            recent = set(itertools.islice(reversed(self._ended), STATUS_ENDED_GOALS))
            goals = [h for k, h in self._goals.items() if h.ended_at is None or k in recent]
        self._status.publish(
            self._status_type(
                status_list=[
                    self._goal_status(
                        goal_info=self._goal_info(goal_id=h.goal_id, stamp=h.stamp),
                        status=h.status,
                    )
                    for h in goals
                ]
            )
        )

    def destroy(self) -> None:
        """Remove the services and topics; running goals are the node's to end."""
        self.node.destroy_timer(self._timer)
        for service in self._services:
            self.node.destroy_service(service)
        self.node.destroy_publisher(self._feedback)
        self.node.destroy_publisher(self._status)

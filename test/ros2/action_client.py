"""An rclpy ActionClient for the ROS 2 tests: send a retune goal, cancel it at a stage.

    python action_client.py NAMESPACE STAGE

Sends ``tube_modal_ros/action/Retune`` to ``/NAMESPACE/retune``, cancels the goal when a
feedback message names ``STAGE`` (``never``: lets it run), and prints one JSON line: the
final status, the result's success and message, and the stages the feedback named.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from tube_modal_ros.action import Retune


def main() -> int:
    namespace, stage = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = rclpy.create_node("retune_action_client", namespace=f"/{namespace}")
    client = ActionClient(node, Retune, "retune")
    if not client.wait_for_server(timeout_sec=60.0):
        print(json.dumps({"error": "no action server"}))
        return 1
    stages: list[str] = []
    cancel: list[object] = []
    handle_box: list[object] = []

    def on_feedback(message: object) -> None:
        feedback = message.feedback  # type: ignore[attr-defined]
        if not stages or stages[-1] != feedback.stage:
            stages.append(feedback.stage)
        if feedback.stage == stage and not cancel and handle_box:
            cancel.append(handle_box[0].cancel_goal_async())  # type: ignore[attr-defined]

    goal = Retune.Goal(suppress_modes=[2], positive=True)
    sent = client.send_goal_async(goal, feedback_callback=on_feedback)
    rclpy.spin_until_future_complete(node, sent, timeout_sec=60.0)
    handle = sent.result()
    if handle is None or not handle.accepted:
        print(json.dumps({"error": "goal rejected"}))
        return 1
    handle_box.append(handle)
    result = handle.get_result_async()
    deadline = time.monotonic() + 600.0
    while not result.done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if not result.done():
        print(json.dumps({"error": "no result", "stages": stages}))
        return 1
    outcome = result.result()
    names = {
        GoalStatus.STATUS_SUCCEEDED: "SUCCEEDED",
        GoalStatus.STATUS_CANCELED: "CANCELED",
        GoalStatus.STATUS_ABORTED: "ABORTED",
    }
    print(
        json.dumps(
            {
                "status": names.get(outcome.status, str(outcome.status)),
                "success": bool(outcome.result.success),
                "message": outcome.result.message,
                "gains": list(outcome.result.gains),
                "stages": stages,
                "cancel_sent": bool(cancel),
            }
        )
    )
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

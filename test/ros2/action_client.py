"""An rclpy ActionClient for the ROS 2 tests: send a goal, cancel it on its way.

    python action_client.py NAMESPACE retune STAGE
    python action_client.py NAMESPACE scan LINES

Sends a retune goal to ``/NAMESPACE/retune`` and cancels it when a feedback message names
``STAGE``, or a 200-line scan goal to ``/NAMESPACE/scan`` and cancels it once ``LINES``
lines are done (``never``: lets it run); prints one JSON line: the final status, the
result's fields that tell what happened, and the stages (or line counts) of the feedback.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from tube_modal_ros.action import Retune, Scan


def main() -> int:
    namespace, which, when = sys.argv[1], sys.argv[2], sys.argv[3]
    kind = {"retune": Retune, "scan": Scan}[which]
    rclpy.init()
    node = rclpy.create_node(f"{which}_action_client", namespace=f"/{namespace}")
    client = ActionClient(node, kind, which)
    if not client.wait_for_server(timeout_sec=60.0):
        print(json.dumps({"error": "no action server"}))
        return 1
    stages: list[str] = []
    cancel: list[object] = []
    handle_box: list[object] = []

    def on_feedback(message: object) -> None:
        feedback = message.feedback  # type: ignore[attr-defined]
        seen = feedback.stage if which == "retune" else str(feedback.lines_done)
        if not stages or stages[-1] != seen:
            stages.append(seen)
        due = seen == when if which == "retune" else when != "never" and int(seen) >= int(when)
        if due and not cancel and handle_box:
            cancel.append(handle_box[0].cancel_goal_async())  # type: ignore[attr-defined]

    goal = (
        Retune.Goal(suppress_modes=[2], positive=True)
        if which == "retune"
        else Scan.Goal(sample="grating", pixels=32, lines=200, line_rate_hz=20.0)
    )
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
                "gains": list(getattr(outcome.result, "gains", [])),
                "retracted_z_m": float(getattr(outcome.result, "retracted_z_m", 0.0)),
                "lines_done": int(getattr(outcome.result, "lines_done", 0)),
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

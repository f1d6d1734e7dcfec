"""What a participant can do to a secured suite, under rclpy: the SROS2 tests' intruder.

    python intruder.py NAMESPACE

With whatever security environment it is given (none, another keystore's certificate, an
enclave of the suite with other permissions), it tries to call ``set_gains`` (gains 0.5)
and to publish ``measured_displacement``, and prints one JSON line of what happened: each
step's outcome (``created``, ``refused: ...``, ``no service``, ``answered``) and the
topics it saw (after 8 s of looking for the service, before its own writer).
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from tube_modal_ros.msg import SignalBlock
from tube_modal_ros.srv import SetGains


def main() -> int:
    namespace = sys.argv[1]
    rclpy.init()
    outcome: dict[str, object] = {}
    node = rclpy.create_node("intruder", namespace=f"/{namespace}", start_parameter_services=False)
    try:
        client = node.create_client(SetGains, "set_gains")
        outcome["set_gains_client"] = "created"
    except Exception as exc:  # rclpy raises a plain RCLError on a refusal
        outcome["set_gains_client"] = f"refused: {exc}"
        client = None
    if client is not None:
        if client.wait_for_service(timeout_sec=8.0):
            future = client.call_async(SetGains.Request(gains=[0.5] * 5, source="intruder"))
            rclpy.spin_until_future_complete(node, future, timeout_sec=8.0)
            reply = future.result()
            outcome["set_gains"] = f"answered: {reply.success}" if reply else "no answer"
        else:
            outcome["set_gains"] = "no service"
    # what it sees of the graph, before its own writer is in it
    outcome["topics"] = sorted(name for name, _ in node.get_topic_names_and_types())
    try:
        publisher = node.create_publisher(SignalBlock, "measured_displacement", 10)
        outcome["publisher"] = "created"
        publisher.publish(SignalBlock())
    except Exception as exc:
        outcome["publisher"] = f"refused: {exc}"
    time.sleep(0.5)
    print(json.dumps(outcome))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

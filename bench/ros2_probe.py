"""Measurements that need rclpy; run in a ROS 2 environment by the benchmarks (prints JSON).

python bench/ros2_probe.py roundtrip SERVICE CALLS   # set_gains round trips, ms each
python bench/ros2_probe.py float64 SAMPLES REPEATS    # rosidl float64[] setter, us each
"""

from __future__ import annotations

import array
import json
import sys
import time

import numpy as np


def roundtrip(service: str, calls: int) -> dict[str, float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from tube_modal_ros.srv import SetGains  # type: ignore[attr-defined]

    rclpy.init()
    node = rclpy.create_node("bench_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    client = node.create_client(SetGains, service)
    if not client.wait_for_service(timeout_sec=30.0):
        message = f"{service} not available"
        raise SystemExit(message)
    times = []
    for k in range(calls + 5):
        request = SetGains.Request(gains=[1.0, 0.0, 0.89, 0.0, 0.75] if k % 2 else [1.0] * 5)
        start = time.perf_counter()
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        elapsed = time.perf_counter() - start
        if not future.done() or not future.result().success:
            message = f"call {k} to {service} failed"
            raise SystemExit(message)
        if k >= 5:  # the first calls include discovery of the reply reader
            times.append(elapsed * 1e3)
    node.destroy_node()
    rclpy.shutdown()
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90))}


def float64(samples: int, repeats: int) -> dict[str, float]:
    from tube_modal_ros.msg import SignalBlock  # type: ignore[attr-defined]

    values = np.random.default_rng(0).standard_normal(samples)
    forms = {
        "array.array('d')": lambda: array.array("d", values.tobytes()),
        "list": values.tolist,
        "ndarray": lambda: values,
    }
    out = {}
    for name, make in forms.items():
        start = time.perf_counter()
        for _ in range(repeats):
            SignalBlock(channels=5, sample_rate=1e6, data=make())
        out[name] = (time.perf_counter() - start) / repeats * 1e6
    return out


def main() -> None:
    mode = sys.argv[1]
    if mode == "roundtrip":
        result = roundtrip(sys.argv[2], int(sys.argv[3]))
    elif mode == "float64":
        result = float64(int(sys.argv[2]), int(sys.argv[3]))
    else:
        message = f"unknown mode {mode!r}"
        raise SystemExit(message)
    print(json.dumps(result))


if __name__ == "__main__":
    main()

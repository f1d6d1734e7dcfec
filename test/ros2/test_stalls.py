"""A busy PC deschedules a node: under rclpy, whose executor runs a due timer before the
messages that came meanwhile, the sweep's timeout must not count the frf_identifier's own
stall as the bench's silence; a stalled bench still ends the sweep FAILED."""

from __future__ import annotations

import os
import re
import signal
import time

import pytest
from ros2_session import Ros2Session
from test_ros2_tools import NODES, _nodes, _ros2_run

SWEEP = (
    "exec ros2 action send_goal /tube/sweep tube_modal_ros/action/Sweep "
    '"{per_section: true, duration_s: 2.0}" --feedback'
)


def _stalled_sweep(ros2: Ros2Session, stopped: object) -> str:
    """An action sweep; once its feedback passes 10 %, ``stopped`` (a spawned node) is
    SIGSTOPped for 3 s; the action client's whole output."""
    client = ros2.spawn(SWEEP)
    assert client.stdout is not None
    seen = ""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = client.stdout.readline()
        if not line:
            break
        seen += line
        found = re.match(r"\s*progress: ([0-9.]+)", line)
        if found and float(found[1]) >= 0.1:
            break
    else:
        raise AssertionError(f"the sweep never reached 10 %:\n{seen[-2000:]}")
    assert "progress" in seen, seen[-2000:]
    os.killpg(stopped.pid, signal.SIGSTOP)  # type: ignore[attr-defined]
    time.sleep(3.0)
    os.killpg(stopped.pid, signal.SIGCONT)  # type: ignore[attr-defined]
    rest, _ = client.communicate(timeout=120)  # the goal's end, not Ctrl-C (a cancel)
    return seen + rest


def test_a_sweep_times_out_on_the_bench_not_on_its_own_stall_under_rclpy(
    ros2: Ros2Session,
) -> None:
    """Five rclpy nodes, ``sweep.timeout_s`` 1 s. The frf_identifier stopped for 3 s, three
    times: each sweep ends SUCCEEDED. The sensor stopped for 3 s: the sweep is aborted with
    "no measurement for 1.0 s"."""
    if ros2.distro != "humble":
        pytest.skip("the executor's order is rclpy's own; Humble's shows it")
    children = {}
    for node in NODES:
        extra = ("-p", "sweep.timeout_s:=1.0") if node == "frf_identifier" else ()
        children[node] = ros2.spawn(_ros2_run(node, "pt130", "tube", *extra))
    _nodes(ros2, [f"/tube/{n}" for n in NODES])
    ros2.until("ros2 action list", r"^/tube/sweep$")
    for _ in range(3):
        out = _stalled_sweep(ros2, children["frf_identifier"])
        assert "Goal finished with status: SUCCEEDED" in out, out[-3000:]
    out = _stalled_sweep(ros2, children["sensor"])
    assert "Goal finished with status: ABORTED" in out, out[-3000:]
    assert "no measurement for 1.0 s" in out, out[-3000:]
    assert all(child.poll() is None for child in children.values())  # every node still up

"""Cost of an action goal after thousands of ended goals, against the first goals' cost.

One DDS-runtime action server (``scan``, an execute callback that succeeds at once) and one
client that sends goals with the action's ``send_goal`` service over real DDS, one after the
other, waiting for each reply. The baseline, measured in the same run, is the median
round trip of goals 1-100; the ratio printed is the median of the last 100 of N over it,
with the server process's resident memory after the first 100 and after N.

    python bench/bench_actions.py [--goals 3000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import docs_section

from tube_modal_ros.runtime.dds.action import ActionServer
from tube_modal_ros.runtime.interfaces import action
from tube_modal_ros.runtime.testing import TestGraph


def _rss_mb() -> float:
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * 4096 / 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goals", type=int, default=3000)
    args = parser.parse_args()

    def done(handle):  # type: ignore[no-untyped-def]
        handle.succeed()
        return action.Scan.Result(success=True)

    with TestGraph(threads=4) as graph:
        ActionServer(graph.node("server", "bench"), action.Scan, "scan", done)
        client = graph.node("client", "bench")
        send = client.create_client(action.Scan.SendGoal, "scan/_action/send_goal")
        graph.spin_until(send.service_is_ready, 10.0)
        times: list[float] = []
        rss = []
        for k in range(args.goals):
            request = action.Scan.SendGoal.Request(goal=action.Scan.Goal(pixels=32, lines=4))
            request.goal_id.uuid = list(uuid.uuid4().bytes)
            start = time.perf_counter()
            graph.spin_until_future_complete(send.call_async(request), 10.0)
            times.append(time.perf_counter() - start)
            if k in (99, args.goals - 1):
                rss.append(_rss_mb())
    first = statistics.median(times[:100])
    last = statistics.median(times[-100:])
    print(f"send_goal round trip, goals 1-100 (baseline): {first * 1e3:8.2f} ms")
    print(f"send_goal round trip, goals {args.goals - 99}-{args.goals}:      {last * 1e3:8.2f} ms")
    print(f"ratio: {last / first:.2f}  (target <= 1.5: flat)")
    print(f"resident memory after 100 goals {rss[0]:.1f} MB, after {args.goals} {rss[1]:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(docs_section.run(main, __file__))

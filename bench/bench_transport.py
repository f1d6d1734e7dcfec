"""SignalBlock throughput between two processes: our runtime next to plain cyclonedds.

Both cases send the same payload (5 channels x 1000 float64 samples per block) from a writer
process to a reader process on loopback with the same Cyclone configuration and the same
QoS: reliable and volatile, with keep last 50 (the suite's SIGNAL profile; a reader that
falls behind loses the oldest samples) and with keep all (lossless, the writer is
throttled). The reader counts what arrives; the figure is samples per second at the reader
(median of the repeats), and the ratio is ours / plain.

Where a real ROS 2 is available (``tools/ros2_tree.py``), it also times filling the
``float64[]`` field of a rosidl ``SignalBlock`` (25 000 samples) from the three forms node
code could hand it: ``array.array('d')`` (what the suite uses under rclpy), a list and an
ndarray, with the list as the baseline.

    python bench/bench_transport.py [--blocks N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import docs_section

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
CHANNELS, SAMPLES = 5, 1000
PAYLOAD = [float(k) for k in range(CHANNELS * SAMPLES)]


def _plain_types():
    from cyclonedds.idl import make_idl_struct
    from cyclonedds.idl.types import float64, sequence, uint32, uint64

    fields = {
        "first_sample": uint64,
        "channels": uint32,
        "sample_rate": float64,
        "data": sequence[float64],
    }
    return make_idl_struct("PlainBlock", "bench.PlainBlock", fields)


def _profile(history: str):
    from tube_modal_ros.runtime.dds.qos import HistoryPolicy, QoSProfile

    if history == "keep_all":
        return QoSProfile(history=HistoryPolicy.KEEP_ALL)
    return QoSProfile(depth=50)


def _plain_endpoints(domain_id: int, writer: bool, history: str):
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    from tube_modal_ros.runtime.dds.context import LOOPBACK_CONFIG
    from tube_modal_ros.runtime.dds.qos import to_cyclone

    domain = Domain(domain_id, LOOPBACK_CONFIG.format(max_participants=32, whc_high="8MB"))
    participant = DomainParticipant(domain_id)
    block = _plain_types()
    topic = Topic(participant, "rt/bench_plain", block)
    qos = to_cyclone(_profile(history))
    endpoint = (DataWriter if writer else DataReader)(participant, topic, qos)
    return domain, participant, block, endpoint


def write_plain(domain_id: int, blocks: int, history: str) -> None:
    _domain, _participant, block, writer = _plain_endpoints(domain_id, True, history)
    deadline = time.monotonic() + 20
    while not writer.get_matched_subscriptions() and time.monotonic() < deadline:
        time.sleep(0.01)
    sample = block(first_sample=0, channels=CHANNELS, sample_rate=1e6, data=PAYLOAD)
    from cyclonedds.core import DDSException

    for k in range(blocks):
        sample.first_sample = k * SAMPLES
        while True:  # a reliable writer blocked past max_blocking_time: try again
            try:
                writer.write(sample)
                break
            except DDSException:
                continue
    writer.wait_for_acks(int(20e9))


def read_plain(
    domain_id: int, blocks: int, child: subprocess.Popen, history: str
) -> tuple[int, float]:
    from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet

    _domain, participant, _block, reader = _plain_endpoints(domain_id, False, history)
    condition = ReadCondition(reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)
    waitset = WaitSet(participant)
    waitset.attach(condition)
    received, first, last = 0, None, None
    idle_deadline = time.monotonic() + 30
    while received < blocks and time.monotonic() < idle_deadline:
        waitset.wait(int(0.2e9))
        for sample in reader.take(N=64):
            if not hasattr(sample, "data"):
                continue  # a writer leaving
            received += 1
            last = time.perf_counter()
            first = first or last
            _ = sample.data
            idle_deadline = time.monotonic() + 5
        if child.poll() is not None and not condition.is_triggered():
            break
    return received, (last - first) if first and last else float("nan")


def write_ours(domain_id: int, blocks: int, history: str) -> None:
    from tube_modal_ros.runtime import api
    from tube_modal_ros.runtime.interfaces import msg

    context = api.Context()
    context.init([], domain_id=domain_id)
    node = api.Node("bench_writer", context=context)
    publisher = node.create_publisher(msg.SignalBlock, "bench_ours", _profile(history))
    deadline = time.monotonic() + 20
    while not publisher.get_subscription_count() and time.monotonic() < deadline:
        time.sleep(0.01)
    block = msg.SignalBlock(channels=CHANNELS, sample_rate=1e6, unit="V", data=PAYLOAD)
    from tube_modal_ros.errors import InterfaceError

    for k in range(blocks):
        block.first_sample = k * SAMPLES
        while True:  # a reliable writer blocked past max_blocking_time: try again
            try:
                publisher.publish(block)
                break
            except InterfaceError:
                continue
    publisher.wait_for_acknowledgments(20.0)
    context.shutdown()


def read_ours(
    domain_id: int, blocks: int, child: subprocess.Popen, history: str
) -> tuple[int, float]:
    from tube_modal_ros.runtime import api
    from tube_modal_ros.runtime.interfaces import msg

    context = api.Context()
    context.init([], domain_id=domain_id)
    node = api.Node("bench_reader", context=context)
    stamps: list[float] = []

    def on_block(block: object) -> None:
        _ = block.data  # type: ignore[attr-defined]
        stamps.append(time.perf_counter())

    node.create_subscription(msg.SignalBlock, "bench_ours", on_block, _profile(history))
    executor = api.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    last_count, idle_deadline = 0, time.monotonic() + 30
    while len(stamps) < blocks and time.monotonic() < idle_deadline:
        executor.spin_once(0.2)
        if len(stamps) != last_count:
            last_count, idle_deadline = len(stamps), time.monotonic() + 5
        if child.poll() is not None and len(stamps) == last_count and not stamps:
            break
    context.shutdown()
    return len(stamps), (stamps[-1] - stamps[0]) if len(stamps) > 1 else float("nan")


def run(kind: str, blocks: int, domain_id: int, history: str) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [
            sys.executable,
            __file__,
            "--writer",
            kind,
            "--blocks",
            str(blocks),
            "--domain-id",
            str(domain_id),
            "--history",
            history,
        ],
        env=env,
    )
    reader = read_ours if kind == "ours" else read_plain
    received, seconds = reader(domain_id, blocks, child, history)
    child.wait(timeout=60)
    rate = (received - 1) * CHANNELS * SAMPLES / seconds if received > 1 else 0.0
    return {
        "blocks_sent": blocks,
        "blocks_received": received,
        "seconds": seconds,
        "samples_per_s": rate,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--blocks", type=int, default=4000)
    parser.add_argument("--writer", choices=["ours", "plain"])
    parser.add_argument("--domain-id", type=int, default=150 + os.getpid() % 40)
    parser.add_argument("--history", choices=["keep_last", "keep_all"], default="keep_last")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if args.writer == "ours":
        write_ours(args.domain_id, args.blocks, args.history)
        return
    if args.writer == "plain":
        write_plain(args.domain_id, args.blocks, args.history)
        return
    report = {}
    print(f"payload: {CHANNELS} channels x {SAMPLES} float64 per block, {args.blocks} blocks")
    for offset, history in enumerate(("keep_last", "keep_all")):
        runs: dict[str, list[dict[str, float]]] = {"plain": [], "ours": []}
        for repeat in range(args.repeats):
            for index, kind in enumerate(("plain", "ours")):
                domain = args.domain_id + 4 * offset + 2 * (repeat % 2) + index
                runs[kind].append(run(kind, args.blocks, domain, history))
        plain, ours = (
            sorted(r, key=lambda x: x["samples_per_s"])[len(r) // 2] for r in runs.values()
        )
        ratio = ours["samples_per_s"] / plain["samples_per_s"] if plain["samples_per_s"] else 0.0
        print(f"reliable, {history}:")
        for name, result in (("plain cyclonedds", plain), ("tube_modal_ros", ours)):
            print(
                f"  {name:>17}: {result['samples_per_s'] / 1e6:8.2f} M samples/s "
                f"({result['blocks_received']}/{result['blocks_sent']} blocks received)"
            )
        print(f"  {'ratio':>17}: {ratio:8.3f}  (target >= 0.9, and >= 10 M samples/s)")
        report[history] = {"plain": plain, "ours": ours, "ratio": ratio}
    report["rosidl_float64"] = rosidl_forms()
    print(json.dumps(report))


def rosidl_forms() -> dict[str, float]:
    sys.path.insert(0, str(ROOT / "tools"))
    from ros2_tree import Ros2UnavailableError, ros2_tree

    try:
        tree = ros2_tree("humble")
    except Ros2UnavailableError as exc:
        print(f"rosidl float64[]: not measured ({exc})")
        return {}
    done = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "ros2_probe.py"), "float64", "25000", "20"],
        cwd=ROOT,
        env=tree.env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    times = json.loads(done.stdout.strip().splitlines()[-1])
    base = times["list"]
    print("rosidl SignalBlock(data=...) with 25 000 float64 samples (per message):")
    for name, us in times.items():
        print(f"  {name:>17}: {us:10.1f} us  ratio to list {us / base:7.4f}")
    return times


if __name__ == "__main__":
    docs_section.run(main, __file__)

"""Sweeps through the five nodes over DDS: simulated time per wall time, and a retune.

A 0.5 s sweep at 1 MHz (five sections, 20000-sample blocks, flow-controlled) through
amplifier -> plant_sim -> sensor -> frf_identifier, with every node in this process and
with one process per node, then the wall time of a full retune (three sweeps, the fit,
the optimisation, set_gains). Baseline in the same run: the same bench (devices only, no
messages) driven block by block in one loop, which bounds what the graph could reach.

Where a real ROS 2 is available (``tools/ros2_tree.py``), the same sweep also runs through
the five nodes under rclpy (``ros2 run``, one process each), and the ``set_gains`` round
trip is timed from an rclpy client to the amplifier on either runtime (target: under 10 ms
to the DDS runtime), with the rclpy-to-rclpy round trip as its baseline.

It also measures the transport floor: the graph's four hops of blocks (two of five
channels, two of one) through the DDS runtime between two processes that do nothing else,
in CPU seconds per simulated second, and with the devices alone the rate no graph of separate
processes on this machine's cores can pass; and how the five-process sweep's cost grows with
the number of sections (5, 10, 20), of modes (30, 60, 120) and the sample rate (1, 2, 5 MHz).

    python bench/bench_graph.py          # the above
    python bench/bench_graph.py --flow   # sweep rate by block size and blocks in flight
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import yaml

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as tube-modal run does for its nodes

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))

import docs_section

from tube_modal_ros.config import default_config
from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.nodes import GRAPH
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.runtime.interfaces import srv
from tube_modal_ros.runtime.memory import keep_freed_blocks
from tube_modal_ros.suite import Suite, SuiteClient, run_command

ROOT = Path(__file__).resolve().parent.parent
SIMULATED_S = 0.5
BLOCK = 20000  # the frf_identifier's default sweep.block_samples


REPEATS = 3  # timed sweeps per figure (the median; the machine's speed varies)


def devices_only() -> float:
    bench = Bench(modal_model(Scanner.pt130(), n_modes=30, channels=True))
    ex = multisine(5, resolution_hz=500.0, periods=240, transient_periods=10)
    rates = []
    for _ in range(REPEATS):
        bench.reset()
        start = time.perf_counter()
        for first in range(0, ex.total_samples, BLOCK):
            bench.step(first, ex.sample_major(first, BLOCK))
        rates.append(SIMULATED_S / (time.perf_counter() - start))
    return statistics.median(rates)


def timed_sweeps(client: SuiteClient) -> float:
    """Median x real time of REPEATS sweeps."""
    rates = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        client.sweep(per_section=True)
        rates.append(SIMULATED_S / (time.perf_counter() - start))
    return statistics.median(rates)


def through_graph(processes: bool, domain: int) -> tuple[float, float]:
    with Suite(default_config("pt130"), domain_id=domain, processes=processes):
        client = SuiteClient(domain_id=domain)
        try:
            client.sweep(per_section=True)  # discovery, first-touch costs
            sweep_rate = timed_sweeps(client)
            start = time.perf_counter()
            reply = client.call(
                "retune", srv.Retune.Request(suppress_modes=[2], positive=True), 600.0
            )
            retune_s = time.perf_counter() - start
            assert reply.success, reply.message
        finally:
            client.close()
    return sweep_rate, retune_s


def flow_scan(domain: int, blocks=(5000, 10000, 20000, 50000), depths=(2, 4, 8, 16)) -> None:
    """Sweep rate in five processes for each block size and in-flight depth of the
    frf_identifier's flow control (``sweep.block_samples``, ``sweep.in_flight``)."""
    base = default_config("pt130").read_text()
    rates: dict[tuple[int, int], float] = {}
    with tempfile.TemporaryDirectory() as folder:
        for k, (block, depth) in enumerate((b, d) for b in blocks for d in depths):
            params = Path(folder) / f"flow_{block}_{depth}.yaml"
            params.write_text(
                base
                + "/**/frf_identifier:\n  ros__parameters:\n"
                + f"    sweep.block_samples: {block}\n    sweep.in_flight: {depth}\n"
            )
            with Suite(params, domain_id=domain + k % 2, processes=True):
                client = SuiteClient(domain_id=domain + k % 2)
                try:
                    client.sweep(per_section=True)
                    rates[block, depth] = timed_sweeps(client)
                finally:
                    client.close()
    print("0.5 s sweep, five processes, x real time by block size (rows) and blocks in flight:")
    print("  block   " + "".join(f"{d:>8d}" for d in depths))
    for block in blocks:
        print(f"  {block:>6d}  " + "".join(f"{rates[block, d]:8.2f}" for d in depths))
    best = max(rates, key=rates.__getitem__)
    print(f"  fastest: {best[0]} samples, {best[1]} in flight ({rates[best]:.2f} x real time)")


def _hop_process(role: str, channels: int, domain: int, blocks: int) -> None:
    """One side of a hop (``--hop writer|reader``): prints its CPU seconds per block."""
    import numpy as np

    from tube_modal_ros.runtime import api
    from tube_modal_ros.runtime.dds.qos import HistoryPolicy, QoSProfile
    from tube_modal_ros.runtime.interfaces import msg

    keep_freed_blocks()
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL)  # lossless: every block is counted
    context = api.Context()
    context.init([], domain_id=domain)
    node = api.Node(f"hop_{role}", context=context)
    if role == "writer":
        publisher = node.create_publisher(msg.SignalBlock, "hop", qos)
        while not publisher.get_subscription_count():
            time.sleep(0.01)
        time.sleep(0.5)  # the reader's side of discovery settles
        data = np.random.default_rng(0).standard_normal(channels * BLOCK)
        block = msg.SignalBlock(channels=channels, sample_rate=1e6, unit="V", data=data)
        start = time.process_time()
        for k in range(blocks):
            block.first_sample = k * BLOCK
            publisher.publish(block)
        publisher.wait_for_acknowledgments(30.0)
        per_block = (time.process_time() - start) / blocks
    else:
        arrived: list[int] = []
        node.create_subscription(
            msg.SignalBlock, "hop", lambda b: arrived.append(len(b.data)), qos
        )
        executor = api.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        while not arrived:
            executor.spin_once(0.2)
        start, first = time.process_time(), len(arrived)
        deadline = time.monotonic() + 60
        while len(arrived) < blocks and time.monotonic() < deadline:
            executor.spin_once(0.2)
        per_block = (time.process_time() - start) / max(1, len(arrived) - first)
    context.shutdown()
    print(json.dumps({"cpu_s_per_block": per_block}), flush=True)


def hop_cost(channels: int, domain: int, blocks: int = 150) -> float:
    """CPU seconds per block of ``channels`` x BLOCK samples, writer and reader together."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    sides = [
        subprocess.Popen(
            [sys.executable, __file__, "--hop", role, str(channels), str(domain), str(blocks)],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        for role in ("reader", "writer")
    ]
    total = 0.0
    for side in sides:
        out, _ = side.communicate(timeout=180)
        total += json.loads(out.strip().splitlines()[-1])["cpu_s_per_block"]
    return total


def transport_floor(domain: int, devices_rate: float) -> float:
    """Print the CPU the graph's four hops cost with nothing else, and the rate bound."""
    per_s = 1e6 / BLOCK  # blocks per simulated second at 1 MHz
    five, one = hop_cost(5, domain), hop_cost(1, domain + 1)
    floor = per_s * 2 * (five + one)
    devices = 1 / devices_rate
    cores = os.cpu_count() or 1
    bound = cores / (floor + devices)
    print(
        f"transport floor: one hop of 5 x {BLOCK} samples {five * 1e6:.0f} us CPU per block, "
        f"of 1 x {BLOCK} {one * 1e6:.0f} us (writer and reader process, nothing else)"
    )
    print(
        f"  the graph's four hops {floor:.3f} CPU-s per simulated second + devices alone "
        f"{devices:.3f} -> at most {bound:.2f} x real time on {cores} cores, before any node logic"
    )
    return bound


def _variant(base: dict, sections: float = 5, modes: float = 30, rate_hz: float = 1e6) -> dict:
    """The suite's parameters with another section count, mode count or sample rate."""
    params = copy.deepcopy(base)
    scanner = params["/**"]["ros__parameters"]["scanner"]
    scanner["sections"]["count"] = int(sections)
    if sections != 5:
        scanner["sections"]["gap_mm"] = 0.1  # as bench_devices' scaling
    mismatch = params["/**/amplifier"]["ros__parameters"]["phase_mismatch_deg"]
    params["/**/amplifier"]["ros__parameters"]["phase_mismatch_deg"] = [
        mismatch[k % len(mismatch)] for k in range(int(sections))
    ]
    params["/**/plant_sim"]["ros__parameters"]["model"]["modes"] = int(modes)
    for name in ("amplifier", "plant_sim", "sensor", "frf_identifier"):
        params.setdefault(f"/**/{name}", {"ros__parameters": {}})
        params[f"/**/{name}"]["ros__parameters"]["sample_rate_hz"] = rate_hz
    return params


def graph_scaling(domain: int) -> None:
    """Five-process sweep rate for more sections, more modes and higher sample rates."""
    base = yaml.safe_load(default_config("pt130").read_text())
    variants: list[tuple[str, dict[str, float]]] = [
        ("5 sections, 30 modes, 1 MHz", {}),
        ("10 sections", {"sections": 10}),
        ("20 sections", {"sections": 20}),
        ("60 modes", {"modes": 60}),
        ("120 modes", {"modes": 120}),
        ("2 MHz", {"rate_hz": 2e6}),
        ("5 MHz", {"rate_hz": 5e6}),
    ]
    print(
        "five processes, 0.5 s sweeps: x real time, and cost per simulated second"
        " vs 5 sections / 30 modes / 1 MHz"
    )
    reference = None
    with tempfile.TemporaryDirectory() as folder:
        for k, (label, change) in enumerate(variants):
            params = Path(folder) / f"variant_{k}.yaml"
            params.write_text(yaml.safe_dump(_variant(base, **change)))
            with Suite(params, domain_id=domain + k % 2, processes=True):
                client = SuiteClient(domain_id=domain + k % 2)
                try:
                    client.sweep(per_section=True)
                    rate = timed_sweeps(client)
                finally:
                    client.close()
            reference = reference or rate
            print(f"  {label:<30} {rate:6.2f} x real time   cost x{reference / rate:.2f}")


NODES = GRAPH
PROFILER = ROOT / "bench" / "sampling_profile.py"


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _rss_mb(pid: int) -> tuple[float, float]:
    """(resident, peak resident) MB of a process (/proc/PID/status VmRSS, VmHWM)."""
    values = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            values[key] = int(rest.split()[0]) / 1024
    return values["VmRSS"], values["VmHWM"]


def profiled_graph(domain: int, out_dir: Path, sweeps: int = 5) -> dict:
    """The five nodes in separate processes under the sampling profiler: CPU seconds per
    simulated second of each, split by category, and resident memory after each sweep."""
    out_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "OPENBLAS_NUM_THREADS": "1"}
    children = {}
    for name in NODES:
        command = [
            sys.executable,
            str(PROFILER),
            str(out_dir / f"{name}.json"),
            *run_command(name, default_config("pt130"), "tube")[3:],
        ]
        children[name] = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL)
    client = SuiteClient(domain_id=domain)
    memory: dict[str, list[float]] = {name: [] for name in NODES}
    try:
        client.sweep(per_section=True)  # discovery, first-touch costs
        for child in children.values():
            child.send_signal(signal.SIGUSR1)
        cpu0 = {name: _cpu_s(c.pid) for name, c in children.items()}
        start = time.perf_counter()
        for k in range(sweeps):
            client.sweep(per_section=True)
            if k == 1:
                wall = time.perf_counter() - start
                cpu1 = {name: _cpu_s(c.pid) for name, c in children.items()}
                for child in children.values():
                    child.send_signal(signal.SIGUSR2)
            for name, child in children.items():
                memory[name].append(_rss_mb(child.pid)[0])
        peak = {name: _rss_mb(c.pid)[1] for name, c in children.items()}
    finally:
        client.close()
        for child in children.values():
            child.send_signal(signal.SIGINT)
        for child in children.values():
            child.wait(30)
    simulated = 2 * SIMULATED_S
    nodes = {}
    for name in NODES:
        counts = json.loads((out_dir / f"{name}.json").read_text())["counts"]
        busy = sum(counts.values()) or 1
        cpu = (cpu1[name] - cpu0[name]) / simulated
        nodes[name] = {
            "cpu_s_per_s": cpu,
            "split": {k: v / busy for k, v in sorted(counts.items(), key=lambda kv: -kv[1])},
            "rss_mb": memory[name],
            "peak_mb": peak[name],
        }
    return {"rate": simulated / wall, "nodes": nodes}


def print_profile(profile: dict) -> None:
    cores = os.cpu_count() or 1
    total = sum(n["cpu_s_per_s"] for n in profile["nodes"].values())
    print(
        f"profile of two 0.5 s sweeps, five processes ({profile['rate']:.2f} x real time): "
        f"CPU seconds per simulated second"
    )
    for name, node in profile["nodes"].items():
        split = ", ".join(f"{k} {v:.0%}" for k, v in node["split"].items() if v >= 0.02)
        print(f"  {name:<15} {node['cpu_s_per_s']:6.2f}   {split}")
    print(
        f"  {'all':<15} {total:6.2f}   -> at most {cores / total:.2f} x real time on {cores} cores"
    )
    print("resident memory (MB) after each of five consecutive sweeps, and the peak:")
    for name, node in profile["nodes"].items():
        rss = " ".join(f"{m:6.1f}" for m in node["rss_mb"])
        growth = node["rss_mb"][-1] - node["rss_mb"][1]
        print(f"  {name:<15} {rss}   peak {node['peak_mb']:6.1f}   growth {growth:+.1f}")


@contextlib.contextmanager
def ros2_nodes(env: dict[str, str], runtime: str, namespace: str, names=NODES):
    """The suite's nodes as separate processes: ``ros2 run`` (rclpy) or ``tube-modal run``."""
    children = []
    for name in names:
        if runtime == "rclpy":
            argv = [
                "ros2",
                "run",
                "tube_modal_ros",
                name,
                "--ros-args",
                "--params-file",
                "config/pt130.yaml",
                "-r",
                f"__ns:=/{namespace}",
            ]
        else:
            argv = run_command(name, "config/pt130.yaml", namespace)
        children.append(
            subprocess.Popen(
                argv,
                cwd=ROOT,
                env={**env, "TUBE_MODAL_RUNTIME": runtime},
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
    try:
        yield children
    finally:
        for child in children:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(child.pid, signal.SIGINT)
        for child in children:
            try:
                child.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)


def rclpy_sweep(env: dict[str, str], domain: int) -> float:
    with ros2_nodes(env, "rclpy", "tube"):
        client = SuiteClient(domain_id=domain)
        try:
            client.sweep(per_section=True)
            return timed_sweeps(client)
        finally:
            client.close()


def round_trip(env: dict[str, str], runtime: str) -> dict[str, float]:
    with ros2_nodes(env, runtime, "rt", names=("amplifier",)):
        done = subprocess.run(
            [
                sys.executable,
                str(ROOT / "bench" / "ros2_probe.py"),
                "roundtrip",
                "/rt/set_gains",
                "200",
            ],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
        )
    return json.loads(done.stdout.strip().splitlines()[-1])


def ros2_part(many: float, base: float) -> None:
    from ros2_tree import Ros2UnavailableError, ros2_tree

    try:
        tree = ros2_tree("humble")
    except Ros2UnavailableError as exc:
        print(f"rclpy runtime: not measured ({exc})")
        return
    domain = 190 + os.getpid() % 30
    env = {
        **tree.env,
        "ROS_LOCALHOST_ONLY": "1",
        "ROS_DOMAIN_ID": str(domain),
        "OPENBLAS_NUM_THREADS": "1",
    }
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    rate = rclpy_sweep(env, domain)
    print(f"  five nodes under rclpy, one each    {rate:6.2f} x real time  {rate / base:5.2f}")
    print(f"  DDS runtime / rclpy (separate processes): {many / rate:.2f}")
    rmw = round_trip(env, "rclpy")
    dds = round_trip(env, "dds")
    print("set_gains round trip from an rclpy client (median, 90th percentile of 200 calls):")
    for label, value in (
        ("to rclpy amplifier (baseline)", rmw),
        ("to DDS-runtime amplifier", dds),
    ):
        print(f"  {label:<34} {value['median_ms']:6.2f} ms  {value['p90_ms']:6.2f} ms")
    print(f"  ratio DDS runtime / rclpy: {dds['median_ms'] / rmw['median_ms']:.2f}")
    print(
        f"target: round trip to the DDS runtime under 10 ms -> {dds['median_ms']:.2f} ms "
        f"({'met' if dds['median_ms'] < 10 else 'NOT met'})"
    )


def main() -> None:
    warnings.simplefilter("ignore", ThinShellWarning)
    keep_freed_blocks()  # as `tube-modal` and every node process do (baseline included)
    domain = 150 + os.getpid() % 40
    if sys.argv[1:2] == ["--hop"]:
        role, channels, hop_domain, blocks = sys.argv[2:6]
        _hop_process(role, int(channels), int(hop_domain), int(blocks))
        return
    if "--flow" in sys.argv[1:]:
        flow_scan(domain)
        return
    base = devices_only()
    one, retune_one = through_graph(False, domain)
    many, retune_many = through_graph(True, domain + 1)
    print(f"0.5 s sweep at 1 MHz, 5 sections, {BLOCK}-sample blocks:")
    print(f"  devices in one loop (no messages)   {base:6.2f} x real time  (baseline)")
    print(f"  five nodes, one process             {one:6.2f} x real time  {one / base:5.2f}")
    print(f"  five nodes, one process each        {many:6.2f} x real time  {many / base:5.2f}")
    print(
        f"full retune (3 sweeps + fit + optimise + set_gains): {retune_one:.2f} s in one "
        f"process, {retune_many:.2f} s in separate processes"
    )
    print(
        f"target: >= 5 x real time in separate processes -> {many:.2f} "
        f"({'met' if many >= 5 else 'NOT met'})"
    )
    transport_floor(domain + 3, base)
    with tempfile.TemporaryDirectory() as folder:
        print_profile(profiled_graph(domain + 2, Path(folder)))
    graph_scaling(domain + 6)
    ros2_part(many, base)


if __name__ == "__main__":
    docs_section.run(main, __file__)

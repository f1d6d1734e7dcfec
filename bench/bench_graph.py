"""Sweeps through the five nodes over DDS: simulated time per wall time, and a retune.

A 0.5 s sweep at 1 MHz (five sections, 5000-sample blocks, flow-controlled) through
amplifier -> plant_sim -> sensor -> frf_identifier, with every node in this process and
with one process per node, then the wall time of a full retune (three sweeps, the fit,
the optimisation, set_gains). Baseline in the same run: the same bench (devices only, no
messages) driven block by block in one loop, which bounds what the graph could reach.

    python bench/bench_graph.py
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as tube-modal run does for its nodes

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tube_modal_ros.config import default_config
from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.physics.modal import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.runtime.interfaces import srv
from tube_modal_ros.suite import Suite, SuiteClient

SIMULATED_S = 0.5
BLOCK = 5000  # the frf_identifier's default sweep.block_samples


def devices_only() -> float:
    bench = Bench(modal_model(Scanner.pt130(), n_modes=30, channels=True))
    ex = multisine(5, resolution_hz=500.0, periods=240, transient_periods=10)
    start = time.perf_counter()
    for first in range(0, ex.total_samples, BLOCK):
        bench.step(first, ex.samples(first, BLOCK))
    return SIMULATED_S / (time.perf_counter() - start)


def through_graph(processes: bool, domain: int) -> tuple[float, float]:
    with Suite(default_config("pt130"), domain_id=domain, processes=processes):
        client = SuiteClient(domain_id=domain)
        try:
            client.sweep(per_section=True)  # discovery, first-touch costs
            start = time.perf_counter()
            client.sweep(per_section=True)
            sweep_rate = SIMULATED_S / (time.perf_counter() - start)
            start = time.perf_counter()
            reply = client.call(
                "retune", srv.Retune.Request(suppress_modes=[2], positive=True), 600.0
            )
            retune_s = time.perf_counter() - start
            assert reply.success, reply.message
        finally:
            client.close()
    return sweep_rate, retune_s


def main() -> None:
    warnings.simplefilter("ignore", ThinShellWarning)
    base = devices_only()
    domain = 150 + os.getpid() % 40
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


if __name__ == "__main__":
    main()

"""Streaming plant speed (5 inputs, 30 modes, 1 MHz) and FRF estimation throughput.

Baseline, measured in the same run: python-control's ``forced_response`` on the same
discrete system (the ZOH discretisation of the modal state space), on a shorter signal
(it steps sample by sample in Python), scaled to simulated seconds per wall second.

    python bench/bench_devices.py
"""

from __future__ import annotations

import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import control

from tube_modal_ros.devices.plant import Plant
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.identification.frf import per_line, welch_h1
from tube_modal_ros.physics.modal import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

FS = 1e6


def rate(call, simulated_s: float, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return simulated_s / statistics.median(times)


def main() -> None:
    warnings.simplefilter("ignore", ThinShellWarning)
    model = modal_model(Scanner.pt130(), n_modes=30)
    rng = np.random.default_rng(0)
    rows = []
    for block in (1_000, 10_000, 200_000):
        plant = Plant(model, FS)
        signal = rng.standard_normal((block, 5))
        state = {"next": 0}
        blocks = max(1, 200_000 // block)

        def run(plant=plant, signal=signal, state=state, blocks=blocks) -> None:
            for _ in range(blocks):
                plant.process_samples(state["next"], signal)
                state["next"] += signal.shape[0]

        rows.append((f"plant, {block}-sample blocks", rate(run, blocks * block / FS)))
    ss = model.state_space()
    discrete = control.sample_system(ss, 1 / FS, method="zoh")
    short = rng.standard_normal((5, 20_000))
    baseline = rate(lambda: control.forced_response(discrete, U=short), short.shape[1] / FS, 3)
    rows.append(("python-control forced_response", baseline))
    print("simulated seconds per wall second (5 inputs, 30 modes, 1 MHz):")
    for name, value in rows:
        print(f"  {name:<34} {value:10.1f} x real time   {value / baseline:8.1f} x baseline")
    best = max(v for _, v in rows[:-1])
    print(
        f"target: >= 100 x real time and >= 10 x forced_response -> {best:.1f} x real time, "
        f"{best / baseline:.0f} x forced_response"
    )

    ex = multisine(5, resolution_hz=500.0, periods=240, transient_periods=10)
    y = rng.standard_normal(ex.total_samples)
    per_line_rate = rate(lambda: per_line(ex, y), 1.0) * ex.total_samples
    u = rng.standard_normal((5, 500_000))
    welch_rate = rate(lambda: welch_h1(u, u[0], FS, nperseg=4096), 1.0, 3) * u.shape[1]
    print("FRF estimation throughput (samples of output per second):")
    print(f"  per-line multisine, 5 inputs      {per_line_rate / 1e6:8.1f} M samples/s")
    print(f"  Welch H1, 5 inputs                {welch_rate / 1e6:8.1f} M samples/s")


if __name__ == "__main__":
    main()

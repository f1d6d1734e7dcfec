"""Streaming plant speed (5 inputs, 30 modes, 1 MHz) and FRF estimation throughput.

Baseline, measured in the same run: python-control's ``forced_response`` on the same
discrete system (the first-order-hold discretisation of the modal state space that the plant
uses), on a shorter signal (it steps sample by sample in Python), scaled to simulated
seconds per wall second. Also: how the plant's cost grows with the number of sections (5,
10, 20), of modes (30, 60, 120) and with the sample rate (1, 2, 5 MHz).

    python bench/bench_devices.py
"""

from __future__ import annotations

import os
import statistics
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as in every node process

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import control
import docs_section

from tube_modal_ros.devices.plant import Plant
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.identification.frf import per_line, welch_h1
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

FS = 1e6


def rate(call, simulated_s: float, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return simulated_s / statistics.median(times)


def _plant_rate(model, block: int, fs: float) -> float:  # type: ignore[no-untyped-def]
    """Simulated seconds per wall second of the plant on ``block``-sample blocks at ``fs``."""
    plant = Plant(model, fs)
    signal = np.random.default_rng(1).standard_normal((block, model.n_inputs))
    blocks = max(4, 1_000_000 // block)  # 1 s simulated: long enough to time steadily
    state = {"next": 0}

    def run() -> None:
        for _ in range(blocks):
            plant.process(state["next"], signal)
            state["next"] += block

    return rate(run, blocks * block / fs)


def scaling(model) -> None:  # type: ignore[no-untyped-def]
    """How the plant's cost grows with sections, modes and sample rate (5000-sample blocks)."""
    print(
        "plant cost scaling, 5000-sample blocks (x real time; cost per sample vs 5 / 30 / 1 MHz):"
    )
    base = _plant_rate(model, 5000, FS)
    print(f"  5 sections, 30 modes, 1 MHz       {base:8.1f} x real time   cost x1.00")
    for sections in (10, 20):
        scanner = Scanner.from_parameters(
            {"scanner.sections.count": sections, "scanner.sections.gap_mm": 0.1}
        )
        m = modal_model(scanner, n_modes=30)
        r = _plant_rate(m, 5000, FS)
        print(
            f"  {sections:2d} sections, 30 modes, 1 MHz      {r:8.1f} x real time   "
            f"cost x{base / r:.2f}"
        )
    for modes in (60, 120):
        m = modal_model(Scanner.pt130(), n_modes=modes)
        r = _plant_rate(m, 5000, FS)
        print(
            f"  5 sections, {modes:3d} modes, 1 MHz      {r:8.1f} x real time   "
            f"cost x{base / r:.2f}"
        )
    for fs in (2e6, 5e6):
        r = _plant_rate(model, 5000, fs)
        # at fs the plant must run fs / 1e6 times as many samples per simulated second
        print(
            f"  5 sections, 30 modes, {fs / 1e6:.0f} MHz       {r:8.1f} x real time   "
            f"cost per sample x{base / r / (fs / FS):.2f}"
        )


def breakdown(model) -> None:  # type: ignore[no-untyped-def]
    """Where a 5000-sample block's time goes, and the bound that the arithmetic sets.

    The block product (forced response and state increments of every chunk) is one
    floating-point matrix product; its rate is compared with a large square product's in
    the same run (the machine's attainable rate), which bounds the plant from above.
    """
    block = 5000
    plant = Plant(model, FS)
    v = np.random.default_rng(2).standard_normal((block, model.n_inputs))
    p = plant.chunk
    full = block // p
    rows = v.reshape(full, p * model.n_inputs)
    matrix = plant._chunk_matrix
    product = rows @ matrix
    increments = product[:, p:].view(complex)
    starts = plant._scan(plant.state, increments)

    def per_block(call, repeats: int = 200) -> float:  # type: ignore[no-untyped-def]
        call()
        times = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(repeats):
                call()
            times.append((time.perf_counter() - start) / repeats)
        return min(times)

    whole = per_block(lambda: plant._run(v))
    parts = {
        "block product": per_block(lambda: rows @ matrix),
        "scan of chunk states": per_block(lambda: plant._scan(plant.state, increments)),
        "free response": per_block(lambda: starts[:full].view(float) @ plant._free),
    }
    square = np.random.default_rng(3).standard_normal((600, 600))
    peak = 2 * 600**3 / per_block(lambda: square @ square, 10)
    flops = 2 * rows.shape[0] * rows.shape[1] * matrix.shape[1]
    budget = block / FS / 50
    print(
        f"plant, one {block}-sample block: {whole * 1e6:.0f} us "
        f"(50 x real time allows {budget * 1e6:.0f} us)"
    )
    for name, seconds in parts.items():
        print(f"  {name:<22} {seconds * 1e6:7.0f} us")
    print(f"  rest (checks, tail)    {(whole - sum(parts.values())) * 1e6:7.0f} us")
    print(
        f"  block product: {flops / 1e6:.1f} Mflop at {flops / parts['block product'] / 1e9:.1f} "
        f"GFLOP/s, a 600 x 600 product here {peak / 1e9:.1f} GFLOP/s: at that rate the product "
        f"alone takes {flops / peak * 1e6:.0f} us -> at most {block / FS / (flops / peak):.0f} x "
        "real time for the whole plant"
    )


def main() -> None:
    warnings.simplefilter("ignore", ThinShellWarning)
    model = modal_model(Scanner.pt130(), n_modes=30)
    rng = np.random.default_rng(0)
    rows = []
    for block in (1_000, 5_000, 10_000, 200_000):
        plant = Plant(model, FS)
        signal = rng.standard_normal((block, 5))
        state = {"next": 0}
        blocks = max(5, 1_000_000 // block)

        def run(plant=plant, signal=signal, state=state, blocks=blocks) -> None:
            for _ in range(blocks):
                plant.process(state["next"], signal)
                state["next"] += signal.shape[0]

        rows.append((f"plant, {block}-sample blocks", rate(run, blocks * block / FS)))
    ss = model.state_space()
    discrete = control.sample_system(ss, 1 / FS, method="foh")
    short = rng.standard_normal((5, 20_000))
    baseline = rate(lambda: control.forced_response(discrete, U=short), short.shape[1] / FS, 3)
    rows.append(("python-control forced_response", baseline))
    print("simulated seconds per wall second (5 inputs, 30 modes, 1 MHz):")
    for name, value in rows:
        print(f"  {name:<34} {value:10.1f} x real time   {value / baseline:8.1f} x baseline")
    at_5000 = dict(rows)["plant, 5000-sample blocks"]
    print(
        f"target: >= 50 x real time at 5000-sample blocks -> {at_5000:.1f} x real time "
        f"({'met' if at_5000 >= 50 else 'NOT met'}), {at_5000 / baseline:.0f} x forced_response"
    )

    ex = multisine(5, resolution_hz=500.0, periods=240, transient_periods=10)
    y = rng.standard_normal(ex.total_samples)
    per_line_rate = rate(lambda: per_line(ex, y), 1.0) * ex.total_samples
    u = rng.standard_normal((5, 500_000))
    welch_rate = rate(lambda: welch_h1(u, u[0], FS, nperseg=4096), 1.0, 3) * u.shape[1]
    breakdown(model)
    scaling(model)
    print("FRF estimation throughput (samples of output per second):")
    print(f"  per-line multisine, 5 inputs      {per_line_rate / 1e6:8.1f} M samples/s")
    print(f"  Welch H1, 5 inputs                {welch_rate / 1e6:8.1f} M samples/s")


if __name__ == "__main__":
    docs_section.run(main, __file__)

"""The closed z loop at 1 MHz with 30 modes, and a 256 x 256 image at 10 lines/s.

Baseline, measured in the same run: the same sample loop (``zloop.kernel.run_block`` and
its helpers) run by the Python interpreter instead of compiled (their ``py_func``), on a
shorter signal, scaled to simulated seconds per wall second. Also the open-loop bench
(block algorithm, no feedback possible) for scale. Targets: the closed loop at least 5 x
real time; the image in under a minute of wall time.

    python bench/bench_zloop.py
"""

from __future__ import annotations

import os
import statistics
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import docs_section

from tube_modal_ros.devices.bench import BenchTruth
from tube_modal_ros.physics.scanner import Scanner
from tube_modal_ros.zloop import kernel
from tube_modal_ros.zloop.controller import Controller, Notch
from tube_modal_ros.zloop.loop import ZLoop
from tube_modal_ros.zloop.scan import Grating, ScanSettings, raster_scan

FS = 1e6


def _rate(call, simulated_s: float, repeats: int = 5) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return simulated_s / statistics.median(times)


def main() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scanner = Scanner.pt130()
        truth = BenchTruth()
        bench = truth.bench(scanner, truth.model(scanner))
    controller = Controller("I+notch", ki=2e12, notches=(Notch(19.27e3, 0.4, 60.0),))
    loop = ZLoop(bench, np.ones(5), controller)
    modes = bench.plant.lam.size
    loop.run(samples=1000)  # compiled (or loaded from the cache) before timing
    n = 1_000_000
    reference = 1e-9 * np.random.default_rng(1).standard_normal(n)
    compiled = _rate(lambda: loop.run(reference=reference), n / FS)

    short = 5_000
    loop_module = sys.modules[ZLoop.__module__]
    compiled_parts = {name: getattr(kernel, name) for name in ("_sos", "_tdf2", "_tube")}
    fast = kernel.run_block
    try:  # every part of the loop as plain Python
        for name, part in compiled_parts.items():
            setattr(kernel, name, part.py_func)
        loop_module.run_block = fast.py_func  # type: ignore[attr-defined]
        interpreted = _rate(lambda: loop.run(reference=reference[:short]), short / FS, 3)
    finally:
        for name, part in compiled_parts.items():
            setattr(kernel, name, part)
        loop_module.run_block = fast  # type: ignore[attr-defined]

    bench.reset()
    drive = np.random.default_rng(2).standard_normal((n, 5))
    open_loop = _rate(lambda: bench.run(drive, block=20_000), n / FS, 3)
    print(f"closed z loop, 1 MHz, {modes} modes, 5 channels (simulated s per wall s):")
    print(f"  compiled sample loop              {compiled:8.2f} x real time")
    print(f"  the same loop interpreted         {interpreted:8.4f} x real time (baseline)")
    print(f"  open-loop bench, block algorithm  {open_loop:8.2f} x real time (no feedback)")
    print(
        f"target: >= 5 x real time -> {compiled:.2f} x "
        f"({'met' if compiled >= 5 else 'NOT met'}), {compiled / interpreted:.0f} x the baseline"
    )
    bench.reset()
    image_loop = ZLoop(bench, np.ones(5), controller, contact=True)
    settings = ScanSettings(pixels=256, lines=256, line_rate_hz=10.0)
    start = time.perf_counter()
    result = raster_scan(image_loop, Grating(), settings, 1.07e-8)
    wall = time.perf_counter() - start
    simulated = settings.lines / settings.line_rate_hz
    print(
        f"256 x 256 grating at 10 lines/s ({simulated:.1f} s of scan): {wall:.1f} s wall "
        f"({simulated / wall:.2f} x real time); target < 60 s -> "
        f"{'met' if wall < 60 else 'NOT met'}; {result.summary()}"
    )


if __name__ == "__main__":
    docs_section.run(main, __file__)

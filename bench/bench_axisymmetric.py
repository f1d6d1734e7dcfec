"""Axisymmetric model: time and peak memory for the first 20 modes at three mesh densities.

Next to it, in the same run, the 1D shell model (FE) of the same scanner. "Converged" values
come from a mesh four times finer than the default; the target is the default mesh under
10 s and 2 GB with the first 10 frequencies within 1 % of them.

    python bench/bench_axisymmetric.py
"""

from __future__ import annotations

import resource
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import docs_section

from tube_modal_ros.physics.axisymmetric import solve_axisymmetric
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.physics.shell import discretize, solve_modes


def measure(call) -> tuple[float, float, object]:
    tracemalloc.start()
    start = time.perf_counter()
    result = call()
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return seconds, peak / 1e6, result


def main() -> None:
    warnings.simplefilter("ignore", ThinShellWarning)
    scanner = Scanner.pt130()
    h = scanner.tube.thickness_m
    default = h / 3
    converged = solve_axisymmetric(
        scanner, n_modes=20, element_size_m=default / 4, use_cache=False
    ).natural_frequency_hz
    print("first 20 modes, PT130 with the 0.76 mm steel disk (flexible)")
    print(f"{'mesh':<22} {'dofs':>7} {'time':>8} {'peak mem':>9} {'max err (10)':>13}")
    for label, size in (
        ("half density", 2 * default),
        ("default", default),
        ("double density", default / 2),
    ):
        seconds, peak, result = measure(
            lambda s=size: solve_axisymmetric(
                scanner, n_modes=20, element_size_m=s, use_cache=False
            )
        )
        error = np.abs(result.natural_frequency_hz[:10] / converged[:10] - 1).max()
        print(f"{label:<22} {result.dofs:>7} {seconds:7.2f}s {peak:7.1f}MB {error:13.2e}")
    seconds, peak, _ = measure(lambda: solve_modes(discretize(scanner, "fe"), 20))
    print(f"{'1D shell model (FE)':<22} {'':>7} {seconds:7.2f}s {peak:7.1f}MB")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3
    print(
        f"process peak resident memory {rss:.0f} MB; target: default under 10 s and 2 GB, "
        "first 10 frequencies within 1 %"
    )


if __name__ == "__main__":
    docs_section.run(main, __file__)

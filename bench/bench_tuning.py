"""Median solve time of the gain optimisation per qpsolvers back end (n = 5, m = 10).

Baseline in the same run: scipy.optimize.lsq_linear on the same stacked problem. The
problem: the PT130 1D model, 10 target frequencies (its first 10 modes), g >= 0.

    python bench/bench_tuning.py
"""

from __future__ import annotations

import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.optimize

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import docs_section

from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.tuning.gains import (
    TuningCase,
    available_solvers,
    default_solver,
    paper_problem,
    solve,
)


def median_us(call, repeats: int = 300) -> float:
    for _ in range(10):
        call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def main() -> None:
    warnings.simplefilter("ignore", ThinShellWarning)
    model = modal_model(Scanner.pt130(), n_modes=30)
    case = TuningCase("ten targets", (1,), tuple(range(2, 11)), positive=True)
    problem = paper_problem(model.frequency_response, model.natural_frequency_hz, case)
    a, b, _ = problem.stacked()
    baseline = median_us(lambda: scipy.optimize.lsq_linear(a, b, bounds=(0, np.inf)))
    print(f"n = {problem.n_gains} gains, m = {len(problem.frequency_hz)} target frequencies")
    print(f"  {'lsq_linear (baseline)':<24} {baseline:9.1f} us   1.00")
    for name in available_solvers():
        t = median_us(lambda name=name: solve(problem, solver=name))
        marker = "  <- default" if name == default_solver() else ""
        print(f"  {name:<24} {t:9.1f} us   {t / baseline:5.2f}{marker}")
    t = median_us(lambda: solve(problem))
    print(
        f"target: default back end under 200 us -> {t:.1f} us ({'met' if t < 200 else 'NOT met'})"
    )


if __name__ == "__main__":
    docs_section.run(main, __file__)

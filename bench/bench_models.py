"""Time to the first 20 modes of the PT130 at converged accuracy: FE and Ritz.

"Converged" means every one of the first 20 natural frequencies within 1e-4 of a reference
computed on a much finer discretisation in the same run. The baseline is a plain dense
``scipy.linalg.eigh`` of the same matrices (all eigenpairs, default driver), timed in the
same run; the ratio is ours / baseline for the eigen-solution and for the whole model
(assembly + solution + mode post-processing).

    python bench/bench_models.py
"""

from __future__ import annotations

import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import docs_section

from tube_modal_ros.physics.scanner import Load, Scanner, ThinShellWarning
from tube_modal_ros.physics.shell import discretize, solve_modes

N_MODES = 20
TOLERANCE = 1e-4


def timed(call, repeats: int = 15) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def main() -> None:
    warnings.simplefilter("ignore", ThinShellWarning)
    scanner = Scanner.pt130().with_load(Load.rigid_mass(0.64e-3))
    reference = solve_modes(discretize(scanner, "fe", elements=640), N_MODES).natural_frequency_hz
    rows = []
    for method, key, sizes in (
        ("fe", "elements", [40, 60, 80, 120]),
        ("ritz", "terms", [16, 20, 24, 30]),
    ):
        for size in sizes:
            model = discretize(scanner, method, **{key: size})
            f = solve_modes(model, N_MODES).natural_frequency_hz
            error = float(np.abs(f / reference - 1).max())
            if error > TOLERANCE:
                continue
            whole = timed(
                lambda m=method, k=key, n=size: solve_modes(
                    discretize(scanner, m, **{k: n}), N_MODES
                )
            )
            solve = timed(lambda m=model: solve_modes(m, N_MODES))
            if method == "ritz":
                plain = timed(lambda m=model: scipy.linalg.eigh(m.stiffness))
            else:
                plain = timed(lambda m=model: scipy.linalg.eigh(m.stiffness, m.mass))
            rows.append((method, key, size, model.size, error, whole, solve, plain))
            break
    print(f"first {N_MODES} modes of the PT130 (0.64 g), converged to {TOLERANCE:g}")
    print(
        f"{'method':<6} {'size':>10} {'dofs':>5} {'max err':>9} {'model':>9} "
        f"{'solve':>9} {'plain eigh':>11} {'solve/plain':>12}"
    )
    for method, key, size, dofs, error, whole, solve, plain in rows:
        print(
            f"{method:<6} {key[0]}={size:<8} {dofs:>5} {error:9.1e} {whole * 1e3:7.2f}ms "
            f"{solve * 1e3:7.2f}ms {plain * 1e3:9.2f}ms {solve / plain:12.2f}"
        )
    fe = next(r for r in rows if r[0] == "fe")
    print(
        f"target: FE model under 50 ms -> {fe[5] * 1e3:.1f} ms "
        f"({'met' if fe[5] < 0.05 else 'NOT met'})"
    )


if __name__ == "__main__":
    docs_section.run(main, __file__)

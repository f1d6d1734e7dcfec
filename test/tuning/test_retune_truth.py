"""Retune on a bench that is not the model, over 20 seeds of the realistic demo.

Each seed draws its own piezo spread and sensor noise; the amplifier has its phase mismatch.
The retune sequence (``run_retune``, as the gain_optimizer runs it) sees only the swept
measurements; its result is judged on the truth's exact response, not on its own estimate.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tube_modal_ros.devices.bench import Bench, BenchTruth
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.identification.frf import per_line
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.tuning.retune import run_retune

warnings.simplefilter("ignore", ThinShellWarning)
SECTIONS = multisine(5, resolution_hz=500.0, rms_v=5.0, periods=240, transient_periods=10)
DRIVE = multisine(1, resolution_hz=500.0, rms_v=5.0, periods=240, transient_periods=10)


class _Rig:
    """Sweeps and gains of one bench, as frf_identifier and amplifier would give them."""

    def __init__(self, bench: Bench) -> None:
        self.bench = bench
        self.gains = np.ones(bench.model.n_inputs)
        self.sweeps = 0

    def sweep(self, per_section: bool):
        self.bench.reset()
        self.sweeps += 1
        if per_section:
            run = self.bench.run(SECTIONS.sample_major(0, SECTIONS.total_samples))
            return self.sweeps, per_line(SECTIONS, run.measured_m[:, 0])
        drive = DRIVE.sample_major(0, DRIVE.total_samples) * self.gains[None, :]
        run = self.bench.run(drive)
        return self.sweeps, per_line(DRIVE, run.measured_m[:, 0], inputs=["command"])

    def apply(self, gains) -> None:
        self.gains = np.asarray(gains, dtype=float).copy()


def _truth_peaks(bench: Bench, f_modes, gains):
    """Peak above static (dB) and peak frequency around each truth mode, exact response."""
    return [bench.drive_peak(gains, f0) for f0 in f_modes]


@pytest.mark.slow
def test_retune_over_20_seeds_of_the_realistic_demo() -> None:
    scanner = Scanner.pt130()
    successes = 0
    lines = []
    for seed in range(20):
        truth = BenchTruth(spread_seed=seed, sensor_seed=seed)
        model = truth.model(scanner)
        rig = _Rig(truth.bench(scanner, model))
        outcome = run_retune(rig.sweep, rig.apply, (2,), positive=True)
        f_modes = model.natural_frequency_hz[:2]
        before = _truth_peaks(rig.bench, f_modes, np.ones(5))
        after = _truth_peaks(rig.bench, f_modes, outcome.gains)
        drop = before[1][0] - after[1][0]
        shift = after[0][1] / before[0][1] - 1
        lines.append(
            f"seed {seed:2d}: {'ok  ' if outcome.check.ok else 'FAIL'} truth mode 2 "
            f"{before[1][0]:+.1f} -> {after[1][0]:+.1f} dB, mode 1 {shift:+.4%}; "
            f"{outcome.check.reason}"
        )
        assert np.all(outcome.gains >= 0) and np.abs(outcome.gains).max() == 1.0
        if outcome.check.ok:
            successes += 1
            assert drop >= 20.0, lines[-1]
            assert abs(shift) < 0.005, lines[-1]
            assert after[1][0] < before[1][0], lines[-1]
    print("\n".join(lines))
    assert successes >= 18, "\n".join(lines)

"""Stroke-aware gains and the whole-band retune, on a bench that is not the model.

The bench is the axisymmetric solid with the flexible 0.76 mm disk, seeded piezo spread,
phase mismatch and noise; the retune sees only its sweeps. Its reported peaks are compared
with the bench's exact response, its stroke with an independent optimiser on the same
measurement, and its drift with the bench's disk made thinner and thicker.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import numpy as np
import pytest
from test_retune_truth import _Rig

from tube_modal_ros.devices.bench import BenchTruth
from tube_modal_ros.errors import TuningError
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.identification.fit import modal_fit
from tube_modal_ros.identification.frf import per_line
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.tuning.retune import (
    RobustSettings,
    _robust,
    gains_from_measurement,
    run_retune,
)
from tube_modal_ros.tuning.stroke import peaks_db, stroke_gains, tradeoff, windows

warnings.simplefilter("ignore", ThinShellWarning)
SCANNER = Scanner.pt130()
SECTIONS = multisine(5, resolution_hz=500.0, rms_v=5.0, periods=240, transient_periods=10)


@functools.cache
def _measured(seed: int = 0):
    truth = BenchTruth(spread_seed=seed, sensor_seed=seed)
    bench = truth.bench(SCANNER, truth.model(SCANNER))
    run = bench.run(SECTIONS.sample_major(0, SECTIONS.total_samples))
    response = per_line(SECTIONS, run.measured_m[:, 0])
    return bench, response, modal_fit(response, 2), float(response.frequency_hz.min())


def _exact_peaks(bench, gains, centres) -> np.ndarray:
    """The bench's exact peak above static around each centre, in the retune's windows."""
    static = abs(complex(np.asarray(gains) @ bench.frequency_response([500.0])[0][:, 0]))
    out = []
    for low, high in windows(centres):
        f = np.linspace(low, high, 4001)
        out.append(20 * math.log10(np.abs(gains @ bench.frequency_response(f)[0]).max() / static))
    return np.asarray(out)


def test_no_other_gains_keep_more_static_gain_under_the_same_limits() -> None:
    """The linear programme against a brute-force grid (gains in steps of 0.05, one of them
    1) on the exact, circular limits of the same fitted model."""
    _, _, fit, low = _measured()
    found = stroke_gains(fit, (2,), low, margin_db=1.0)
    static = np.real(fit.frequency_response([low])[0, :, 0])
    residue = fit.modes[1].residues
    tau = 10 ** (-40 / 20) * abs(residue.sum()) / static.sum()
    level = 10 ** (found.level_db / 20)
    others = [m for m in fit.all_modes if m not in fit.modes[:2]]
    rows = np.concatenate(
        [
            fit.frequency_response(
                m.natural_frequency_hz * (1 + m.damping_ratio * np.arange(-2, 3))
            )[0].T
            for m in others
        ]
    )
    steps = np.linspace(0.0, 1.0, 21)
    best, best_gains = 0.0, None
    for top in range(5):
        grid = np.stack(np.meshgrid(*[steps] * 4, indexing="ij"), axis=0).reshape(4, -1)
        g = np.insert(grid, top, 1.0, axis=0)  # (5, points)
        lifted = static @ g
        feasible = (np.abs(residue @ g) <= tau * lifted) & np.all(
            np.abs(rows @ g) <= level * lifted, axis=0
        )
        if feasible.any():
            ratio = lifted[feasible] / static.sum()
            k = int(np.argmax(ratio))
            if ratio[k] > best:
                best, best_gains = float(ratio[k]), g[:, feasible][:, k]
    print(f"linear programme x{found.static_ratio:.4f}, grid x{best:.4f} at {best_gains}")
    assert best > 0.0
    assert found.static_ratio >= best - 0.002  # nothing on the grid keeps more
    assert found.static_ratio <= best + 0.05  # and the grid comes close
    predicted = peaks_db(fit, found.gains, low)
    assert np.all(np.delete(predicted, [0, 1]) <= found.level_db + 0.05)
    assert abs(residue @ found.gains) <= 1.005 * tau * static @ found.gains


def test_stroke_falls_as_the_margin_rises() -> None:
    _, _, fit, low = _measured()
    table = tradeoff(fit, (2,), low, (0.0, 1.0, 2.0, 3.0, 10.0))
    ratios = [r for _, r in table]
    print("margin -> static gain:", table)
    assert ratios[-1] is None  # no positive gains hold mode 3 10 dB under mode 2's old peak
    ratios = ratios[:-1]
    assert all(r is not None for r in ratios)
    assert ratios == sorted(ratios, reverse=True)
    paper = gains_from_measurement(_measured()[1], (2,)).section_gains
    paper_ratio = float(np.real(fit.frequency_response([low])[0, :, 0]) @ paper / abs(paper).max())
    paper_ratio /= float(np.real(fit.frequency_response([low])[0, :, 0]).sum())
    assert ratios[1] > 1.3 * paper_ratio  # the paper's corner keeps far less at 1 dB
    with pytest.raises(TuningError, match="no positive gains suppress mode"):
        stroke_gains(fit, (2,), low, margin_db=40.0)


@pytest.mark.slow
def test_the_retune_keeps_stroke_and_checks_the_whole_band_over_10_seeds() -> None:
    lines = []
    for seed in range(10):
        bench, _, _, _ = _measured(seed)
        bench.reset()
        rig = _Rig(bench)
        outcome = run_retune(rig.sweep, rig.apply, (2,), objective="stroke", margin_db=1.0)
        centres = outcome.before.natural_frequency_hz
        before = _exact_peaks(bench, np.ones(5), centres)
        after = _exact_peaks(bench, outcome.gains, centres)
        error = max(
            np.abs(outcome.before.peak_db - before).max(),
            np.abs(outcome.after.peak_db - after).max(),
        )
        check = outcome.check
        lines.append(
            f"seed {seed}: {'ok  ' if check.ok else 'FAIL'} mode 2 {before[1]:+.1f} -> "
            f"{after[1]:+.1f} dB, worst other mode {check.worst_mode} {check.worst_peak_db:+.1f}"
            f" (limit {check.level_db:+.1f}), static x{check.static_ratio:.3f}, "
            f"reported peaks within {error:.2f} dB of the bench; {check.reason[:80]}"
        )
        if not check.ok:
            continue
        assert error <= 1.0, lines[-1]
        assert before[1] - after[1] >= 20.0, lines[-1]
        others = np.delete(after, [0, 1])
        assert others.max() <= check.level_db + 0.3, lines[-1]
        # within 5 % of the most static gain possible for the margin it reached
        reached = outcome.reference_db - others.max()
        _, _, fit, low = _measured(seed)
        best = stroke_gains(fit, (2,), low, margin_db=reached - 0.05).static_ratio
        assert check.static_ratio >= 0.95 * best, (lines[-1], best)
    print("\n".join(lines))
    assert sum(line.split()[2] == "ok" for line in lines) >= 9, "\n".join(lines)


def test_a_retune_that_leaves_mode_3_above_the_limit_is_refused_naming_it() -> None:
    """The paper's gains leave mode 3 at about +19 dB: with a 3 dB margin (limit +18.2 dB)
    the retune must fail and say which mode moved the problem."""
    bench, _, _, _ = _measured()
    bench.reset()
    rig = _Rig(bench)
    outcome = run_retune(rig.sweep, rig.apply, (2,), objective="paper", margin_db=3.0)
    assert not outcome.check.ok
    assert "mode 3 (62.4 kHz) ends at +19" in outcome.check.reason, outcome.check.reason
    assert "the problem would only move" in outcome.check.reason
    assert outcome.check.change_db[1] < -20  # mode 2 itself went down: that is not enough


# Disk thickness changes that move mode 2 by about -1, -0.5, 0, +0.5, +1 %.
_THICKNESS = (-0.0227, -0.0113, 0.0, 0.0113, 0.0227)


@functools.cache
def _drifted(seed: int) -> list:
    """(mode 2's frequency, bench) of the seed's bench with its disk thinner or thicker."""
    truth = BenchTruth(spread_seed=seed, sensor_seed=seed)
    load = SCANNER.load
    out = []
    for change in _THICKNESS:
        scanner = SCANNER.with_load(
            dataclasses.replace(load, thickness_m=load.thickness_m * (1 + change))
        )
        model = truth.model(scanner)
        out.append((float(model.natural_frequency_hz[1]), truth.bench(scanner, model)))
    return out


def _kept(states, gains) -> np.ndarray:
    """Mode 2's suppression on each drifted bench: dB below its peak with uniform drive."""
    return np.asarray(
        [b.drive_peak(np.ones(5), f2)[0] - b.drive_peak(gains, f2)[0] for f2, b in states]
    )


@pytest.mark.slow
def test_drift_of_the_disk_mode_on_the_bench_nominal_against_robust() -> None:
    """Gains tuned on the nominal bench, applied to benches whose disk is thinner or
    thicker: mode 2 moves by up to +-1 % and its shape changes with it (mixing in its
    neighbours'). Nominal: the stroke objective; robust: the response within +-1 % of mode
    2 kept down, channels down to -30/130 (what the amplifier allows at full span); over
    four spread/noise seeds."""
    lines = []
    for seed in range(4):
        _, _, fit, low = _measured(seed)
        states = _drifted(seed)
        nominal = stroke_gains(fit, (2,), low, margin_db=1.5)
        gains, depth = _robust(fit, (2,), low, 1.5, RobustSettings())
        robust_ratio = float(np.real(fit.frequency_response([low])[0, :, 0]) @ gains)
        robust_ratio /= float(np.real(fit.frequency_response([low])[0, :, 0]).sum())
        kept_nominal, kept_robust = _kept(states, nominal.gains), _kept(states, gains)
        shifts = [f2 / states[2][0] - 1 for f2, _ in states]
        lines.append(
            f"seed {seed}: mode 2 moved " + " ".join(f"{x:+.2%}" for x in shifts) + "\n"
            f"  nominal (x{nominal.static_ratio:.3f}): "
            + " ".join(f"{d:5.1f}" for d in kept_nominal)
            + f" dB\n  robust {depth:g} dB (x{robust_ratio:.3f}): "
            + " ".join(f"{d:5.1f}" for d in kept_robust)
            + " dB"
        )
        wanted = (0.01, 0.005, 0.0, 0.005, 0.01)
        assert max(abs(abs(x) - t) for x, t in zip(shifts, wanted, strict=True)) < 0.001
        assert gains.min() >= -30 / 130 - 1e-9 and gains.max() == pytest.approx(1.0)
        assert kept_nominal[2] >= 24.0, lines[-1]  # deep where it was tuned
        assert kept_nominal[[0, 4]].min() <= kept_nominal[2] - 4.0, lines[-1]  # the drift costs
        assert kept_robust.min() >= kept_nominal.min() + 1.5, lines[-1]  # wider
        assert kept_robust.min() >= 21.0, lines[-1]
        assert kept_robust[2] >= kept_nominal[2] - 1.0, lines[-1]
        assert 0.3 <= robust_ratio < nominal.static_ratio - 0.05, lines[-1]  # paid in stroke
    print("\n".join(lines))


def test_a_robust_retune_on_the_bench_pays_in_stroke_what_it_gains_in_width() -> None:
    """The robust objective through the whole retune (sweeps, gains, verifying sweep) on the
    realistic bench; with positive gains only it reaches less depth over the width."""
    bench, _, _, _ = _measured()
    outcomes = {}
    for positive in (False, True):
        bench.reset()
        rig = _Rig(bench)
        outcomes[positive] = run_retune(
            rig.sweep, rig.apply, (2,), objective="robust", positive=positive, margin_db=1.5
        )
    signed, positive_only = outcomes[False], outcomes[True]
    for outcome in outcomes.values():
        print(outcome.check.reason, outcome.gains, outcome.robust)
        assert outcome.check.ok, outcome.check.reason
        assert outcome.check.change_db[1] <= -20.0
    assert signed.robust is not None and positive_only.robust is not None
    assert signed.robust.negative == pytest.approx(30 / 130)
    assert positive_only.robust.negative == 0.0 and positive_only.gains.min() >= 0.0
    assert signed.gains.min() >= -30 / 130 - 1e-9
    assert signed.robust.depth_db > positive_only.robust.depth_db
    assert signed.check.static_ratio >= 0.3
    with pytest.raises(TuningError, match="robust width must be in"):
        RobustSettings(width=0.2)


def test_a_bench_that_changes_between_the_sweeps_fails_the_prediction_check() -> None:
    """Section gains do not move a linear plant's poles, so "mode 1 moved 0 %" alone proves
    nothing; what fails for a real reason is the verifying sweep disagreeing with what the
    per-section sweep predicts. Here the sections' piezo coefficients change (another 3 %
    spread; a section partly depoled) after the gains are applied: the frequencies stay."""
    bench, _, _, _ = _measured()
    bench.reset()
    rig = _Rig(bench)
    other = BenchTruth(spread_seed=7, piezo_spread=0.10)
    changed = other.bench(SCANNER, other.model(SCANNER))

    def apply(gains) -> None:
        rig.apply(gains)
        rig.bench = changed  # the next sweep measures the changed bench

    outcome = run_retune(rig.sweep, apply, (2,), objective="stroke", margin_db=1.0)
    assert not outcome.check.ok
    assert abs(outcome.check.mode1_shift) < 1e-4  # mode 1 did not move
    assert "where the per-section sweep predicts" in outcome.check.reason, outcome.check.reason
    assert "the bench changed between the sweeps or the fit is wrong" in outcome.check.reason

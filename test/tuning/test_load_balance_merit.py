"""Load balancing against brute force and the load-independent anti-resonance; merit."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.tuning.gains import optimize_gains
from tube_modal_ros.tuning.load_balance import sweep_disk_thickness, sweep_load_mass
from tube_modal_ros.tuning.merit import integral_bandwidth, merit, peak_gains_db

warnings.simplefilter("ignore", ThinShellWarning)
PT130 = Scanner.pt130()


def test_mode_2_approaches_the_anti_resonance_as_the_disk_thickens() -> None:
    sweep = sweep_disk_thickness(PT130, np.linspace(0.5e-3, 3e-3, 6), n_modes=20)
    distance = [p.mode2_distance_hz for p in sweep.points]
    anti = [p.anti_resonance_hz for p in sweep.points]
    assert np.all(np.diff(distance) < 0) and distance[-1] > 0
    assert max(anti) / min(anti) - 1 < 0.01
    assert np.all(np.diff(sweep.mode2_peak_db) < 0)


@pytest.mark.slow
def test_reported_optimum_matches_a_brute_force_scan() -> None:
    # With more damping the pair cancels before mode 2 reaches the anti-resonance, and the
    # peak has an interior minimum.
    coarse = sweep_disk_thickness(
        PT130, np.linspace(0.5e-3, 6e-3, 12), damping_ratio=0.03, n_modes=15
    )
    fine = sweep_disk_thickness(
        PT130, np.linspace(0.5e-3, 6e-3, 111), damping_ratio=0.03, n_modes=15
    )
    brute = fine.points[int(np.argmin(fine.mode2_peak_db))]
    print("optimum", coarse.optimum.thickness_m, "brute force", brute.thickness_m)
    assert coarse.optimum.thickness_m == pytest.approx(brute.thickness_m, abs=0.06e-3)
    assert coarse.optimum.mode2_peak_db <= brute.mode2_peak_db + 1e-3


def test_mass_sweep_shifts_mode_1_down() -> None:
    sweep = sweep_load_mass(PT130, [0.3e-3, 1e-3, 3e-3], n_modes=10)
    f1 = [p.natural_frequency_hz[0] for p in sweep.points]
    assert f1[0] > f1[1] > f1[2]


def test_modal_actuation_raises_the_integral_bandwidth() -> None:
    model = modal_model(PT130, n_modes=30)
    gains = optimize_gains(model.frequency_response, model.natural_frequency_hz, 3)
    _, uniform = integral_bandwidth(model, np.ones(5))
    _, modal = integral_bandwidth(model, gains.section_gains)
    print(f"integral bandwidth: uniform {uniform:.0f} Hz, modal actuation {modal:.0f} Hz")
    assert modal > uniform
    # Without the first-mode notch, mode 1 alone limits the gain whatever the drive.
    _, plain_uniform = integral_bandwidth(model, np.ones(5), notch_first_mode=False)
    _, plain_modal = integral_bandwidth(model, gains.section_gains, notch_first_mode=False)
    assert plain_modal == pytest.approx(plain_uniform, rel=0.05)


def test_peaks_and_phase_figures() -> None:
    model = modal_model(PT130, n_modes=20)
    peaks = peak_gains_db(model, np.ones(5), [1, 2])
    # A lightly damped mode peaks near 1 / (2 zeta) times its static share.
    assert 30 < peaks[0] < 45
    m = merit("uniform", model, np.ones(5))
    assert m.static_gain_m_per_v == pytest.approx(model.static_gain().sum())
    assert 170 < m.phase_lag_deg < 190  # past mode 1, below the anti-resonance

"""Modal model: static gain, modal sum against direct solves and state space, anti-resonances."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.linalg

from tube_modal_ros.errors import ModelError
from tube_modal_ros.physics.modal import ModalModel
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Load, Scanner, ThinShellWarning
from tube_modal_ros.physics.shell import discretize, solve_modes

warnings.simplefilter("ignore", ThinShellWarning)
PT130 = Scanner.pt130()
FREQ = np.linspace(0.0, 150e3, 301)


@pytest.fixture(scope="module")
def model() -> ModalModel:
    return modal_model(PT130, n_modes=30)


def test_static_gain_equals_a_direct_static_solve(model: ModalModel) -> None:
    direct = discretize(PT130, "fe").static_response()
    assert model.static_gain() == pytest.approx(direct, rel=1e-6)
    assert np.real(model.frequency_response([0.0])[0, :, 0]) == pytest.approx(direct, rel=1e-6)
    uniform = model.static_gain().sum()
    assert 12e-9 < uniform < 13e-9
    print(f"uniform static gain {uniform * 1e9:.3f} nm/V")


def test_truncation_keeps_the_static_gain(model: ModalModel) -> None:
    assert model.truncated(3).static_gain() == pytest.approx(model.static_gain(), rel=1e-12)


def test_sum_of_sections_equals_all_sections_driven_together(model: ModalModel) -> None:
    h = model.frequency_response(FREQ)
    together = model.with_gains(np.ones(5)).frequency_response(FREQ)
    assert together[0, 0] == pytest.approx(h[0].sum(axis=0), rel=1e-12, abs=1e-22)
    one_channel = modal_model(PT130.with_channels((1, 1, 1, 1, 1)), n_modes=30, channels=True)
    assert one_channel.input_names == ("section_1",) or one_channel.n_inputs == 1
    assert one_channel.frequency_response(FREQ)[0, 0] == pytest.approx(
        together[0, 0], rel=1e-9, abs=1e-20
    )


def test_modal_sum_equals_a_direct_harmonic_solve() -> None:
    discrete = discretize(PT130, "fe", elements=40)
    modes = solve_modes(discrete, discrete.size)
    full = ModalModel.from_shell(PT130, modes)
    assert np.abs(full.residual_m_per_v).max() < 1e-9 * np.abs(full.static_gain()).max()
    phi = modes.vectors
    zeta = full.damping_ratio
    omega = 2 * math.pi * modes.natural_frequency_hz
    m = discrete.mass
    damping = m @ phi @ np.diag(2 * zeta * omega) @ phi.T @ m
    for f in (5e3, 19.9e3, 47e3, 99e3):
        w = 2 * math.pi * f
        x = scipy.linalg.solve(discrete.stiffness - w**2 * m + 1j * w * damping, discrete.loads)
        assert full.frequency_response([f])[0, :, 0] == pytest.approx(
            discrete.output @ x, rel=1e-7
        )


def test_modal_sum_equals_the_state_space_response(model: ModalModel) -> None:
    response = model.state_space().frequency_response(2 * math.pi * FREQ)
    h_ss = np.asarray(response.frdata).reshape(1, 5, len(FREQ))
    h = model.frequency_response(FREQ)
    assert np.abs(h_ss - h).max() <= 1e-9 * np.abs(h).max()
    assert model.state_space().ninputs == 5


def _direct_response(shell, frequency_hz: float, gains=None) -> float:
    """Undamped tip response c^T (K - omega^2 M)^-1 f of a discretised shell, solved directly."""
    f = shell.loads @ (np.ones(shell.loads.shape[1]) if gains is None else np.asarray(gains))
    omega2 = (2 * math.pi * frequency_hz) ** 2
    return float(shell.output @ np.linalg.solve(shell.stiffness - omega2 * shell.mass, f))


def test_first_anti_resonance_near_c_over_2l_and_load_independent() -> None:
    c = math.sqrt(PT130.material.youngs_modulus_pa / PT130.material.density_kg_m3)
    expected = c / (2 * PT130.tube.length_m)
    firsts = []
    for mass_g in (0.3, 0.64, 1.436, 3.0):
        scanner = PT130.with_load(Load.rigid_mass(mass_g * 1e-3))
        m = modal_model(scanner, n_modes=30)
        shell = discretize(scanner)
        first = m.anti_resonances_hz()[0]
        firsts.append(first)
        # It lies between modes 1 and 2, and the discretised model's response vanishes there.
        assert m.natural_frequency_hz[0] < first < m.natural_frequency_hz[1]
        assert abs(_direct_response(shell, first)) < 1e-6 * abs(_direct_response(shell, 0.0))
    print(
        "first anti-resonance by load:",
        np.round(np.asarray(firsts) / 1e3, 3),
        "kHz; c/2L",
        round(expected / 1e3, 3),
    )
    assert firsts[1] == pytest.approx(expected, rel=0.02)
    assert max(firsts) / min(firsts) - 1 < 0.01


def test_section_groups_order_of_anti_resonances(model: ModalModel) -> None:
    # Paper section 4: sections 4-5 have an anti-resonance between modes 1 and 2,
    # sections 1-3 do not.
    f1, f2 = model.natural_frequency_hz[:2]
    top = model.anti_resonances_hz(np.array([0, 0, 0, 1.0, 1.0]))
    bottom = model.anti_resonances_hz(np.array([1.0, 1.0, 1.0, 0, 0]))
    assert np.any((top > f1) & (top < f2))
    assert not np.any((bottom > f1) & (bottom < f2))


def test_grouping_and_validation(model: ModalModel) -> None:
    grouped = model.grouped([(0, 1, 2), (3, 4)], ["low", "high"])
    h = model.frequency_response(FREQ)
    g = grouped.frequency_response(FREQ)
    assert g[0, 0] == pytest.approx(h[0, :3].sum(axis=0), rel=1e-12, abs=1e-22)
    assert grouped.input_names == ("low", "high")
    with pytest.raises(ModelError, match="outside"):
        model.grouped([(0, 7)])
    with pytest.raises(ModelError, match="gains must have 5 entries"):
        model.with_gains([1.0, 2.0])
    with pytest.raises(ModelError, match="finite and >= 0"):
        model.frequency_response([np.nan])


def test_ritz_and_fe_modal_models_agree() -> None:
    loaded = PT130.with_load(Load.rigid_mass(0.64e-3))
    fe = modal_model(loaded, "fe", 20)
    ritz = modal_model(loaded, "ritz", 20)
    assert ritz.static_gain() == pytest.approx(fe.static_gain(), rel=2e-3)
    f = np.linspace(1e3, 50e3, 50)
    assert np.abs(ritz.frequency_response(f) / fe.frequency_response(f) - 1).max() < 0.02

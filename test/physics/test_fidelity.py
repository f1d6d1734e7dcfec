"""Fidelity of the models against independent computations: the rigid tip mass in the solid
model, anti-resonances independent of the modes kept, mode characters from deformation
energy, the free top of an unloaded tube, and the lag of the simulated chain."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
import scipy.optimize

from tube_modal_ros.config import default_config
from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.devices.streams import butterworth
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Load, Scanner, ThinShellWarning
from tube_modal_ros.physics.shell import discretize

warnings.simplefilter("ignore", ThinShellWarning)
PT130 = Scanner.pt130()


def _rod_ratio(tube_mass: float, tip_mass: float) -> float:
    """First axial frequency of a clamped rod with a tip mass over that without: the root x of
    x tan x = m_rod / m_tip, over pi / 2."""
    ratio = tube_mass / tip_mass
    x = scipy.optimize.brentq(lambda x: x * math.tan(x) - ratio, 1e-6, math.pi / 2 - 1e-9)
    return x / (math.pi / 2)


def test_axisymmetric_model_carries_a_rigid_tip_mass() -> None:
    bare = replace(PT130, load=Load())
    loaded = replace(PT130, load=Load.rigid_mass(0.64e-3))
    f_bare = modal_model(bare, "axisymmetric", 4).natural_frequency_hz[0]
    f_mass = modal_model(loaded, "axisymmetric", 4).natural_frequency_hz[0]
    expected = _rod_ratio(PT130.tube_mass_kg, 0.64e-3)
    print(
        f"axisymmetric {f_bare:.0f} -> {f_mass:.0f} Hz, ratio {f_mass / f_bare:.4f}, "
        f"rod {expected:.4f}"
    )
    assert f_mass / f_bare == pytest.approx(expected, rel=0.01)
    # And it agrees with the 1D model that has always carried it.
    assert f_mass == pytest.approx(
        modal_model(loaded, n_modes=4).natural_frequency_hz[0], rel=0.005
    )


def test_anti_resonances_do_not_depend_on_the_modes_kept() -> None:
    shell = discretize(PT130)
    found = [modal_model(PT130, n_modes=n).anti_resonances_hz()[:2] for n in (6, 10, 30)]
    for zeros in found:
        np.testing.assert_allclose(zeros, found[-1], rtol=1e-9)
    # Independent check: the directly solved response changes sign through each zero.
    f = shell.loads @ np.ones(PT130.n_sections)
    for zero in found[-1]:
        values = []
        for side in (1 - 1e-4, 1 + 1e-4):
            omega2 = (2 * math.pi * zero * side) ** 2
            values.append(shell.output @ np.linalg.solve(shell.stiffness - omega2 * shell.mass, f))
        assert values[0] * values[1] < 0, zero
    assert found[-1] == pytest.approx([45.869e3, 72.123e3], rel=1e-4)


def test_mode_characters_follow_deformation_energy() -> None:
    thin = modal_model(PT130, "axisymmetric", 6)
    thick_scanner = Scanner.from_file(default_config("pt130_thick_disk"))
    thick = modal_model(thick_scanner, "axisymmetric", 6)
    # The 1.56 mm disk moves with the tube in mode 1: an axial mode, near the 1D model with
    # the disk as a rigid mass; the 0.76 mm disk bends in mode 2, far from the rigid-disk mode.
    rigid_thick = modal_model(thick_scanner, n_modes=4).natural_frequency_hz
    rigid_thin = modal_model(PT130, n_modes=4).natural_frequency_hz
    assert thick.character[0] == "axial"
    assert thick.natural_frequency_hz[0] == pytest.approx(rigid_thick[0], rel=0.03)
    assert thin.character[1] == "disk"
    assert thin.natural_frequency_hz[1] < 0.85 * rigid_thin[1]


def test_unloaded_tube_has_a_free_top_end() -> None:
    bare = replace(PT130, load=Load())

    def static(method: str) -> np.ndarray:
        m = modal_model(bare, method, 20)
        return m.modal_gain.T @ (1 / m.omega_rad_s**2) + m.residual_m_per_v

    solid = static("axisymmetric")  # the solid model has no radial hold at the top
    for method in ("fe", "ritz"):
        assert static(method)[-1] == pytest.approx(solid[-1], rel=0.01), method


def test_simulated_chain_lags_a_physical_chain_by_a_fraction_of_a_sample() -> None:
    model = modal_model(PT130, n_modes=30, channels=True)
    bench = Bench(model)
    f = np.array([19e3, 46e3, 58e3])
    w = 2 * math.pi * f
    t = 1 / bench.sample_rate_hz

    def continuous(bandwidth: float, order: int) -> np.ndarray:
        num, den = butterworth(bandwidth, order)
        return np.polyval(num, 1j * w) / np.polyval(den, 1j * w)

    # A physical chain: the DAC holds the drive (half a sample), then everything is continuous.
    physical = (
        continuous(300e3, 1)
        * model.frequency_response(f)[0][0]
        * continuous(100e3, 2)
        * np.exp(-1j * w * t / 2)
        * np.sinc(f * t)
    )
    lag = -np.angle(bench.frequency_response(f)[0][0] / physical) / (w * t)
    print("lag of the simulated chain, samples:", lag.round(3))
    assert np.all(np.abs(lag) < 0.25)

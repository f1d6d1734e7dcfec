"""Axisymmetric solid model against the 1D shell, Kirchhoff plates and its own refinement."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from tube_modal_ros.physics.axisymmetric import (
    cache_dir,
    clear_cache,
    plate_frequencies,
    solve_axisymmetric,
)
from tube_modal_ros.physics.materials import ELASTIC_MATERIALS, ElasticMaterial
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Load, Scanner, Section, ThinShellWarning
from tube_modal_ros.tuning.gains import optimize_gains

warnings.simplefilter("ignore", ThinShellWarning)
PT130 = Scanner.pt130()
STEEL = ELASTIC_MATERIALS["steel"]


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TUBE_MODAL_CACHE", str(tmp_path / "cache"))


def test_near_rigid_thick_disk_matches_the_1d_model() -> None:
    rigid = ElasticMaterial("stiff steel", 200e12, 0.29, 7800.0)
    scanner = PT130.with_load(Load.disk(rigid, 6e-3, 2.28e-3))
    solid = solve_axisymmetric(scanner, n_modes=6)
    shell = modal_model(PT130.with_load(Load.rigid_mass(scanner.load.mass_kg)), n_modes=6)
    ratio = solid.natural_frequency_hz[:5] / shell.natural_frequency_hz[:5] - 1
    print("solid / shell - 1, first five modes:", np.round(ratio, 4))
    assert np.abs(ratio).max() < 0.02
    assert solid.static_m_per_v.sum() == pytest.approx(shell.static_gain().sum(), rel=0.02)


@pytest.mark.slow
def test_mesh_convergence_of_the_first_ten_frequencies() -> None:
    uniform = replace(
        PT130, sections=(Section(0.0, PT130.tube.length_m),), channel_of_section=(1,)
    )
    h = PT130.tube.thickness_m
    reference = solve_axisymmetric(
        uniform, n_modes=10, element_size_m=h / 8, use_cache=False
    ).natural_frequency_hz
    errors = []
    for size in (h / 1, h / 2, h / 4):
        f = solve_axisymmetric(
            uniform, n_modes=10, element_size_m=size, use_cache=False
        ).natural_frequency_hz
        errors.append(np.abs(f / reference - 1).max())
    rates = np.log2(np.asarray(errors[:-1]) / np.asarray(errors[1:]))
    print("max error of 10 frequencies by mesh:", errors, "rates:", rates)
    # Quadratic elements would give h^4 on a smooth solution; the fixed foot, where a
    # clamped edge meets free faces, carries a stress singularity that caps the rate of the
    # eigenvalues near h^(2 lambda), lambda ~ 0.9 for those corners: h^1.5 to h^2 expected.
    assert np.all(rates > 1.5)
    assert np.all(np.diff(errors) < 0)
    assert errors[-1] < 1e-3


@pytest.mark.parametrize("thickness_m", [0.1e-3, 0.2e-3])
def test_clamped_circular_plate_matches_kirchhoff(thickness_m: float) -> None:
    radius = PT130.tube.inner_radius_m
    d = STEEL.youngs_modulus_pa * thickness_m**3 / (12 * (1 - STEEL.poisson_ratio**2))
    c = math.sqrt(d / (STEEL.density_kg_m3 * thickness_m))
    kirchhoff = np.array([10.2158, 39.771]) * c / (2 * math.pi * radius**2)
    found = plate_frequencies(radius, thickness_m, STEEL)
    print("plate:", found, "Kirchhoff:", kirchhoff)
    assert found == pytest.approx(kirchhoff, rel=0.02)


def test_mode_table_of_the_thin_disk_against_the_paper() -> None:
    model = modal_model(PT130, "axisymmetric", 10)
    f = model.natural_frequency_hz / 1e3
    print("0.76 mm disk:", [f"{x:.1f} kHz ({c})" for x, c in zip(f, model.character, strict=True)])
    # Paper: FE 20, 50, 65 kHz; measured 20, 40, 60 kHz. Mode 2 is the disk's.
    assert f[0] == pytest.approx(20.0, rel=0.05)
    assert model.character[1] == "disk"
    assert 40 < f[1] < 52 and 55 < f[2] < 66


def test_table_2_analogue_on_three_disks() -> None:
    rows = {}
    for t in (0.76e-3, 1.52e-3, 2.28e-3):
        model = modal_model(PT130.with_load(Load.disk(STEEL, 6e-3, t)), "axisymmetric", 20)
        rows[t] = {
            case: optimize_gains(model.frequency_response, model.natural_frequency_hz, case)
            for case in (1, 2, 3, 4)
        }
        for case, result in rows[t].items():
            print(
                f"{t * 1e3:.2f} mm case {case}: {np.round(result.normalized, 4)} "
                f"residual {result.residual:.3e}"
            )
    for t, results in rows.items():
        for case in (2, 3, 4):
            assert np.all(results[case].section_gains >= -1e-12), (t, case)
    # The paper's finding: with positive gains the thickest disk fits best.
    for case in (2, 3):
        residuals = [rows[t][case].residual for t in sorted(rows)]
        assert residuals[-1] == min(residuals), (case, residuals)


def test_cache_is_used_and_can_be_cleared() -> None:
    first = solve_axisymmetric(PT130, n_modes=4)
    again = solve_axisymmetric(PT130, n_modes=4)
    assert np.array_equal(first.natural_frequency_hz, again.natural_frequency_hz)
    assert clear_cache() == 1
    assert clear_cache() == 0


def test_a_half_written_cache_file_is_solved_again_not_read() -> None:
    """Nodes that start together solve the same model at once: a reader never takes another
    writer's half file (written under another name and renamed), and a damaged file is
    solved again and replaced."""
    first = solve_axisymmetric(PT130, n_modes=4)
    (path,) = cache_dir().glob("*.npz")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    again = solve_axisymmetric(PT130, n_modes=4)  # solved again (to rounding)
    assert again.natural_frequency_hz == pytest.approx(first.natural_frequency_hz, rel=1e-9)
    assert [p.name for p in cache_dir().iterdir()] == [path.name]
    read = solve_axisymmetric(PT130, n_modes=4)  # the replaced file, read
    assert np.array_equal(read.natural_frequency_hz, again.natural_frequency_hz)


@pytest.mark.slow
def test_a_flexible_base_adds_resonance_anti_resonance_pairs() -> None:
    from tube_modal_ros.physics.scanner import Base

    rigid = modal_model(PT130, "axisymmetric", 8)
    based = modal_model(replace(PT130, base=Base(40e-3, 8e-3, STEEL)), "axisymmetric", 8)
    added = [
        f
        for f in based.natural_frequency_hz[:4]
        if np.min(np.abs(rigid.natural_frequency_hz / f - 1)) > 0.1
    ]
    print(
        "modes added by a 40 mm base:", added, "anti-resonances:", based.anti_resonances_hz()[:4]
    )
    assert added
    for f in added:
        # Each added resonance comes with an anti-resonance close by (paper Fig. 6).
        assert np.min(np.abs(based.anti_resonances_hz() / f - 1)) < 0.1

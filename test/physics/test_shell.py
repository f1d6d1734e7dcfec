"""The 1D shell model against known truth: analytic limits, convergence, FE against Ritz."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
import scipy.optimize

from tube_modal_ros.errors import ModelError
from tube_modal_ros.physics.scanner import Load, Scanner, Section, ThinShellWarning, Tube
from tube_modal_ros.physics.shell import (
    beam_function,
    beam_roots,
    discretize,
    solve_modes,
)

warnings.simplefilter("ignore", ThinShellWarning)

PT130 = Scanner.pt130()
E = PT130.material.youngs_modulus_pa
NU = PT130.material.poisson_ratio
RHO = PT130.material.density_kg_m3
L = PT130.tube.length_m
R = PT130.tube.mean_radius_m


def with_mass(mass_kg: float, scanner: Scanner = PT130) -> Scanner:
    return scanner.with_load(Load.rigid_mass(mass_kg))


def rod_frequencies(
    modulus: float, mass_ratio: float, count: int, length: float = L
) -> list[float]:
    """Roots of beta tan beta = m_tube / m_tip, as frequencies of a fixed rod with tip mass."""
    c = math.sqrt(modulus / RHO)
    roots = []
    for k in range(count):
        low, high = k * math.pi + 1e-9, k * math.pi + math.pi / 2 - 1e-9
        roots.append(scipy.optimize.brentq(lambda b: b * math.tan(b) - mass_ratio, low, high))
    return [b * c / (2 * math.pi * length) for b in roots]


# beam functions -------------------------------------------------------------------------
def test_beam_roots_are_the_known_values() -> None:
    assert beam_roots("clamped_free", 3) == pytest.approx([1.875104, 4.694091, 7.854757], abs=1e-6)
    assert beam_roots("clamped_clamped", 3) == pytest.approx(
        [4.730041, 7.853205, 10.995608], abs=1e-6
    )
    with pytest.raises(ModelError, match="clamped_free or clamped_clamped"):
        beam_roots("pinned", 2)


@pytest.mark.parametrize("index", range(1, 21))
def test_corrected_beam_functions_meet_their_boundary_conditions(index: int) -> None:
    ends = np.array([0.0, 1.0])
    cf = beam_roots("clamped_free", 20)[index - 1]
    phi = [beam_function(cf, index, ends, d) for d in range(4)]
    scale = cf**3
    assert abs(phi[0][0]) < 1e-12 and abs(phi[1][0]) < 1e-12 * cf
    assert abs(phi[2][1]) < 1e-10 * cf**2 and abs(phi[3][1]) < 1e-10 * scale
    cc = beam_roots("clamped_clamped", 20)[index - 1]
    psi = [beam_function(cc, index, ends, d) for d in range(2)]
    assert np.all(np.abs(psi[0]) < 1e-10) and np.all(np.abs(psi[1]) < 1e-10 * cc)


# analytic limits ------------------------------------------------------------------------
@pytest.mark.parametrize("mass_g", [0.3, 0.64, 1.436])
def test_rod_model_equals_the_analytic_rod_with_tip_mass(mass_g: float) -> None:
    scanner = with_mass(mass_g * 1e-3)
    modes = solve_modes(discretize(scanner, "rod"), 3)
    expected = rod_frequencies(E / (1 - NU**2), scanner.tube_mass_kg / (mass_g * 1e-3), 3)
    assert modes.natural_frequency_hz == pytest.approx(expected, rel=1e-3)
    assert set(modes.character) == {"axial"}


def test_radial_model_approaches_the_ring_frequency() -> None:
    ring = math.sqrt(E / (RHO * (1 - NU**2))) / (2 * math.pi * R)
    assert ring == pytest.approx(98.5e3, rel=2e-3)
    modes = solve_modes(discretize(PT130, "radial"), 3)
    lowest = modes.natural_frequency_hz[0]
    assert ring < lowest < 1.005 * ring
    longer = replace(
        PT130, tube=Tube(0.12, 9e-3, 10e-3), sections=(Section(0, 0.12),), channel_of_section=(1,)
    )
    # Far from the ends the model's breathing frequency is the ring frequency times
    # sqrt(1 + h^2 / (12 R^2)), from the h^2 / (12 R^4) term of the energy.
    h = PT130.tube.thickness_m
    limit = ring * math.sqrt(1 + h**2 / (12 * R**2))
    far = solve_modes(discretize(longer, "radial", elements=320), 1).natural_frequency_hz[0]
    assert far == pytest.approx(limit, rel=2e-5)
    assert far == pytest.approx(ring, rel=1e-3)


def test_full_model_first_mode_against_rod_and_measurement() -> None:
    scanner = with_mass(0.64e-3)
    first = solve_modes(discretize(scanner, "fe"), 1).natural_frequency_hz[0]
    rod = rod_frequencies(E, scanner.tube_mass_kg / 0.64e-3, 1)[0]
    assert rod == pytest.approx(19.5e3, rel=3e-3)
    assert first == pytest.approx(rod, rel=0.02)
    assert first == pytest.approx(20e3, rel=0.05)


def test_heavier_disk_against_the_measured_18_khz() -> None:
    first = solve_modes(discretize(with_mass(1.436e-3), "fe"), 1).natural_frequency_hz[0]
    difference = first / 18e3 - 1
    print(f"1.436 g: model {first / 1e3:.2f} kHz, measured 18 kHz, difference {difference:+.1%}")
    assert -0.12 < difference < 0.0


# numerical methods ----------------------------------------------------------------------
@pytest.mark.slow
def test_fe_eigenvalues_converge_at_the_hermite_rate() -> None:
    # One section over the whole tube gives a uniform mesh that halves cleanly.
    uniform = replace(with_mass(0.64e-3), sections=(Section(0.0, L),), channel_of_section=(1,))
    reference = solve_modes(discretize(uniform, "fe", elements=640), 10).natural_frequency_hz
    meshes = [10, 20, 40, 80]
    errors = []
    for elements in meshes:
        f = solve_modes(discretize(uniform, "fe", elements=elements), 10).natural_frequency_hz
        errors.append(np.abs(f / reference - 1))
    errors = np.asarray(errors)
    # Eigenvalue error of cubic Hermite elements falls as h^4 (bending) to h^6 (stretching).
    rates = np.log2(errors[:-1] / errors[1:])
    print("frequency error by mesh:", errors.max(axis=1), "rates:", rates.mean(axis=1))
    assert np.all(errors[1:].max(axis=1) < errors[:-1].max(axis=1))
    assert np.median(rates[1:]) >= 3.8
    assert errors[-1].max() < 1e-4


def test_ritz_agrees_with_fe_for_the_first_ten_modes() -> None:
    scanner = with_mass(0.64e-3)
    fe = solve_modes(discretize(scanner, "fe", elements=320), 10).natural_frequency_hz
    ritz_model = discretize(scanner, "ritz", terms=24)
    ritz = solve_modes(ritz_model, 10).natural_frequency_hz
    assert ritz == pytest.approx(fe, rel=5e-3)
    assert np.abs(ritz / fe - 1).max() < 1e-4
    assert ritz_model.dropped > 0  # the union of phi' and psi' in U is nearly dependent


def test_modal_mass_matrix_is_diagonal_with_the_tip_mass() -> None:
    scanner = with_mass(0.64e-3)
    for method in ("fe", "ritz"):
        modes = solve_modes(discretize(scanner, method), 12)
        z, weights = modes.model.quadrature
        u, w = modes.shapes(z)
        tip_u = modes.shapes(np.array([L]))[0][0]
        co = modes.model.coefficients
        mu = co.mass_per_length_kg_m * (
            u.T @ (weights[:, None] * u) + w.T @ (weights[:, None] * w)
        ) + co.tip_mass_kg * np.outer(tip_u, tip_u)
        scale = np.sqrt(np.outer(np.diag(mu), np.diag(mu)))
        off = np.abs(mu - np.diag(np.diag(mu))) / scale
        assert off.max() < 1e-8, method
        assert np.diag(mu) == pytest.approx(1.0, rel=1e-8)


def test_static_solve_with_all_sections_gives_the_expected_stroke() -> None:
    model = discretize(PT130, "fe")
    stroke = model.static_response().sum()
    # d31 L_active / h with 28 of 30 mm active: about 12.0 nm/V; where w is held at the ends
    # the axial strain is larger (no Poisson contraction from hoop expansion).
    assert 12e-9 < stroke < 13e-9
    # Far from its ends a long tube is in the membrane state: with N the axial force and q
    # the radial load per volt, eps_z + nu eps_t = N / D and k eps_t + nu eps_z = R q / D,
    # with k = 1 + h^2 / (12 R^2) from the h^2 / (12 R^4) term of the energy.
    length = 0.3
    long_tube = replace(
        PT130,
        tube=Tube(length, 9e-3, 10e-3),
        sections=(Section(0, length),),
        channel_of_section=(1,),
    )
    for method in ("fe", "rod"):
        model = discretize(long_tube, method, elements=300)
        co = model.coefficients
        n, rq, d = co.axial_force_n_per_v, R * co.radial_load_n_per_m_v, co.stiffness_n
        k = 1 + PT130.tube.thickness_m**2 / (12 * R**2)
        if method == "fe":
            strain = (k * n - NU * rq) / (d * (k - NU**2))
            hoop = (rq - NU * n) / (d * (k - NU**2))
        else:
            strain, hoop = n / d, 0.0
        u, w = model.evaluate(np.array([0.1, 0.2]))
        x = model.static_solution()[:, 0]
        assert (u @ x)[1] - (u @ x)[0] == pytest.approx(0.1 * strain, rel=1e-8), method
        assert (w @ x) == pytest.approx([R * hoop] * 2, rel=1e-8, abs=1e-30), method
    # That membrane strain is the material's free strain d31* V / h within the thin-wall error.
    free = abs(PT130.material.d31_effective_m_v) / PT130.tube.thickness_m
    assert (k * n - NU * rq) / (d * (k - NU**2)) == pytest.approx(free, rel=2e-3)


def test_first_ten_modes_of_the_30_x_4_75_tube_and_the_coupling_rule() -> None:
    modes = solve_modes(discretize(with_mass(0.64e-3), "fe"), 14)
    table = list(
        zip(
            modes.natural_frequency_hz / 1e3,
            modes.character,
            1 - modes.axial_fraction,
            strict=True,
        )
    )
    for j, (f, kind, radial) in enumerate(table[:10], start=1):
        print(
            f"mode {j:2d}: {f:7.2f} kHz  {kind:6s}  radial share {radial:.3f}"
            f"  L/(jR) = {L / (j * R):.2f}"
        )
    # Paper section 5: mode 1 is almost a pure extension, mode 3 is mixed, mode 7 radial.
    assert modes.character[0] == "axial" and 1 - modes.axial_fraction[0] < 0.01
    assert modes.character[2] == "mixed"
    assert modes.character[6] == "radial"
    # The third mode lies below the w = 0 rod's third mode.
    rod = solve_modes(discretize(with_mass(0.64e-3), "rod"), 3).natural_frequency_hz
    assert modes.natural_frequency_hz[2] < 0.85 * rod[2]


@pytest.mark.slow
@pytest.mark.parametrize("length_mm", [90.0, 150.0, 300.0])
def test_coupling_rule_on_longer_tubes(length_mm: float) -> None:
    length = length_mm * 1e-3
    tube = replace(
        PT130,
        tube=Tube(length, 9e-3, 10e-3),
        sections=(Section(0, length),),
        channel_of_section=(1,),
        load=Load(),
    )
    modes = solve_modes(discretize(tube, "fe", elements=int(length / 0.3e-3)), 40)
    c = math.sqrt(E / RHO)
    shares = []
    for j in range(1, 9):
        target = (2 * j - 1) * c / (4 * length)
        k = int(np.argmin(np.abs(modes.natural_frequency_hz / target - 1)))
        ratio = length / (j * R)
        deviation = modes.natural_frequency_hz[k] / target - 1
        shares.append(1 - modes.axial_fraction[k])
        if ratio >= 8:
            # Weak coupling: an E-rod mode, classified axial.
            assert modes.character[k] == "axial", (j, ratio)
            assert abs(deviation) < 0.01, (j, ratio, deviation)
    # Coupling grows as L / (jR) falls.
    assert np.all(np.diff(shares[:6]) > 0)


def test_bad_model_requests() -> None:
    with pytest.raises(ModelError, match="method must be one of fe, ritz, rod, radial"):
        discretize(PT130, "magic")
    with pytest.raises(ModelError, match="elements must be >= 1"):
        discretize(PT130, "fe", elements=0)
    with pytest.raises(ModelError, match="n_modes must be in"):
        solve_modes(discretize(PT130, "fe", elements=10), 10_000)

"""Section gains: the paper's cases on the 1D PT130, agreement with lsq_linear, errors."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.optimize

from tube_modal_ros.errors import TuningError
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning
from tube_modal_ros.tuning.gains import (
    PAPER_CASES,
    GainProblem,
    TuningCase,
    available_solvers,
    optimize_gains,
    paper_problem,
    solve,
)
from tube_modal_ros.tuning.robust import robust_problem, two_group_search

warnings.simplefilter("ignore", ThinShellWarning)
MODEL = modal_model(Scanner.pt130(), n_modes=30)  # the 0.76 mm disk as a rigid load
F = MODEL.natural_frequency_hz
EXACT = {"daqp", "quadprog"}


def test_default_solver_is_exact() -> None:
    from tube_modal_ros.tuning.gains import default_solver

    assert default_solver() in EXACT


def _reference(problem: GainProblem, regularization: float = 1e-10) -> np.ndarray:
    a, b, _ = problem.stacked()
    n = problem.n_gains
    eps = regularization * np.linalg.eigvalsh(a.T @ a).max()
    a_aug = np.vstack([a, math.sqrt(eps) * np.eye(n)])
    b_aug = np.concatenate([b, math.sqrt(eps) * problem.uniform])
    bounds = (
        np.where(np.isfinite(problem.lower), problem.lower, -np.inf),
        np.where(np.isfinite(problem.upper), problem.upper, np.inf),
    )
    return scipy.optimize.lsq_linear(
        a_aug, b_aug, bounds=bounds, tol=1e-15, lsmr_tol="auto", max_iter=10_000
    ).x


def test_case_1_keeps_mode_1_and_cuts_mode_2() -> None:
    result = optimize_gains(MODEL.frequency_response, F, 1)
    print("case 1 gains", np.round(result.normalized, 4), "dB", np.round(result.peak_change_db, 1))
    assert abs(result.peak_change_db[0]) < 0.5
    assert result.peak_change_db[1] < -30


def test_case_2_positive_and_case_3_suppresses_mode_2_by_40_db() -> None:
    two = optimize_gains(MODEL.frequency_response, F, 2)
    assert np.all(two.section_gains >= -1e-12)
    three = optimize_gains(MODEL.frequency_response, F, 3)
    assert np.all(three.section_gains >= -1e-12)
    assert abs(three.peak_change_db[0]) < 0.5 and three.peak_change_db[1] < -40
    print(
        "case 2",
        np.round(two.normalized, 4),
        np.round(two.peak_change_db, 1),
        "case 3",
        np.round(three.normalized, 4),
        np.round(three.peak_change_db, 1),
    )


def test_case_4_two_groups_equal_gains_and_20_db() -> None:
    result = optimize_gains(MODEL.frequency_response, F, 4)
    g = result.section_gains
    assert g[0] == g[1] == g[2] and g[3] == g[4]
    assert result.peak_change_db[1] <= -20
    assert abs(result.peak_change_db[0]) < 0.5
    assert result.normalized.max() == pytest.approx(1.0)


@pytest.mark.parametrize("solver", available_solvers())
@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_qp_equals_lsq_linear_on_the_paper_cases(solver: str, case: int) -> None:
    problem = paper_problem(MODEL.frequency_response, F, PAPER_CASES[case])
    ours = solve(problem, solver=solver).gains
    # Active-set back ends solve exactly; interior-point and ADMM ones stop at their
    # tolerance, which on the nearly singular case 3 leaves 1e-4 in the gains.
    tolerance = 1e-8 if solver in EXACT else 1e-3
    assert np.abs(ours - _reference(problem)).max() <= tolerance * max(1.0, np.abs(ours).max())


@pytest.mark.parametrize("seed", range(6))
def test_qp_equals_lsq_linear_on_random_problems(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, n = rng.integers(2, 12), 5
    h = rng.standard_normal((m, n)) + 1j * rng.standard_normal((m, n))
    target = rng.standard_normal(m) + 1j * rng.standard_normal(m)
    lower = np.where(rng.random(n) < 0.5, 0.0, -np.inf)
    upper = np.where(rng.random(n) < 0.3, 0.5, np.inf)
    problem = GainProblem(h, target, np.arange(m, dtype=float), lower, upper, uniform=np.ones(n))
    for solver in available_solvers():
        ours = solve(problem, solver=solver).gains
        tolerance = 1e-8 if solver in EXACT else 1e-3
        assert np.abs(ours - _reference(problem)).max() <= tolerance, solver


def test_rank_deficient_problem_picks_the_gains_closest_to_uniform() -> None:
    # One complex target, five gains: a whole family fits exactly; take the least change.
    h = np.array([[1.0, 1.0, 1.0, 1.0, 1.0]], dtype=complex)
    problem = GainProblem(
        h,
        np.array([6.0 + 0j]),
        np.array([1.0]),
        np.full(5, -np.inf),
        np.full(5, np.inf),
        uniform=np.ones(5),
    )
    result = solve(problem)
    assert result.gains == pytest.approx([1.2] * 5, rel=1e-6)


def test_robust_gains_over_load_cases_and_two_group_search() -> None:
    from tube_modal_ros.physics.scanner import Load

    loads = [MODEL, modal_model(Scanner.pt130().with_load(Load.rigid_mass(1.0e-3)), n_modes=30)]
    case = PAPER_CASES[3]
    robust = solve(
        robust_problem([(m.frequency_response, m.natural_frequency_hz) for m in loads], case)
    )
    for m in loads:
        h = m.frequency_response(m.natural_frequency_hz[:2])[0]
        change = 20 * np.log10(np.abs(robust.section_gains @ h) / np.abs(h.sum(axis=0)))
        assert change[1] < -10
    grouped = MODEL.grouped([(0, 1, 2), (3, 4)])

    def peak(level: float) -> float:
        f = np.linspace(0.8 * F[1], 1.2 * F[1], 801)
        h = grouped.with_gains([1.0, level]).frequency_response(f)[0, 0]
        return 20 * np.log10(
            np.abs(h).max() / abs(grouped.with_gains([1.0, level]).static_gain()[0])
        )

    found = two_group_search(peak)
    optimum = optimize_gains(MODEL.frequency_response, F, 4).gains
    assert found.peak_db < found.uniform_peak_db - 15
    assert found.level == pytest.approx(optimum[1] / optimum[0], rel=0.05)


@pytest.mark.parametrize(
    ("build", "text"),
    [
        (
            lambda: GainProblem(
                np.ones((2, 3), complex), np.ones(3, complex), np.ones(2), np.zeros(3), np.ones(3)
            ),
            "target must have 2 entries",
        ),
        (
            lambda: GainProblem(
                np.zeros((0, 3), complex),
                np.zeros(0, complex),
                np.zeros(0),
                np.zeros(3),
                np.ones(3),
            ),
            "at least one target",
        ),
        (
            lambda: GainProblem(
                np.zeros((2, 3), complex), np.ones(2, complex), np.ones(2), np.zeros(3), np.ones(3)
            ),
            "every response in h is zero",
        ),
        (
            lambda: GainProblem(
                np.ones((2, 3), complex),
                np.ones(2, complex),
                np.ones(2),
                np.zeros(2),
                np.ones(2),
                groups=((0,), (1,)),
            ),
            "unassigned \\[2\\]",
        ),
        (
            lambda: GainProblem(
                np.ones((2, 3), complex),
                np.ones(2, complex),
                np.ones(2),
                np.array([0.0, 2.0, 0.0]),
                np.ones(3),
            ),
            "bounds exclude every solution",
        ),
        (
            lambda: paper_problem(MODEL.frequency_response, F[:1], TuningCase("x")),
            "1 natural frequencies",
        ),
        (
            lambda: paper_problem(MODEL.frequency_response, F, TuningCase("x", (), ())),
            "at least one target mode",
        ),
        (lambda: optimize_gains(MODEL.frequency_response, F, 7), "case must be 1, 2, 3 or 4"),
        (
            lambda: solve(
                paper_problem(MODEL.frequency_response, F, PAPER_CASES[1]), solver="gurobi"
            ),
            "not available",
        ),
    ],
)
def test_tuning_errors(build, text: str) -> None:
    with pytest.raises(TuningError, match=text):
        build()

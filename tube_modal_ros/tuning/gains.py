"""Section-gain optimisation for modal actuation (paper section 4) by constrained least squares.

    min over real g of || H(w0) g - H_t(w0) ||_2,   optionally  lb <= g <= ub  (g >= 0),

with H(w0) in C^(m x n) the responses of the n channels at the m target frequencies and
H_t the target response. Real and imaginary parts are stacked, so this is a bounded linear
least-squares problem, solved as the quadratic programme

    min 1/2 g^T P g + q^T g,  P = 2 (A^T A + eps I),  q = -2 (A^T b + eps g_u),

with ``qpsolvers`` (the paper's LMI has the same minimiser). The small ``eps`` term pulls
the solution towards uniform drive ``g_u``: it makes rank-deficient problems (fewer target
equations than gains, or sections that act alike) well posed by choosing, among the
near-optimal gain sets, the one that changes the drive least; it is 1e-10 of the largest
eigenvalue of A^T A by default, far below anything that moves a full-rank solution.

The paper's objective: the response at mode 1 equals that of uniform drive, the response at
the chosen modes is zero. Sections tied into groups share one gain. Its four cases are
presets (:data:`PAPER_CASES`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import qpsolvers
from numpy.typing import ArrayLike

from ..arrays import Array, Complex
from ..errors import TuningError

__all__ = [
    "PAPER_CASES",
    "GainProblem",
    "GainResult",
    "TuningCase",
    "available_solvers",
    "default_solver",
    "optimize_gains",
    "paper_problem",
    "solve",
    "suppression_summary",
]

Response = Callable[[Array], Complex]  # frequency_hz -> h[1, inputs, n_freq]


@dataclass(frozen=True)
class TuningCase:
    """A named objective: which modes to keep, which to suppress, sign constraint, groups."""

    name: str
    keep_modes: tuple[int, ...] = (1,)
    suppress_modes: tuple[int, ...] = (2, 3, 4, 5)
    positive: bool = False
    groups: tuple[tuple[int, ...], ...] | None = None
    description: str = ""


PAPER_CASES: dict[int, TuningCase] = {
    1: TuningCase(
        "case 1",
        (1,),
        (2, 3, 4, 5),
        False,
        None,
        "fit mode 1 to uniform drive, suppress modes 2-5, free gains",
    ),
    2: TuningCase("case 2", (1,), (2, 3, 4, 5), True, None, "as case 1 with positive gains"),
    3: TuningCase("case 3", (1,), (2,), True, None, "positive gains, modes 3-5 relaxed"),
    4: TuningCase(
        "case 4",
        (1,),
        (2,),
        True,
        ((0, 1, 2), (3, 4)),
        "sections 1-3 and 4-5 tied, modes 1 and 2 only",
    ),
}


@dataclass(frozen=True)
class GainProblem:
    """A gain optimisation: responses at the targets, targets, bounds and groups.

    Attributes
    ----------
    h
        Responses of the n sections at the m target frequencies, (m, n), complex.
    target
        Wanted response at the targets, (m,), complex.
    frequency_hz
        The target frequencies, (m,).
    lower, upper
        Bounds per gain (after grouping), -inf/inf for none.
    groups
        Sections of each gain (0-based); ``None`` for one gain per section.
    uniform
        Gains of uniform drive (one per gain after grouping).
    """

    h: Complex
    target: Complex
    frequency_hz: Array
    lower: Array
    upper: Array
    groups: tuple[tuple[int, ...], ...] | None = None
    uniform: Array = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        h = np.asarray(self.h)
        if h.ndim != 2 or h.shape[0] == 0:
            message = f"h must be (targets, sections) with at least one target, got {h.shape}"
            raise TuningError(message)
        if np.shape(self.target) != (h.shape[0],):
            message = (
                f"target must have {h.shape[0]} entries (one per row of h), got "
                f"{np.shape(self.target)}"
            )
            raise TuningError(message)
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(self.target))):
            message = "h and target must be finite"
            raise TuningError(message)
        if not np.any(np.abs(h) > 0):
            message = "every response in h is zero: nothing to optimise"
            raise TuningError(message)
        sections = h.shape[1]
        if self.groups is not None:
            members = sorted(i for group in self.groups for i in group)
            if members != list(range(sections)):
                missing = sorted(set(range(sections)) - set(members))
                twice = sorted({i for i in members if members.count(i) > 1})
                message = (
                    f"groups must assign every one of the {sections} sections exactly "
                    f"once; unassigned {missing}, repeated {twice}"
                )
                raise TuningError(message)
        n = self.n_gains
        for name in ("lower", "upper"):
            if np.shape(getattr(self, name)) != (n,):
                message = f"{name} must have {n} entries"
                raise TuningError(message)
        if np.any(np.asarray(self.lower) > np.asarray(self.upper)):
            k = int(np.argmax(np.asarray(self.lower) > np.asarray(self.upper)))
            message = (
                f"bounds exclude every solution: lower {self.lower[k]!r} > upper "
                f"{self.upper[k]!r} for gain {k + 1}"
            )
            raise TuningError(message)
        if self.uniform.size not in (0, n):
            message = f"uniform must have {n} entries"
            raise TuningError(message)

    @property
    def n_gains(self) -> int:
        """Free gains (groups count once)."""
        return len(self.groups) if self.groups is not None else int(np.shape(self.h)[1])

    @property
    def mixing(self) -> Array:
        """Section gains = mixing @ gains, (sections, n_gains)."""
        sections = int(np.shape(self.h)[1])
        if self.groups is None:
            return np.eye(sections)
        matrix = np.zeros((sections, len(self.groups)))
        for k, group in enumerate(self.groups):
            matrix[list(group), k] = 1.0
        return matrix

    def stacked(self) -> tuple[Array, Array, float]:
        """Real least-squares data A g ~ b, scaled to order one, and the scale."""
        hg = np.asarray(self.h) @ self.mixing
        scale = float(np.abs(hg).max())
        a = np.vstack([hg.real, hg.imag]) / scale
        b = np.concatenate([np.real(self.target), np.imag(self.target)]) / scale
        return a, b, scale


@dataclass(frozen=True)
class GainResult:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    gains
        Optimised gain per free gain (group), (n_gains,).
    section_gains
        Gain of every section, (sections,).
    normalized
        ``section_gains`` scaled so that the largest magnitude is 1 (as the paper's Table 2).
    residual
        (H g - H_t)^H (H g - H_t), in (m/V)^2.
    peak_change_db
        20 log10 |H g| / |H g_uniform| at each target frequency, (m,).
    frequency_hz
        Target frequencies.
    solver
        qpsolvers back end used.
    """

    gains: Array
    section_gains: Array
    normalized: Array
    residual: float
    peak_change_db: Array
    frequency_hz: Array
    solver: str
    response: Complex
    uniform_response: Complex

    def predicted(self, response: Response, frequency_hz: ArrayLike) -> Complex:
        """Response of the combined drive, from a per-section response function."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        return np.asarray(self.section_gains @ response(f)[0])


def available_solvers() -> list[str]:
    """qpsolvers back ends installed here."""
    return list(qpsolvers.available_solvers)


# Chosen by bench/bench_tuning.py (median time per solve for n = 5, m = 10; daqp fastest
# among the exact active-set and interior-point solvers available); others by name.
_PREFERENCE = ("daqp", "quadprog", "clarabel", "osqp")


def default_solver() -> str:
    """Fastest accurate back end available (see bench/bench_tuning.py)."""
    for name in _PREFERENCE:
        if name in qpsolvers.available_solvers:
            return name
    if not qpsolvers.available_solvers:
        message = "no qpsolvers back end is installed"
        raise TuningError(message)
    return str(qpsolvers.available_solvers[0])


def solve(
    problem: GainProblem, *, solver: str | None = None, regularization: float = 1e-10
) -> GainResult:
    """Solve ``problem`` with a qpsolvers back end (default :func:`default_solver`).

    Raises
    ------
    TuningError
        Unknown back end, or the solver found no solution.
    """
    name = solver or default_solver()
    if name not in qpsolvers.available_solvers:
        message = f"solver {name!r} is not available; available: {available_solvers()}"
        raise TuningError(message)
    a, b, _ = problem.stacked()
    n = problem.n_gains
    uniform = problem.uniform if problem.uniform.size else np.ones(n)
    gram = a.T @ a
    eps = regularization * max(float(np.linalg.eigvalsh(gram).max()), 1e-300)
    p = 2 * (gram + eps * np.eye(n))
    q = -2 * (a.T @ b + eps * uniform)
    lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
    # Only finite bounds become constraints (G g <= h), which every back end accepts.
    rows = [(-np.eye(n)[k], -lower[k]) for k in range(n) if np.isfinite(lower[k])]
    rows += [(np.eye(n)[k], upper[k]) for k in range(n) if np.isfinite(upper[k])]
    kwargs: dict[str, Any] = {}
    if rows:
        kwargs = {"G": np.vstack([r for r, _ in rows]), "h": np.array([v for _, v in rows])}
    extra: dict[str, Any] = {}
    if name == "osqp":
        extra = {"eps_abs": 1e-12, "eps_rel": 1e-12, "polish": True, "max_iter": 100_000}
    elif name == "clarabel":
        extra = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
    g = qpsolvers.solve_qp(p, q, solver=name, **kwargs, **extra)
    if g is None or not np.all(np.isfinite(g)):
        message = f"solver {name} found no solution (bounds may exclude every solution)"
        raise TuningError(message)
    g = np.clip(np.asarray(g, dtype=float), lower, upper)
    section = problem.mixing @ g
    h = np.asarray(problem.h)
    response = h @ section
    uniform_response = h @ (problem.mixing @ uniform)
    error = response - problem.target
    largest = float(np.abs(section).max())
    with np.errstate(divide="ignore"):
        change = 20 * np.log10(np.abs(response) / np.abs(uniform_response))
    return GainResult(
        gains=g,
        section_gains=section,
        normalized=section / largest if largest > 0 else section,
        residual=float(np.real(np.vdot(error, error))),
        peak_change_db=change,
        frequency_hz=np.asarray(problem.frequency_hz, dtype=float),
        solver=name,
        response=response,
        uniform_response=uniform_response,
    )


def paper_problem(
    response: Response,
    natural_frequency_hz: ArrayLike,
    case: TuningCase,
    *,
    sections: int | None = None,
    lower: float | None = None,
    upper: float | None = None,
) -> GainProblem:
    """Targets of a :class:`TuningCase` at the given natural frequencies (mode 1 first).

    The kept modes get the response of uniform drive, the suppressed modes zero.
    """
    modes = sorted(set(case.keep_modes) | set(case.suppress_modes))
    if not modes:
        message = "a tuning case needs at least one target mode"
        raise TuningError(message)
    frequencies = np.asarray(natural_frequency_hz, dtype=float)
    if max(modes) > len(frequencies) or min(modes) < 1:
        message = (
            f"the case targets modes {modes} but {len(frequencies)} natural frequencies were given"
        )
        raise TuningError(message)
    f = frequencies[np.asarray(modes) - 1]
    h = np.asarray(response(f))[0].T  # (m, sections)
    count = sections or h.shape[1]
    if h.shape[1] != count:
        message = f"the response has {h.shape[1]} inputs, expected {count}"
        raise TuningError(message)
    target = np.where(np.isin(modes, case.keep_modes), h.sum(axis=1), 0.0)
    n_gains = len(case.groups) if case.groups is not None else count
    low = 0.0 if case.positive else -math.inf
    if lower is not None:
        low = max(low, lower)
    return GainProblem(
        h=h,
        target=np.asarray(target, dtype=complex),
        frequency_hz=f,
        lower=np.full(n_gains, low),
        upper=np.full(n_gains, math.inf if upper is None else upper),
        groups=case.groups,
        uniform=np.ones(n_gains),
    )


SUPPRESSED_DB = -10.0
"""A target mode counts as suppressed where its response falls at least this far."""


def suppression_summary(case: TuningCase, result: GainResult) -> str:
    """Which of the modes a case asks to suppress the gains suppressed (response at the mode
    down by at least 10 dB against uniform drive) and which they did not."""
    modes = sorted(set(case.keep_modes) | set(case.suppress_modes))
    change = dict(zip(modes, result.peak_change_db, strict=True))
    done = [m for m in case.suppress_modes if change[m] <= SUPPRESSED_DB]
    missed = [m for m in case.suppress_modes if change[m] > SUPPRESSED_DB]
    text = "suppressed: " + (
        ", ".join(f"mode {m} ({change[m]:+.1f} dB)" for m in done) if done else "none"
    )
    if missed:
        text += "; asked but not suppressed: " + ", ".join(
            f"mode {m} ({change[m]:+.1f} dB)" for m in missed
        )
    return text


def optimize_gains(
    response: Response,
    natural_frequency_hz: ArrayLike,
    case: int | TuningCase = 1,
    *,
    solver: str | None = None,
) -> GainResult:
    """Gains of a paper case (1-4) or a custom :class:`TuningCase` for a response function."""
    if isinstance(case, int) and case not in PAPER_CASES:
        message = f"case must be 1, 2, 3 or 4, got {case}"
        raise TuningError(message)
    chosen = PAPER_CASES[case] if isinstance(case, int) else case
    return solve(paper_problem(response, natural_frequency_hz, chosen), solver=solver)

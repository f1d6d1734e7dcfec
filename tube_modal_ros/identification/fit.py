"""Modal fit of a measured frequency response: natural frequencies and damping ratios.

All inputs are fitted at once with common poles by vector fitting (Gustavsen and Semlyen,
1999) on the positive-frequency band, in its complex form: each response is modelled as

    H_j(s) = sum_n c_jn / (s - a_n) + d_j + e_j s,   s = j omega,

with complex poles a_n shared by every input. The poles are relocated iteratively (the zeros
of a weighting function sigma(s) = 1 + sum_n g_n / (s - a_n), found from one linear least
squares problem per iteration), then the residues are solved with the poles fixed. Each input
may be known at its own lines (interleaved multisines); lines are weighted by the inverse of
their estimated noise where the response carries one (``FrequencyResponse.noise``).

A physical mode shows up as a pole near j omega_k with omega_n = |a| and zeta = -Re(a)/|a|.
A fitted pole is accepted as a mode only when

- it is stable and its damping ratio is plausible: below ``max_damping`` and with a
  half-power bandwidth 2 zeta f_n of at least ``min_bandwidth_lines`` of the line spacing
  (a narrower pole between lines cannot be told from noise);
- it lies inside the measured band with measured lines on both sides within
  ``max_gap_lines`` line spacings (not in a gap that the coherence filter left);
- its residue explains a real part of the measured response: leaving the pole out (the
  residues refitted) raises the misfit by at least ``significance`` times the misfit's own
  noise level per line (chi-square over its reduced value), and the pole's term is at least
  ``min_share`` of |H| at the measured lines next to it;
- it is stable across model orders: the fit is repeated for every order in ``orders``
  (complex poles) and a mode must be accepted, at the same frequency (within
  ``stable_frequency``) and damping (within ``stable_damping``), in at least ``stable_in``
  of them (a stabilisation diagram, as in LSCF/PolyMAX practice).

The modes are numbered in frequency order. Each carries a standard uncertainty of its
frequency and damping ratio from the linearised least squares at the highest stable order
(the lines' noise, scaled by the reduced chi-square where that exceeds one). A mode asked for
but not found is reported as missing, never replaced by another pole.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array, Complex
from ..errors import IdentificationError
from .frf import FrequencyResponse

__all__ = ["FittedMode", "ModalFit", "modal_fit"]


@dataclass(frozen=True)
class FittedMode:
    """One identified mode."""

    natural_frequency_hz: float
    damping_ratio: float
    residues: Complex  # per input, at the fitted pole, in the unit of h times rad/s
    peak: float  # largest |H| / |H without this pole| at the pole's frequency
    frequency_std_hz: float = math.nan  # standard uncertainty of natural_frequency_hz
    damping_std: float = math.nan  # standard uncertainty of damping_ratio
    significance: float = math.nan  # misfit rise without the pole, over the noise level
    orders: int = 0  # model orders in which the mode was accepted


@dataclass(frozen=True)
class ModalFit:
    """Result of :func:`modal_fit`.

    Attributes
    ----------
    modes
        The accepted modes, ascending in frequency, at most ``n_modes`` of them.
    missing
        Mode numbers (1-based) asked for and not found.
    poles_rad_s
        Every pole of the final rational model (rad/s): the modes and the well-damped or
        out-of-band poles that carry the background; rejected light poles are left out.
    residues
        (inputs, poles) residues, and ``direct``, ``slope`` the d_j, e_j terms.
    relative_error
        RMS weighted misfit over the lines used (relative where no noise is known, in noise
        standard deviations otherwise).
    order
        Number of complex poles of the fit the modes were taken from.
    """

    modes: tuple[FittedMode, ...]
    poles_rad_s: Complex
    residues: Complex
    direct: Complex
    slope: Complex
    inputs: tuple[str, ...]
    relative_error: float
    missing: tuple[int, ...] = ()
    all_modes: tuple[FittedMode, ...] = ()
    order: int = 0

    def frequency_response(self, frequency_hz: ArrayLike) -> Complex:
        """The fitted rational model, ``h[1, inputs, n_freq]`` (valid inside the band)."""
        s = 2j * math.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        basis = 1.0 / (s[:, None] - self.poles_rad_s[None, :])
        h = self.residues @ basis.T + self.direct[:, None] + self.slope[:, None] * s[None, :]
        return h[None, :, :]

    @property
    def natural_frequency_hz(self) -> Array:
        """Frequencies of the reported modes."""
        return np.asarray([m.natural_frequency_hz for m in self.modes])

    @property
    def damping_ratio(self) -> Array:
        """Damping ratios of the reported modes."""
        return np.asarray([m.damping_ratio for m in self.modes])


@dataclass(frozen=True)
class _Lines:
    s: Complex  # j omega of the lines used
    h: Complex
    w: Array  # weight per line
    noise_weighted: bool = False  # w is 1 / the lines' noise (else 1 / |h|)


def _data(
    response: FrequencyResponse, band_hz: tuple[float, float] | None, min_coherence: float
) -> list[_Lines]:
    rows = []
    noise = response.noise
    use_noise = noise is not None
    for j in range(len(response.inputs)):
        mask = response.excited[0, j]
        f = response.frequency_hz[mask]
        h = response.h[0, j, mask]
        coherence = response.coherence[0, j, mask]
        keep = coherence >= min_coherence
        if band_hz is not None:
            keep &= (f >= band_hz[0]) & (f <= band_hz[1])
        if keep.sum() < 4:
            message = f"input {response.inputs[j]} has {keep.sum()} usable lines (need >= 4)"
            raise IdentificationError(message)
        magnitude = np.abs(h[keep])
        sigma = None
        if noise is not None:
            sigma = np.asarray(noise[0, j, mask][keep], dtype=float)
            if not np.all(np.isfinite(sigma)) or not np.all(sigma > 0):
                use_noise = False
        rows.append((f[keep], h[keep], magnitude, sigma))
    out = []
    for f, h, magnitude, sigma in rows:
        if use_noise and sigma is not None:
            weight = 1.0 / np.maximum(sigma, 1e-9 * magnitude)
        else:
            weight = 1.0 / np.maximum(magnitude, 1e-3 * np.median(magnitude))
        out.append(_Lines(np.asarray(2j * math.pi * f, dtype=complex), h, weight, bool(use_noise)))
    return out


def modal_fit(
    response: FrequencyResponse,
    n_modes: int = 2,
    *,
    orders: Sequence[int] = (12, 16, 20, 24, 28),
    iterations: int = 12,
    band_hz: tuple[float, float] | None = None,
    min_coherence: float = 0.9,
    require: bool = True,
    max_damping: float = 0.2,
    min_bandwidth_lines: float = 0.1,
    max_gap_lines: float = 2.5,
    significance: float = 50.0,
    min_share: float = 0.2,
    stable_frequency: float = 0.005,
    stable_damping: float = 0.2,
    stable_in: int = 3,
) -> ModalFit:
    """Fit common poles to every input of ``response`` and report its first ``n_modes`` modes.

    Parameters
    ----------
    n_modes
        Number of modes to report, in frequency order.
    orders
        Model orders (complex poles) of the stabilisation diagram.
    band_hz
        Lines used; default all.
    min_coherence
        Lines with a lower coherence are left out.
    require
        Raise :class:`IdentificationError` when fewer than ``n_modes`` modes are found;
        otherwise report the others in ``missing``.

    The acceptance thresholds are described in the module documentation.
    """
    orders = sorted({int(n) for n in orders})
    if n_modes < 1 or not orders or orders[0] < 1:
        message = f"need n_modes >= 1 and orders >= 1, got n_modes={n_modes}, orders={orders}"
        raise IdentificationError(message)
    if stable_in > len(orders):
        message = f"stable_in={stable_in} exceeds the {len(orders)} orders given"
        raise IdentificationError(message)
    data = _data(response, band_hz, min_coherence)
    # An input's residues need fewer unknowns than lines: cap the orders at half the lines of
    # the sparsest input, keeping as many orders (in steps of 2) as were asked for.
    cap = max(2, min(len(d.s) for d in data) // 2)
    if orders[-1] > cap:
        orders = sorted({max(2, cap - 2 * k) for k in range(len(orders))})
        stable_in = min(stable_in, len(orders))
    lines = np.unique(np.concatenate([np.abs(d.s) for d in data])) / (2 * math.pi)
    spacing = float(np.median(np.diff(lines))) if len(lines) > 1 else 1.0
    rules = _Rules(
        low=float(lines[0]),
        high=float(lines[-1]),
        lines=lines,
        spacing=spacing,
        max_damping=max_damping,
        min_bandwidth=min_bandwidth_lines * spacing,
        max_gap=max_gap_lines * spacing,
        significance=significance,
        min_share=min_share,
    )
    scale = 2 * math.pi * float(lines[-1])  # work with s / scale for conditioning
    fits = []
    for order in orders:
        a = _vector_fit(data, order, iterations, scale, rules)
        fits.append((order, a, _candidates(data, a, scale, rules)))
    stable = _stabilised(fits, stable_frequency, stable_damping, stable_in)
    # The modes are taken from the highest order that holds the most of the stable ones.
    order, a, _ = max(fits, key=lambda f: (sum(f[0] in m.index_at for m in stable), f[0]))
    modes_at = {m.index_at[order]: m for m in stable if order in m.index_at}
    # Final model: every pole but the unresolved ones, which could put a false peak between
    # the lines, and those the lines do not support; then every pole refined.
    keep_poles = [n for n in range(len(a)) if n in modes_at or not rules.unresolved(a[n] * scale)]
    keep_poles = _prune(data, a, scale, keep_poles, set(modes_at))
    a_final = _refine(data, a[keep_poles], scale)
    residues, direct, slope, error = _residues(data, a_final, scale)
    reported = []
    for k, n in enumerate(keep_poles):
        if n not in modes_at:
            continue
        pole = a_final[k] * scale
        frequency = abs(pole) / (2 * math.pi)
        zeta = -pole.real / abs(pole)
        std = _pole_std(data, a_final, residues, direct, slope, scale, k)
        f_std, z_std = _mode_std(pole, std * scale)
        reported.append(
            FittedMode(
                natural_frequency_hz=frequency,
                damping_ratio=zeta,
                residues=residues[:, k] * scale,
                peak=_peak(residues, direct, slope, a_final, k, scale),
                frequency_std_hz=f_std,
                damping_std=z_std,
                significance=modes_at[n].significance,
                orders=len(modes_at[n].orders_at),
            )
        )
    found = tuple(sorted(reported, key=lambda m: m.natural_frequency_hz))
    missing = tuple(range(len(found) + 1, n_modes + 1))
    if missing and require:
        named = ", ".join(str(k) for k in missing)
        message = (
            f"mode {named} missing: {len(found)} mode(s) found in "
            f"{rules.low / 1e3:.1f}-{rules.high / 1e3:.1f} kHz, {n_modes} asked for"
            + (
                " (at " + ", ".join(f"{m.natural_frequency_hz / 1e3:.3f}" for m in found) + " kHz)"
                if found
                else ""
            )
        )
        raise IdentificationError(message)
    return ModalFit(
        modes=found[:n_modes],
        poles_rad_s=a_final * scale,
        residues=residues * scale,
        direct=direct,
        slope=slope / scale,
        inputs=response.inputs,
        relative_error=error,
        missing=missing,
        all_modes=found,
        order=order,
    )


@dataclass(frozen=True)
class _Rules:
    low: float
    high: float
    lines: Array
    spacing: float
    max_damping: float
    min_bandwidth: float
    max_gap: float
    significance: float
    min_share: float

    def unresolved(self, pole: complex) -> bool:
        """A pole in the band narrower than the lines can resolve (it fits noise between
        lines and would put a false peak there)."""
        frequency = abs(pole) / (2 * math.pi)
        zeta = -pole.real / abs(pole)
        inside = self.low <= frequency <= self.high
        return inside and 2 * zeta * frequency < self.min_bandwidth

    def plausible(self, pole: complex) -> bool:
        frequency = abs(pole) / (2 * math.pi)
        zeta = -pole.real / abs(pole)
        if not (self.low < frequency < self.high) or not 0 < zeta < self.max_damping:
            return False
        if 2 * zeta * frequency < self.min_bandwidth:
            return False
        below = self.lines[self.lines < frequency]
        above = self.lines[self.lines > frequency]
        if len(below) < 2 or len(above) < 2:
            return False
        return frequency - below[-1] <= self.max_gap and above[0] - frequency <= self.max_gap


@dataclass
class _Candidate:
    frequency: float
    zeta: float
    significance: float
    index_at: dict[int, int]
    orders_at: list[int]


def _vector_fit(
    data: list[_Lines], order: int, iterations: int, scale: float, rules: _Rules
) -> Complex:
    start = np.linspace(rules.low, rules.high, order) * 2 * math.pi
    a: Complex = np.asarray((-0.01 * start + 1j * start) / scale, dtype=complex)
    for _ in range(iterations):
        a = _relocate(data, a, scale)
    return a


def _chi2(data: list[_Lines], a: Complex, scale: float) -> float:
    return _residues(data, a, scale)[3] ** 2 * sum(len(d.s) for d in data)


def _candidates(
    data: list[_Lines], a: Complex, scale: float, rules: _Rules
) -> list[tuple[int, float, float, float]]:
    """(index, frequency, zeta, significance) of the poles accepted as modes at one order."""
    residues, _, _, error = _residues(data, a, scale)
    count = sum(len(d.s) for d in data)
    chi2 = error**2 * count
    n_inputs = len(data)
    dof = max(2 * count - 2 * len(a) * (n_inputs + 1) - 4 * n_inputs, 1)
    reduced = chi2 / dof
    accepted = []
    for n, pole_scaled in enumerate(a):
        pole = pole_scaled * scale
        if not rules.plausible(pole):
            continue
        without = np.delete(a, n)
        rise = (_chi2(data, without, scale) - chi2) / reduced
        if rise < rules.significance * (n_inputs + 1):
            continue
        if _share(data, residues[:, n], pole_scaled, scale) < rules.min_share:
            continue
        frequency = abs(pole) / (2 * math.pi)
        accepted.append((n, frequency, -pole.real / abs(pole), rise / (n_inputs + 1)))
    return accepted


def _share(data: list[_Lines], residue: Complex, pole: complex, scale: float) -> float:
    """Largest |pole term| / |H| over each input's two lines nearest the pole."""
    best = 0.0
    for j, d in enumerate(data):
        nearest = np.argsort(np.abs(d.s / scale - 1j * abs(pole)))[:2]
        term = np.abs(residue[j] / (d.s[nearest] / scale - pole))
        best = max(best, float(np.max(term / np.abs(d.h[nearest]))))
    return best


def _stabilised(
    fits: list[tuple[int, Complex, list[tuple[int, float, float, float]]]],
    stable_frequency: float,
    stable_damping: float,
    stable_in: int,
) -> list[_Candidate]:
    """Modes accepted at the same frequency and damping in at least ``stable_in`` orders."""
    groups: list[_Candidate] = []
    for order, _, accepted in fits:
        for n, frequency, zeta, rise in accepted:
            match = next(
                (
                    g
                    for g in groups
                    if abs(frequency - g.frequency) <= stable_frequency * g.frequency
                    and abs(zeta - g.zeta) <= stable_damping * g.zeta
                    and order not in g.index_at
                ),
                None,
            )
            if match is None:
                groups.append(_Candidate(frequency, zeta, rise, {order: n}, [order]))
            else:
                match.frequency, match.zeta = frequency, zeta  # follow the higher order
                match.significance = rise
                match.index_at[order] = n
                match.orders_at.append(order)
    return [g for g in groups if len(g.orders_at) >= stable_in]


def _peak(
    residues: Complex, direct: Complex, slope: Complex, a: Complex, n: int, scale: float
) -> float:
    """Largest |H| / |H without pole n| at the pole's frequency (how much it lifts H)."""
    s_n = np.array([1j * abs(a[n])])
    basis = _basis(s_n, a)[0]
    full = residues @ basis + direct + slope * s_n[0]
    without = full - residues[:, n] * basis[n]
    return float(np.max(np.abs(full) / np.maximum(np.abs(without), 1e-300)))


def _linearised(
    data: list[_Lines],
    a: Complex,
    residues: Complex,
    direct: Complex,
    slope: Complex,
    scale: float,
    k: int,
) -> tuple[Array, Array]:
    """The weighted least squares linearised in pole ``k`` (real and imaginary part first)
    and every input's residues, direct term and slope: (real Jacobian, real residual)."""
    n = len(a)
    width = 2 + 2 * len(data) * (n + 2)
    rows = []
    residual = []
    for j, d in enumerate(data):
        x = d.s / scale
        phi = _basis(x, a)
        jac = np.zeros((len(x), width), dtype=complex)
        d_pole = residues[j, k] * phi[:, k] ** 2  # dH / da_k
        jac[:, 0] = d_pole
        jac[:, 1] = 1j * d_pole
        own = np.hstack([phi, np.ones((len(x), 1)), x[:, None]])
        k0 = 2 + 2 * j * (n + 2)
        jac[:, k0 : k0 + n + 2] = own
        jac[:, k0 + n + 2 : k0 + 2 * (n + 2)] = 1j * own
        model = phi @ residues[j] + direct[j] + slope[j] * x
        rows.append(jac * d.w[:, None])
        residual.append((model - d.h) * d.w)
    jac_all = np.vstack(rows)
    r = np.concatenate(residual)
    return np.vstack([jac_all.real, jac_all.imag]), np.concatenate([r.real, r.imag])


def _prune(
    data: list[_Lines], a: Complex, scale: float, keep: list[int], modes: set[int]
) -> list[int]:
    """``keep`` without the poles that are not modes and that the lines do not support: one
    at a time, the pole whose removal raises the misfit least goes while that rise is below
    the Bayesian information criterion's price of its parameters (ln N / 2 per real
    parameter, N real data, in units of the lines' noise). Poles that only fit noise pull
    the modes' poles with them when those are refined."""
    if not data[0].noise_weighted:
        return keep  # the misfit is not in units of the noise: no criterion to apply
    keep = list(keep)
    rows = 2 * sum(len(d.s) for d in data)
    price = 0.5 * math.log(rows) * (2 + 2 * len(data))
    while True:
        base = _chi2(data, a[keep], scale)
        rises = [
            (_chi2(data, a[[m for m in keep if m != n]], scale) - base, n)
            for n in keep
            if n not in modes
        ]
        if not rises:
            return keep
        rise, n = min(rises)
        if rise >= price:
            return keep
        keep.remove(n)


def _refine(data: list[_Lines], a: Complex, scale: float, iterations: int = 20) -> Complex:
    """Every pole moved to the minimum of the weighted misfit: Levenberg-Marquardt in the
    poles with every input's residues, direct term and slope projected out (variable
    projection), so that one step costs one residue fit.

    The relocation iterations of vector fitting linearise the problem with the measured
    response in the denominator, and with noise on the lines they leave the poles biased
    (by about 1.5 standard uncertainties for the damping of a mode narrower than the line
    spacing, over 20 seeds of the realistic bench). The weighted least squares itself, the
    maximum-likelihood estimate for noise of the stated level, is not biased that way."""
    n = len(a)
    if n == 0:
        return a
    cost = _chi2(data, a, scale)
    damping = 1e-3
    for _ in range(iterations):
        rows, rhs = [], []
        for d in data:
            x = d.s / scale
            phi = _basis(x, a)
            own = np.hstack([phi, np.ones((len(x), 1)), x[:, None]]) * d.w[:, None]
            q, _ = np.linalg.qr(own)
            c, *_ = np.linalg.lstsq(own, d.h * d.w, rcond=None)
            residual = own @ c - d.h * d.w
            jac = c[:n][None, :] * phi**2 * d.w[:, None]  # dH / da_k, analytic in a_k
            jac = jac - q @ (q.conj().T @ jac)  # the linear unknowns refitted
            rows.append(np.block([[jac.real, -jac.imag], [jac.imag, jac.real]]))
            rhs.append(np.concatenate([residual.real, residual.imag]))
        jac_all, r = np.vstack(rows), np.concatenate(rhs)
        norms = np.linalg.norm(jac_all, axis=0)
        norms[norms == 0] = 1.0
        scaled = jac_all / norms
        normal = scaled.T @ scaled
        gradient = scaled.T @ r
        for _attempt in range(8):
            step = np.linalg.solve(normal + damping * np.diag(np.diag(normal) + 1e-12), -gradient)
            step = step / norms
            trial = a + step[:n] + 1j * step[n:]
            if np.all(trial.real < 0):
                trial_cost = _chi2(data, trial, scale)
                if trial_cost < cost:
                    break
            damping *= 4.0
        else:
            return a
        improvement = cost - trial_cost
        a, cost = trial, trial_cost
        damping = max(damping / 3.0, 1e-9)
        if improvement <= 1e-9 * cost:
            break
    return a


def _pole_std(
    data: list[_Lines],
    a: Complex,
    residues: Complex,
    direct: Complex,
    slope: Complex,
    scale: float,
    k: int,
) -> complex:
    """Standard uncertainty of pole ``k`` (real and imaginary part, as a complex number) from
    the linearised weighted least squares in that pole and every residue, the other poles
    held (they carry the background and are not reported)."""
    real, r = _linearised(data, a, residues, direct, slope, scale, k)
    # Weighted by the lines' noise (E|n|^2 = sigma^2), each real and imaginary part has
    # variance 1/2; the misfit over its degrees of freedom (every pole and residue counted)
    # takes over where it is larger: the model does not explain the lines to their noise.
    n, n_inputs = len(a), len(data)
    dof = max(real.shape[0] - 2 * n - 2 * n_inputs * (n + 2), 1)
    misfit = float(np.sum(r**2)) / dof
    reduced = max(misfit, 0.5) if data[0].noise_weighted else misfit
    norms = np.linalg.norm(real, axis=0)
    norms[norms == 0] = 1.0
    try:  # columns scaled to unit norm: residues and poles differ by many decades
        _, singular, vt = np.linalg.svd(real / norms, full_matrices=False)
    except np.linalg.LinAlgError:
        return complex(math.nan, math.nan)
    inverse = np.where(singular > singular[0] * 1e-10, 1.0 / np.maximum(singular, 1e-300), 0)
    variance = (vt[:, :2].T ** 2 @ inverse**2) * reduced / norms[:2] ** 2
    return complex(math.sqrt(variance[0]), math.sqrt(variance[1]))


def _mode_std(pole: complex, std: complex) -> tuple[float, float]:
    """Uncertainty of f_n = |a| / 2 pi and zeta = -Re a / |a| from that of Re a, Im a."""
    sr, si = std.real, std.imag
    magnitude = abs(pole)
    df = math.hypot(pole.real / magnitude * sr, pole.imag / magnitude * si) / (2 * math.pi)
    # zeta = -x / sqrt(x^2 + y^2): dz/dx = -y^2 / r^3, dz/dy = x y / r^3
    r3 = magnitude**3
    dz = math.hypot(pole.imag**2 / r3 * sr, pole.real * pole.imag / r3 * si)
    return df, dz


def _basis(s: Complex, a: Complex) -> Complex:
    return 1.0 / (s[:, None] - a[None, :])


def _relocate(data: list[_Lines], a: Complex, scale: float) -> Complex:
    """One pole relocation: fit sigma, return its zeros (stable ones)."""
    blocks = []
    targets = []
    n = len(a)
    for d in data:
        s, h, w = d.s, d.h, d.w
        phi = _basis(s / scale, a)
        own = np.hstack([phi, np.ones((len(s), 1)), (s / scale)[:, None]])  # c_j, d_j, e_j
        common = -h[:, None] * phi  # g
        matrix = np.hstack([own, common]) * w[:, None]
        rhs = h * w
        # Eliminate the input's own unknowns by QR: keep the rows acting on g only.
        q, r = np.linalg.qr(matrix)
        k = own.shape[1]
        blocks.append(r[k:, k:])
        targets.append((q.conj().T @ rhs)[k:])
    g, *_ = np.linalg.lstsq(np.vstack(blocks), np.concatenate(targets), rcond=None)
    zeros = np.linalg.eigvals(np.diag(a) - np.outer(np.ones(n), g))
    return np.where(zeros.real > 0, -np.conj(zeros), zeros)


def _residues(
    data: list[_Lines], a: Complex, scale: float
) -> tuple[Complex, Complex, Complex, float]:
    n = len(a)
    residues = np.empty((len(data), n), dtype=complex)
    direct = np.empty(len(data), dtype=complex)
    slope = np.empty(len(data), dtype=complex)
    errors = []
    for j, d in enumerate(data):
        s, h, w = d.s, d.h, d.w
        phi = _basis(s / scale, a)
        matrix = np.hstack([phi, np.ones((len(s), 1)), (s / scale)[:, None]])
        x, *_ = np.linalg.lstsq(matrix * w[:, None], h * w, rcond=None)
        residues[j], direct[j], slope[j] = x[:n], x[n], x[n + 1]
        errors.append(np.abs((matrix @ x - h) * w) ** 2)
    return residues, direct, slope, float(math.sqrt(np.mean(np.concatenate(errors))))

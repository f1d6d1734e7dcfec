"""Stroke-aware section gains: the most static gain that still suppresses the chosen modes
and keeps every other mode of the band below a level.

The paper's objective (:mod:`.gains`) fits mode 1 to uniform drive and the suppressed modes
to zero, then the retune scales the largest gain to 1. The problem is underdetermined, and
rescaling keeps one corner of the feasible set, not the best one. Here the same measured
(fitted) responses give a linear programme:

    maximise    s^T g                                   (static gain, usable stroke)
    subject to  |r_k^T g| <= tau |r_k^T 1|              each suppressed mode k
                |H(f_j) g| <= L s^T g                   each other mode j of the band
                lower <= g <= 1

with ``s`` the static response of each section, ``r_k`` the residues of mode ``k`` (its
modal force per section, from the fit), ``H(f_j)`` the responses at the other modes' peaks
and ``L`` the level they must stay under: the suppressed modes' peak with uniform drive,
less ``margin_db``. |z| <= t is written as Re(exp(-i theta) z) <= t over 32 angles (the
polygon lies within 0.05 dB of the circle). The usable stroke at the amplifier limits is
proportional to ``s^T g / max g``, so with ``max g <= 1`` the programme maximises it.
Raising the margin lowers the stroke: :func:`tradeoff` tabulates it.

A load that changes (temperature, glue, wear) moves the suppressed mode and changes its
shape, and to first order a mode's shape changes by a combination of the other modes'
shapes. Gains that only null the suppressed modal force leave the mixed-in neighbours
driven, so the suppression falls off as the load drifts. :func:`robust_gains` trades stroke
for width: it keeps the drive's whole response within ``width`` of the suppressed mode
``depth_db`` below the uniform drive's peak, which nulls the mode and the neighbours'
contribution there together, and lets channels run slightly negative (``negative``, as far
as the amplifier's asymmetric limits allow without losing span).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..arrays import Array, Complex
from ..errors import TuningError
from ..identification.fit import ModalFit

__all__ = [
    "ANGLES",
    "StrokeGains",
    "drift_db",
    "peaks_db",
    "robust_gains",
    "shifted",
    "stroke_gains",
    "tradeoff",
    "windows",
]

ANGLES = 32


@dataclass(frozen=True)
class StrokeGains:
    """Gains of :func:`stroke_gains` and what the fitted model predicts for them."""

    gains: Array  # largest 1
    static_ratio: float  # static gain over that of uniform drive
    margin_db: float  # below the reference level the other modes are kept
    level_db: float  # the level (dB above static) no other mode may pass
    peaks_db: Array  # predicted peak of each band mode above static, dB
    modes_hz: Array  # the band modes' frequencies


def _static(fit: ModalFit, low_hz: float) -> Array:
    return np.real(fit.frequency_response([low_hz])[0, :, 0])


def _around(f0: float, zeta: float) -> Array:
    """Frequencies where a mode of damping ``zeta`` at ``f0`` peaks for some drive."""
    return f0 * np.array([1 - 2 * zeta, 1 - zeta, 1.0, 1 + zeta, 1 + 2 * zeta])


def windows(centres_hz: Array, width: float = 0.05) -> list[tuple[float, float]]:
    """Where the peak of each mode is looked for: within ``width`` of it and no further than
    half-way to its neighbours, so that a cluster of modes gives each its own peak."""
    centres = np.asarray(centres_hz, dtype=float)
    out = []
    for k, f0 in enumerate(centres):
        low, high = (1 - width) * f0, (1 + width) * f0
        if k > 0:
            low = max(low, 0.5 * (centres[k - 1] + f0))
        if k + 1 < len(centres):
            high = min(high, 0.5 * (f0 + centres[k + 1]))
        out.append((float(low), float(high)))
    return out


def peaks_db(fit: ModalFit, gains: Array, low_hz: float, width: float = 0.05) -> Array:
    """Peak above static (dB) of the drive ``gains`` around every mode of the band."""
    static = abs(float(_static(fit, low_hz) @ gains))
    out = []
    centres = np.asarray([m.natural_frequency_hz for m in fit.all_modes or fit.modes])
    for low, high in windows(centres, width):
        f = np.linspace(low, high, 1201)
        magnitude = np.abs(gains @ fit.frequency_response(f)[0])
        out.append(20 * math.log10(float(magnitude.max()) / static) if static > 0 else math.inf)
    return np.asarray(out)


def _below(rows: Complex, bound: Array, angles: int) -> tuple[Array, Array]:
    """Rows of A_ub, b_ub for |rows @ g| <= bound @ g (each complex row separately)."""
    theta = 2 * math.pi * np.arange(angles) / angles
    turn = np.exp(-1j * theta)
    a = np.concatenate([np.real(turn[:, None] * row[None, :]) - bound[None, :] for row in rows])
    return a, np.zeros(a.shape[0])


def _targets(fit: ModalFit, suppress: Sequence[int]) -> tuple[Array, list]:
    """The band modes' frequencies and the fitted modes ``suppress`` names."""
    frequencies = np.asarray([m.natural_frequency_hz for m in fit.all_modes or fit.modes])
    targets = [fit.modes[k - 1] for k in suppress if 1 <= k <= len(fit.modes)]
    if len(targets) != len(suppress) or not suppress or min(suppress) < 2:
        message = f"suppress must name fitted modes >= 2, got {list(suppress)}"
        raise TuningError(message)
    return frequencies, targets


def _others(
    fit: ModalFit, skip: Sequence[tuple[float, float]], bound: Array, angles: int
) -> list[tuple[Array, Array]]:
    """Rows keeping |H g| <= bound @ g around every band mode but mode 1 and those inside
    one of the ``skip`` ranges (Hz)."""
    mode1_hz = fit.modes[0].natural_frequency_hz
    blocks = []
    for mode in fit.all_modes or fit.modes:
        f0 = mode.natural_frequency_hz
        if f0 == mode1_hz or any(low <= f0 <= high for low, high in skip):
            continue
        rows = fit.frequency_response(_around(f0, mode.damping_ratio))[0].T
        blocks.append(_below(rows, bound, angles))
    return blocks


def stroke_gains(
    fit: ModalFit,
    suppress: Sequence[int],
    low_hz: float,
    *,
    margin_db: float = 1.0,
    reference_db: float | None = None,
    positive: bool = True,
    depth_db: float = 40.0,
    angles: int = ANGLES,
) -> StrokeGains:
    """The gains of the most static gain that suppress ``suppress`` (modal force down by
    ``depth_db`` against uniform drive) and keep every other band mode but mode 1 at least
    ``margin_db`` below ``reference_db`` (default: the highest suppressed peak with uniform
    drive); a :class:`TuningError` when no gains can."""
    frequencies, targets = _targets(fit, suppress)
    n = fit.residues.shape[0]
    uniform = np.ones(n)
    static = _static(fit, low_hz)
    if reference_db is None:
        before = peaks_db(fit, uniform, low_hz)
        reference_db = max(
            float(before[int(np.argmin(np.abs(frequencies - m.natural_frequency_hz)))])
            for m in targets
        )
    level = 10 ** ((reference_db - margin_db) / 20)
    tau = 10 ** (-depth_db / 20)
    blocks = []
    for mode in targets:
        r = mode.residues
        # the modal force relative to the static gain, down by depth_db against uniform drive
        bound = tau * abs(complex(r @ uniform)) * static / float(static @ uniform)
        blocks.append(_below(r[None, :], bound, angles))
    blocks += _others(
        fit, [(f, f) for f in (m.natural_frequency_hz for m in targets)], level * static, angles
    )
    a_ub = np.concatenate([b[0] for b in blocks])
    b_ub = np.concatenate([b[1] for b in blocks])
    # Rows in m/V and (m/V)(rad/s) are tiny next to the solver's absolute tolerances: each
    # row and the objective scaled to a largest entry of 1.
    scale = np.abs(a_ub).max(axis=1)
    scale[scale == 0] = 1.0
    lower = 0.0 if positive else -1.0
    done = scipy.optimize.linprog(
        -static / np.abs(static).max(),
        A_ub=a_ub / scale[:, None],
        b_ub=b_ub / scale,
        bounds=[(lower, 1.0)] * n,
        method="highs",
    )
    if done.status != 0 or not np.abs(done.x).max() > 1e-9:
        why = done.message if done.status != 0 else "only zero gains meet it"
        message = (
            f"no {'positive ' if positive else ''}gains suppress mode(s) "
            f"{', '.join(map(str, suppress))} by {depth_db:g} dB and keep the other modes "
            f"{margin_db:g} dB below {reference_db:+.1f} dB ({why})"
        )
        raise TuningError(message)
    gains = np.asarray(done.x) / np.abs(done.x).max()
    return StrokeGains(
        gains=gains,
        static_ratio=float(static @ gains / (static @ uniform)),
        margin_db=float(margin_db),
        level_db=float(reference_db - margin_db),
        peaks_db=peaks_db(fit, gains, low_hz),
        modes_hz=frequencies,
    )


def robust_gains(
    fit: ModalFit,
    suppress: Sequence[int],
    low_hz: float,
    *,
    width: float = 0.01,
    depth_db: float = 30.0,
    margin_db: float = 1.0,
    reference_db: float | None = None,
    negative: float = 30.0 / 130.0,
    angles: int = ANGLES,
) -> StrokeGains:
    """The gains of the most static gain whose response within ``width`` (relative) of each
    suppressed mode stays ``depth_db`` below that mode's peak with uniform drive, every
    other band mode but mode 1 at least ``margin_db`` below ``reference_db`` (as
    :func:`stroke_gains`), the largest gain 1 and none below ``-negative``; a
    :class:`TuningError` when no gains can."""
    if not 0.0 < width <= 0.05:
        message = f"robust width must be in (0, 0.05] (relative to the mode), got {width!r}"
        raise TuningError(message)
    if not 0.0 <= negative <= 1.0:
        message = f"robust negative gain limit must be in [0, 1], got {negative!r}"
        raise TuningError(message)
    frequencies, targets = _targets(fit, suppress)
    n = fit.residues.shape[0]
    static = _static(fit, low_hz)
    before = peaks_db(fit, np.ones(n), low_hz)
    at = [int(np.argmin(np.abs(frequencies - m.natural_frequency_hz))) for m in targets]
    if reference_db is None:
        reference_db = max(float(before[k]) for k in at)
    level = 10 ** ((reference_db - margin_db) / 20)
    blocks = []
    inside: list[tuple[float, float]] = []
    for mode, k in zip(targets, at, strict=True):
        f0 = mode.natural_frequency_hz
        f = np.linspace((1 - width) * f0, (1 + width) * f0, 41)
        bound = 10 ** ((float(before[k]) - depth_db) / 20) * static
        blocks.append(_below(fit.frequency_response(f)[0].T, bound, angles))
        inside.append(((1 - width) * f0, (1 + width) * f0))
    blocks += _others(fit, inside, level * static, angles)
    a_ub = np.concatenate([b[0] for b in blocks])
    scale = np.abs(a_ub).max(axis=1)
    scale[scale == 0] = 1.0
    a_ub = a_ub / scale[:, None]
    best: Array | None = None
    why = "only zero gains meet it"
    # The constraints are homogeneous: the best gains have one channel at 1; each is tried.
    for top in range(n):
        bounds = [(1.0, 1.0) if j == top else (-negative, 1.0) for j in range(n)]
        done = scipy.optimize.linprog(
            -static / np.abs(static).max(),
            A_ub=a_ub,
            b_ub=np.zeros(a_ub.shape[0]),
            bounds=bounds,
            method="highs",
        )
        if done.status != 0:
            why = done.message
            continue
        if best is None or static @ done.x > static @ best:
            best = np.asarray(done.x)
    if best is None or not static @ best > 0:
        message = (
            f"no gains (none below {-negative:g}) keep the response within {width:.1%} of "
            f"mode(s) {', '.join(map(str, suppress))} {depth_db:g} dB down and the other "
            f"modes {margin_db:g} dB below {reference_db:+.1f} dB ({why}); a smaller "
            "retune.robust_depth_db or retune.robust_width asks less"
        )
        raise TuningError(message)
    return StrokeGains(
        gains=best,
        static_ratio=float(static @ best / static.sum()),
        margin_db=float(margin_db),
        level_db=float(reference_db - margin_db),
        peaks_db=peaks_db(fit, best, low_hz),
        modes_hz=frequencies,
    )


def shifted(
    fit: ModalFit,
    mode_hz: float,
    frequency: float = 1.0,
    damping: float = 1.0,
    *,
    keep_static: bool = False,
) -> ModalFit:
    """``fit`` with the mode at ``mode_hz`` moved: its natural frequency times ``frequency``
    and its damping ratio times ``damping``, residues kept (the mode's shape unchanged) or,
    with ``keep_static``, scaled with the pole so that the mode's static contribution
    ``-2 Re(r / p)`` is kept (the z loop's definition, that of
    :func:`..zloop.measure.shifted_bench`: a change of the mode's modal mass)."""
    poles = fit.poles_rad_s.copy()
    upper = np.nonzero(poles.imag > 0)[0]
    k = int(upper[np.argmin(np.abs(np.abs(poles[upper]) - 2 * math.pi * mode_hz))])
    omega = abs(poles[k]) * frequency
    zeta = min(-poles[k].real / abs(poles[k]) * damping, 0.99)
    moved = complex(-zeta * omega, omega * math.sqrt(1 - zeta**2))
    partner = np.nonzero(np.isclose(poles, np.conj(poles[k]), rtol=1e-12, atol=0.0))[0]
    residues = fit.residues
    if keep_static:
        residues = residues.copy()
        ratio = moved / poles[k]
        residues[:, k] *= ratio
        for j in partner:
            residues[:, j] *= np.conj(ratio)
    poles[k] = moved
    for j in partner:
        poles[j] = np.conj(moved)
    return dataclasses.replace(fit, poles_rad_s=poles, residues=residues)


def drift_db(
    fit: ModalFit,
    gains: Array,
    mode: int,
    low_hz: float,
    shifts: Sequence[float] = (-0.01, -0.005, 0.0, 0.005, 0.01),
    *,
    damping: float = 1.0,
) -> Array:
    """Suppression of ``mode`` (1-based, of the fit's modes) by ``gains``, in dB below its
    peak with uniform drive, with the mode moved by each relative frequency shift (and its
    damping times ``damping``), on the fitted model."""
    f0 = fit.modes[mode - 1].natural_frequency_hz
    out = []
    for shift in shifts:
        moved = shifted(fit, f0, 1 + shift, damping)
        f = np.linspace(0.97 * f0 * (1 + shift), 1.03 * f0 * (1 + shift), 1201)
        h = moved.frequency_response(f)[0]
        static = _static(moved, low_hz)
        peak = float(np.abs(gains @ h).max()) / abs(float(static @ gains))
        reference = float(np.abs(h.sum(axis=0)).max()) / float(static.sum())
        out.append(20 * math.log10(reference / peak))
    return np.asarray(out)


def tradeoff(
    fit: ModalFit,
    suppress: Sequence[int],
    low_hz: float,
    margins_db: Sequence[float] = (0.0, 1.0, 2.0, 3.0, 6.0),
    *,
    positive: bool = True,
    depths_db: Sequence[float] = (40.0,),
    robust: tuple[float, float] | None = None,
) -> list[tuple[float, float | None]]:
    """Static gain (over uniform drive) against the margin: (margin, ratio or ``None`` where
    no gains meet it at any of ``depths_db``, tried in turn); with ``robust`` = (width,
    negative) of :func:`robust_gains` at those depths."""
    rows: list[tuple[float, float | None]] = []
    for margin in margins_db:
        ratio = None
        for depth in depths_db:
            try:
                if robust is None:
                    found = stroke_gains(
                        fit, suppress, low_hz, margin_db=margin, positive=positive, depth_db=depth
                    )
                else:
                    found = robust_gains(
                        fit,
                        suppress,
                        low_hz,
                        width=robust[0],
                        depth_db=depth,
                        margin_db=margin,
                        negative=robust[1],
                    )
            except TuningError:
                continue
            ratio = found.static_ratio
            break
        rows.append((float(margin), ratio))
    return rows

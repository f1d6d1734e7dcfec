"""Gains and mode peaks from measured frequency responses (what ``retune`` does).

A measured response is sparse (a multisine knows each input at its own lines), so both the
peaks and the gains are taken from a modal fit with common poles (:func:`modal_fit`): the
fit is evaluated finely around each mode for its peak, and at the fitted natural
frequencies for the gain problem.

A retune (:func:`run_retune`) checks the whole band, not only the modes it suppresses: the
verifying sweep reads the peak of every mode the per-section fit found in the band, before
and after, and fails when a mode it did not suppress ends above the suppressed modes' peak
with uniform drive less ``margin_db`` (the problem would only have moved). Its gains come
from one of :data:`OBJECTIVES`: ``stroke`` (the most static gain that suppresses the modes
and keeps the others below that level, :mod:`.stroke`), ``robust`` (the most static gain
whose whole response within ``robust_width`` of the suppressed modes stays
``robust_depth_db`` down, so that the suppression survives the load drifting; stroke is what
it costs) or ``paper`` (the paper's least squares, scaled so that the largest gain is 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array
from ..errors import TuningError
from ..identification.fit import ModalFit, modal_fit
from ..identification.frf import FrequencyResponse
from .gains import GainResult, TuningCase, paper_problem, solve
from .stroke import drift_db, peaks_db, robust_gains, stroke_gains, tradeoff, windows

OBJECTIVES = ("stroke", "robust", "paper")
DESIGN_ALLOWANCE_DB = 0.5
"""The stroke objective keeps the other modes this much further below the level than the
check asks, for what the fitted model gets wrong."""
DRIFT_SHIFTS = (-0.01, -0.005, 0.0, 0.005, 0.01)
DRIFT_DAMPING = (0.5, 0.8, 1.25, 2.0)
"""Factors on the suppressed mode's damping ratio for the damping drift table."""
SUPPRESSION_DEPTHS_DB = (40.0, 30.0, 20.0)
ROBUST_FLOOR_DB = 20.0
"""The robust objective asks its depth and then 1 dB less at a time, down to this."""
TRADEOFF_MARGINS_DB = (-6.0, -3.0, 0.0, 1.0, 2.0, 3.0, 6.0)

__all__ = [
    "DESIGN_ALLOWANCE_DB",
    "OBJECTIVES",
    "MeasuredPeaks",
    "RetuneCheck",
    "RetuneOutcome",
    "RobustSettings",
    "check_retune",
    "gains_from_measurement",
    "measured_peaks",
    "run_retune",
    "stroke_from_measurement",
    "uniform_reference_db",
]


@dataclass(frozen=True)
class MeasuredPeaks:
    """Modes and their peaks above static of one measured drive."""

    natural_frequency_hz: Array
    damping_ratio: Array
    peak_db: Array
    fit: ModalFit
    peak_std_db: Array  # standard uncertainty of each peak from the lines' noise (NaN: unknown)
    static: float  # |H| at the lowest line of the input, from the fit
    static_std: float  # its standard uncertainty (NaN: unknown)


def measured_peaks(
    response: FrequencyResponse,
    modes: int = 2,
    *,
    input_index: int = 0,
    width: float = 0.05,
    around_hz: ArrayLike | None = None,
) -> MeasuredPeaks:
    """Dominant ``modes`` of one input of ``response`` and their peaks above static, dB.

    With ``around_hz`` the peaks are taken around those frequencies instead (to compare a
    drive that suppresses a mode with the one before it), and the reported frequencies are
    the fitted poles nearest to them.
    """
    fit = modal_fit(response, modes, require=around_hz is None)
    f_in, h_in, _ = response.for_input(input_index)
    noise_in = (
        response.noise[0, input_index, response.excited[0, input_index]]
        if response.noise is not None
        else np.full(len(f_in), np.nan)
    )
    relative_noise = noise_in / np.abs(h_in)
    f_low = float(f_in.min())
    static = abs(complex(fit.frequency_response([f_low])[0, input_index, 0]))
    static_rel = float(relative_noise[np.argmin(f_in)])
    centres = fit.natural_frequency_hz if around_hz is None else np.asarray(around_hz)
    frequencies = fit.natural_frequency_hz
    if around_hz is not None:
        poles = np.abs(fit.poles_rad_s) / (2 * math.pi)
        frequencies = np.asarray([poles[np.argmin(np.abs(poles - c))] for c in centres])
    peaks = []
    stds = []
    spans = windows(centres, width) if around_hz is not None else None
    for k, f0 in enumerate(centres):
        low, high = spans[k] if spans is not None else ((1 - width) * f0, (1 + width) * f0)
        f = np.linspace(low, high, 2001)
        magnitude = np.abs(fit.frequency_response(f)[0, input_index])
        top = int(np.argmax(magnitude))
        peaks.append(20 * math.log10(float(magnitude[top]) / static))
        # The peak is read from the fit; its noise is that of the measured lines next to it.
        near = np.argsort(np.abs(f_in - f[top]))[:2]
        rel = math.hypot(float(np.mean(relative_noise[near])), static_rel)
        stds.append(20 / math.log(10) * rel)
    damping = fit.damping_ratio if around_hz is None else np.full(len(centres), np.nan)
    return MeasuredPeaks(
        natural_frequency_hz=frequencies,
        damping_ratio=damping,
        peak_db=np.asarray(peaks),
        fit=fit,
        peak_std_db=np.asarray(stds),
        static=static,
        static_std=static * static_rel,
    )


@dataclass(frozen=True)
class RetuneCheck:
    """Outcome of the verifying sweep of a retune."""

    ok: bool
    reason: str  # why not, or a summary of what changed
    change_db: Array  # peak after minus before, per mode
    change_std_db: Array  # its standard uncertainty
    mode1_shift: float  # relative change of mode 1's frequency
    static_ratio: float  # static gain after over before
    level_db: float = math.nan  # no unsuppressed mode may end above this (dB above static)
    worst_mode: int = 0  # the largest peak above mode 1 after retuning: its mode number
    worst_peak_db: float = math.nan  # and its height above static


def check_retune(
    before: MeasuredPeaks,
    after: MeasuredPeaks,
    suppress: Sequence[int],
    *,
    max_mode1_shift: float = 0.005,
    min_static_ratio: float = 0.25,
    min_drop_sigmas: float = 3.0,
    level_db: float = math.inf,
    predicted_db: Array | None = None,
    max_prediction_error_db: float = 1.5,
) -> RetuneCheck:
    """Did the new drive do what it was for? Every suppressed mode's peak must fall by more
    than ``min_drop_sigmas`` of its uncertainty, every other mode but mode 1 must end at or
    below ``level_db`` (dB above static; the peaks are those of every band mode, mode 1
    first), mode 1 must move less than ``max_mode1_shift`` (relative) and the static gain
    keep ``min_static_ratio`` of before. With ``predicted_db`` (the peaks the per-section
    measurement predicts for the new drive) every mode within 10 dB of the level (or of
    mode 1) must be measured within ``max_prediction_error_db`` of its prediction, and no
    suppressed mode that much above it: a bench that changed between the sweeps, or a fit
    that is wrong, fails here."""
    change = after.peak_db - before.peak_db
    change_std = np.hypot(after.peak_std_db, before.peak_std_db)
    shift = float(after.natural_frequency_hz[0] / before.natural_frequency_hz[0] - 1)
    ratio = after.static / before.static
    problems = []
    for mode in suppress:
        k = mode - 1
        sigma = float(change_std[k]) if np.isfinite(change_std[k]) else 0.0
        if not change[k] < -min_drop_sigmas * sigma:
            problems.append(
                f"mode {mode} peak went {before.peak_db[k]:.1f} -> {after.peak_db[k]:.1f} dB "
                f"({change[k]:+.1f} +- {sigma:.2f} dB), not down"
            )
    others = [k for k in range(1, len(after.peak_db)) if k + 1 not in suppress]
    for k in others:
        if after.peak_db[k] > level_db:
            problems.append(
                f"mode {k + 1} ({after.natural_frequency_hz[k] / 1e3:.1f} kHz) ends at "
                f"{after.peak_db[k]:+.1f} dB, above {level_db:+.1f} dB (the suppressed peak "
                "with uniform drive less retune.margin_db): the problem would only move"
            )
    if predicted_db is not None:
        for k, (want, got) in enumerate(zip(predicted_db, after.peak_db, strict=True)):
            if k + 1 in suppress:  # a suppressed mode measured higher than predicted
                wrong = got - want > max_prediction_error_db
            else:  # a mode near the level (or mode 1) measured off its prediction
                near = max(want, got) > min(level_db, after.peak_db[0]) - 10.0
                wrong = near and abs(got - want) > max_prediction_error_db
            if wrong:
                problems.append(
                    f"mode {k + 1} ({after.natural_frequency_hz[k] / 1e3:.1f} kHz) measured "
                    f"{got:+.1f} dB where the per-section sweep predicts {want:+.1f} dB: the "
                    "bench changed between the sweeps or the fit is wrong"
                )
    worst = max(range(1, len(after.peak_db)), key=lambda k: after.peak_db[k], default=0)
    if abs(shift) > max_mode1_shift:
        problems.append(f"mode 1 moved {shift:+.3%} (allowed +-{max_mode1_shift:.3%})")
    if ratio < min_static_ratio:
        problems.append(
            f"static gain fell to {ratio:.3f} of before (allowed down to {min_static_ratio:g})"
        )
    summary = ", ".join(
        f"mode {m} {before.peak_db[m - 1]:.1f} -> {after.peak_db[m - 1]:.1f} dB "
        f"({change[m - 1]:+.1f} +- {change_std[m - 1]:.2f} dB)"
        for m in suppress
    )
    if worst:
        summary += (
            f", largest other peak mode {worst + 1} ({after.natural_frequency_hz[worst] / 1e3:.1f}"
            f" kHz) {after.peak_db[worst]:+.1f} dB"
        )
    if predicted_db is not None:
        near = np.maximum(predicted_db, after.peak_db) > min(level_db, after.peak_db[0]) - 10.0
        error = float(np.max(np.abs(after.peak_db - predicted_db)[near], initial=0.0))
        summary += f", peaks within {error:.2f} dB of the per-section prediction"
    summary += f", static gain x{ratio:.3f}"
    return RetuneCheck(
        ok=not problems,
        reason="; ".join(problems) if problems else summary,
        change_db=change,
        change_std_db=change_std,
        mode1_shift=shift,
        static_ratio=ratio,
        level_db=level_db,
        worst_mode=worst + 1 if worst else 0,
        worst_peak_db=float(after.peak_db[worst]) if worst else math.nan,
    )


def gains_from_measurement(
    response: FrequencyResponse,
    suppress: Sequence[int] = (2,),
    *,
    positive: bool = True,
    solver: str | None = None,
) -> GainResult:
    """Gains that keep mode 1 and suppress ``suppress`` (1-based), from per-input data."""
    if not suppress or min(suppress) < 2:
        message = f"suppress must name modes >= 2, got {list(suppress)}"
        raise TuningError(message)
    count = max(suppress)
    fit = modal_fit(response, count)
    case = TuningCase("measured", (1,), tuple(suppress), positive)
    return solve(
        paper_problem(fit.frequency_response, fit.natural_frequency_hz, case), solver=solver
    )


@dataclass(frozen=True)
class RobustSettings:
    """What the robust objective asks: the response within ``width`` (relative) of each
    suppressed mode ``depth_db`` below its peak with uniform drive, no gain below
    ``-negative`` times the largest (30/130: an amplifier of -30..130 V keeps its whole span
    for a channel driven that far negative)."""

    width: float = 0.01
    depth_db: float = 30.0
    negative: float = 30.0 / 130.0

    def __post_init__(self) -> None:
        if not 0.0 < self.width <= 0.05:
            message = f"robust width must be in (0, 0.05], got {self.width!r}"
            raise TuningError(message)
        if not ROBUST_FLOOR_DB <= self.depth_db <= 60.0:
            message = (
                f"robust depth must be in [{ROBUST_FLOOR_DB:g}, 60] dB, got {self.depth_db!r}"
            )
            raise TuningError(message)
        if not 0.0 <= self.negative <= 1.0:
            message = f"robust negative gain limit must be in [0, 1], got {self.negative!r}"
            raise TuningError(message)


@dataclass(frozen=True)
class RetuneOutcome:
    """What :func:`run_retune` measured and did."""

    gains: Array  # applied, largest magnitude 1
    before: MeasuredPeaks  # every band mode, mode 1 first
    after: MeasuredPeaks
    check: RetuneCheck
    sweep_before: int
    sweep_after: int
    objective: str = "paper"
    reference_db: float = math.nan  # the suppressed modes' peak with uniform drive
    tradeoff: tuple[tuple[float, float | None], ...] = ()  # (margin dB, static ratio)
    drift_shifts: Array = field(default_factory=lambda: np.asarray(DRIFT_SHIFTS))
    drift_db: Array = field(default_factory=lambda: np.zeros(0))  # suppression kept, dB
    robust: RobustSettings | None = None  # with the depth reached, for the robust objective
    drift_damping: Array = field(default_factory=lambda: np.asarray(DRIFT_DAMPING))
    drift_damping_db: Array = field(default_factory=lambda: np.zeros(0))  # suppression kept


def run_retune(
    sweep: Callable[[bool], tuple[int, FrequencyResponse]],
    apply: Callable[[Array], None],
    suppress: Sequence[int] = (2,),
    *,
    positive: bool = True,
    objective: str = "stroke",
    margin_db: float = 1.0,
    max_mode1_shift: float = 0.005,
    min_static_ratio: float = 0.25,
    robust: RobustSettings | None = None,
    report: Callable[[str, dict[str, float]], None] | None = None,
) -> RetuneOutcome:
    """The retune sequence: sweep the current drive, sweep each section, optimise, apply,
    sweep the new drive and check every mode of the band (:func:`check_retune`).

    ``sweep(per_section)`` runs a sweep and returns (sweep id, response); ``apply(gains)``
    puts gains in force. Errors propagate; undoing ``apply`` when the check fails is the
    caller's (it knows what was in force). ``robust`` sets the robust objective's width,
    depth and negative gain limit (with ``positive`` none may be negative). ``report(stage,
    figures)`` hears of each stage as it starts (``optimise``, ``apply``, ``check``) with
    what is known by then (``modes``, ``peak_before_db``, ``peak_after_db``).
    """

    def tell(stage: str, **figures: float) -> None:
        if report is not None:
            report(stage, figures)

    robust = robust or RobustSettings()
    if objective not in OBJECTIVES:
        message = f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}"
        raise TuningError(message)
    if not math.isfinite(margin_db):
        message = f"margin_db must be finite, got {margin_db!r}"
        raise TuningError(message)
    if not suppress or min(suppress) < 2:
        message = f"suppress must name modes >= 2, got {list(suppress)}"
        raise TuningError(message)
    before_id, before = sweep(False)
    _, sections = sweep(True)
    fit = modal_fit(sections, max(suppress))
    low_hz = float(sections.frequency_hz.min())
    band = fit.all_modes or fit.modes
    band_hz = np.asarray([m.natural_frequency_hz for m in band])
    suppressed_hz = [fit.modes[k - 1].natural_frequency_hz for k in suppress]
    reference = uniform_reference_db(fit, suppress, low_hz)
    tell("optimise", modes=float(len(band_hz)))
    depths: tuple[float, ...] = SUPPRESSION_DEPTHS_DB
    if objective == "stroke":
        gains, depth = _stroke(
            fit, suppress, low_hz, margin_db + DESIGN_ALLOWANCE_DB, reference, positive
        )
        depths = (depth,)  # the trade-off at the depth the gains reach
    elif objective == "robust":
        robust = dataclasses.replace(robust, negative=0.0 if positive else robust.negative)
        gains, depth = _robust(fit, suppress, low_hz, margin_db + DESIGN_ALLOWANCE_DB, robust)
        robust = dataclasses.replace(robust, depth_db=depth)
        depths = (depth,)
    else:
        case = TuningCase("measured", (1,), tuple(suppress), positive)
        result = solve(paper_problem(fit.frequency_response, fit.natural_frequency_hz, case))
        gains = result.section_gains / np.abs(result.section_gains).max()
    table = tuple(
        tradeoff(
            fit,
            suppress,
            low_hz,
            TRADEOFF_MARGINS_DB,
            positive=positive,
            depths_db=depths,
            robust=(robust.width, robust.negative) if objective == "robust" else None,
        )
    )
    drift = drift_db(fit, gains, suppress[0], low_hz, DRIFT_SHIFTS)
    damping_drift = np.asarray(
        [
            float(drift_db(fit, gains, suppress[0], low_hz, (0.0,), damping=factor)[0])
            for factor in DRIFT_DAMPING
        ]
    )
    # Every band mode of the per-section fit; the drive's peaks are read around them.
    peaks_before = measured_peaks(before, len(band_hz), around_hz=band_hz)
    first = _band_number(band_hz, suppressed_hz[0]) - 1
    tell("apply", modes=float(len(band_hz)), peak_before_db=float(peaks_before.peak_db[first]))
    apply(gains)
    after_id, after = sweep(False)
    peaks_after = measured_peaks(after, len(band_hz), around_hz=band_hz)
    tell(
        "check",
        modes=float(len(band_hz)),
        peak_before_db=float(peaks_before.peak_db[first]),
        peak_after_db=float(peaks_after.peak_db[first]),
    )
    check = check_retune(
        peaks_before,
        peaks_after,
        [_band_number(band_hz, f) for f in suppressed_hz],
        max_mode1_shift=max_mode1_shift,
        min_static_ratio=min_static_ratio,
        level_db=reference - margin_db,
        predicted_db=peaks_db(fit, gains, low_hz),
    )
    return RetuneOutcome(
        gains,
        peaks_before,
        peaks_after,
        check,
        before_id,
        after_id,
        objective=objective,
        reference_db=reference,
        tradeoff=table,
        drift_shifts=np.asarray(DRIFT_SHIFTS),
        drift_db=drift,
        robust=robust if objective == "robust" else None,
        drift_damping=np.asarray(DRIFT_DAMPING),
        drift_damping_db=damping_drift,
    )


def uniform_reference_db(fit: ModalFit, suppress: Sequence[int], low_hz: float) -> float:
    """The highest peak (dB above static) of the suppressed modes with uniform drive."""
    band_hz = np.asarray([m.natural_frequency_hz for m in fit.all_modes or fit.modes])
    uniform = peaks_db(fit, np.ones(fit.residues.shape[0]), low_hz)
    return max(
        float(uniform[np.argmin(np.abs(band_hz - fit.modes[k - 1].natural_frequency_hz))])
        for k in suppress
    )


@dataclass(frozen=True)
class StrokeFromMeasurement:
    """Stroke gains of a per-section measurement and the static gains they keep."""

    gains: Array  # largest 1
    depth_db: float  # modal force reduction reached
    static_uniform_m_per_v: float
    static_m_per_v: float  # per volt on the most driven channel
    tradeoff: tuple[tuple[float, float | None], ...]


def stroke_from_measurement(
    response: FrequencyResponse,
    suppress: Sequence[int] = (2,),
    *,
    margin_db: float = 1.0,
    positive: bool = True,
) -> StrokeFromMeasurement:
    """The gains the retune's stroke objective would choose from a per-section measurement,
    the static gain of uniform drive and of those gains, and the trade-off table."""
    fit = modal_fit(response, max(suppress))
    low_hz = float(response.frequency_hz.min())
    reference = uniform_reference_db(fit, suppress, low_hz)
    gains, depth = _stroke(
        fit, suppress, low_hz, margin_db + DESIGN_ALLOWANCE_DB, reference, positive
    )
    static = np.real(fit.frequency_response([low_hz])[0, :, 0])
    table = tradeoff(
        fit, suppress, low_hz, TRADEOFF_MARGINS_DB, positive=positive, depths_db=(depth,)
    )
    return StrokeFromMeasurement(
        gains=gains,
        depth_db=depth,
        static_uniform_m_per_v=float(static.sum()),
        static_m_per_v=float(static @ gains / np.abs(gains).max()),
        tradeoff=tuple(table),
    )


def _stroke(
    fit: ModalFit,
    suppress: Sequence[int],
    low_hz: float,
    margin_db: float,
    reference_db: float,
    positive: bool,
) -> tuple[Array, float]:
    """Stroke gains (and the depth they reach) that cut the suppressed modal force by 40 dB,
    or by 30 or 20 dB where fewer channels (sections tied into groups) cannot reach that;
    the last refusal if none."""
    refusal: TuningError | None = None
    for depth in SUPPRESSION_DEPTHS_DB:
        try:
            found = stroke_gains(
                fit,
                suppress,
                low_hz,
                margin_db=margin_db,
                reference_db=reference_db,
                positive=positive,
                depth_db=depth,
            )
        except TuningError as exc:
            refusal = exc
            continue
        return found.gains, depth
    assert refusal is not None
    message = (
        f"{refusal} (retune.margin_db plus the {DESIGN_ALLOWANCE_DB:g} dB design allowance; a "
        "lower or negative margin lets the other modes end higher)"
    )
    raise TuningError(message) from refusal


def _robust(
    fit: ModalFit,
    suppress: Sequence[int],
    low_hz: float,
    margin_db: float,
    settings: RobustSettings,
) -> tuple[Array, float]:
    """Robust gains at ``settings.depth_db``, or 1 dB less at a time down to
    :data:`ROBUST_FLOOR_DB`, with the depth reached; the first refusal if none."""
    first: TuningError | None = None
    depth = settings.depth_db
    while depth >= ROBUST_FLOOR_DB - 1e-9:
        try:
            found = robust_gains(
                fit,
                suppress,
                low_hz,
                width=settings.width,
                depth_db=depth,
                margin_db=margin_db,
                negative=settings.negative,
            )
        except TuningError as exc:
            first = first or exc
            depth -= 1.0
            continue
        return found.gains, depth
    assert first is not None
    message = f"{first} (tried down to {ROBUST_FLOOR_DB:g} dB)"
    raise TuningError(message) from first


def _band_number(band_hz: Array, frequency_hz: float) -> int:
    """1-based number of the band mode at ``frequency_hz``."""
    return int(np.argmin(np.abs(band_hz - frequency_hz))) + 1

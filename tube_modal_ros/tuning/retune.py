"""Gains and mode peaks from measured frequency responses (what ``retune`` does).

A measured response is sparse (a multisine knows each input at its own lines), so both the
peaks and the gains are taken from a modal fit with common poles (:func:`modal_fit`): the
fit is evaluated finely around each mode for its peak, and at the fitted natural
frequencies for the gain problem.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array
from ..errors import TuningError
from ..identification.fit import ModalFit, modal_fit
from ..identification.frf import FrequencyResponse
from .gains import GainResult, TuningCase, paper_problem, solve

__all__ = [
    "MeasuredPeaks",
    "RetuneCheck",
    "RetuneOutcome",
    "check_retune",
    "gains_from_measurement",
    "measured_peaks",
    "run_retune",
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
    for f0 in centres:
        f = np.linspace((1 - width) * f0, (1 + width) * f0, 2001)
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


def check_retune(
    before: MeasuredPeaks,
    after: MeasuredPeaks,
    suppress: Sequence[int],
    *,
    max_mode1_shift: float = 0.005,
    min_static_ratio: float = 0.25,
    min_drop_sigmas: float = 3.0,
) -> RetuneCheck:
    """Did the new drive do what it was for? Every suppressed mode's peak must fall by more
    than ``min_drop_sigmas`` of its uncertainty, mode 1 must move less than
    ``max_mode1_shift`` (relative) and the static gain keep ``min_static_ratio`` of before."""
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
    summary += f", mode 1 moved {shift:+.3%}, static gain x{ratio:.3f}"
    return RetuneCheck(
        ok=not problems,
        reason="; ".join(problems) if problems else summary,
        change_db=change,
        change_std_db=change_std,
        mode1_shift=shift,
        static_ratio=ratio,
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
class RetuneOutcome:
    """What :func:`run_retune` measured and did."""

    gains: Array  # applied, largest magnitude 1
    before: MeasuredPeaks
    after: MeasuredPeaks
    check: RetuneCheck
    sweep_before: int
    sweep_after: int


def run_retune(
    sweep: Callable[[bool], tuple[int, FrequencyResponse]],
    apply: Callable[[Array], None],
    suppress: Sequence[int] = (2,),
    *,
    positive: bool = True,
    max_mode1_shift: float = 0.005,
    min_static_ratio: float = 0.25,
) -> RetuneOutcome:
    """The retune sequence: sweep the current drive, sweep each section, optimise, apply,
    sweep the new drive and check it (:func:`check_retune`).

    ``sweep(per_section)`` runs a sweep and returns (sweep id, response); ``apply(gains)``
    puts gains in force. Errors propagate; undoing ``apply`` when the check fails is the
    caller's (it knows what was in force).
    """
    modes = max(suppress)
    before_id, before = sweep(False)
    _, sections = sweep(True)
    result = gains_from_measurement(sections, suppress, positive=positive)
    # Modes from the per-section fit; the drive's peaks are read around them.
    modes_hz = result.frequency_hz
    peaks_before = measured_peaks(before, modes, around_hz=modes_hz)
    # Keep the command range: scale so that the largest gain is 1.
    gains = result.section_gains / np.abs(result.section_gains).max()
    apply(gains)
    after_id, after = sweep(False)
    peaks_after = measured_peaks(after, modes, around_hz=modes_hz)
    check = check_retune(
        peaks_before,
        peaks_after,
        suppress,
        max_mode1_shift=max_mode1_shift,
        min_static_ratio=min_static_ratio,
    )
    return RetuneOutcome(gains, peaks_before, peaks_after, check, before_id, after_id)

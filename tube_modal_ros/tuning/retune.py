"""Gains and mode peaks from measured frequency responses (what ``retune`` does).

A measured response is sparse (a multisine knows each input at its own lines), so both the
peaks and the gains are taken from a modal fit with common poles (:func:`modal_fit`): the
fit is evaluated finely around each mode for its peak, and at the fitted natural
frequencies for the gain problem.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import TuningError
from ..identification.fit import ModalFit, modal_fit
from ..identification.frf import FrequencyResponse
from .gains import GainResult, TuningCase, paper_problem, solve

__all__ = ["MeasuredPeaks", "gains_from_measurement", "measured_peaks"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MeasuredPeaks:
    """Modes and their peaks above static of one measured drive."""

    natural_frequency_hz: Array
    damping_ratio: Array
    peak_db: Array
    fit: ModalFit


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
    f_low = float(response.frequency_hz[response.excited[0, input_index]].min())
    static = abs(complex(fit.frequency_response([f_low])[0, input_index, 0]))
    centres = fit.natural_frequency_hz if around_hz is None else np.asarray(around_hz)
    frequencies = fit.natural_frequency_hz
    if around_hz is not None:
        poles = np.abs(fit.poles_rad_s) / (2 * math.pi)
        frequencies = np.asarray([poles[np.argmin(np.abs(poles - c))] for c in centres])
    peaks = []
    for f0 in centres:
        f = np.linspace((1 - width) * f0, (1 + width) * f0, 2001)
        largest = float(np.abs(fit.frequency_response(f)[0, input_index]).max())
        peaks.append(20 * math.log10(largest / static))
    return MeasuredPeaks(frequencies, fit.damping_ratio, np.asarray(peaks), fit)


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

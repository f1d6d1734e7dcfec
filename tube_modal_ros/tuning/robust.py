"""Beyond the paper: robust gains over load cases, gains from measured FRFs, in-situ tuning.

- :func:`robust_problem` stacks the gain problems of several load cases (each with its own
  natural frequencies and targets) into one least-squares problem, so that one gain set
  serves all of them (modal actuation is sensitive to load changes, paper section 4).
- :func:`measured_response` turns a modal fit of a measured FRF into a response function,
  so gains can be computed from measurements that include the amplifier channels' phase
  mismatch (paper section 6.2).
- :func:`two_group_search` automates the paper's in-situ two-group tuning: keep group 1 at
  1 and search the level of group 2 that minimises the mode-2 peak of a measured or
  simulated response.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from ..arrays import Array
from ..errors import TuningError
from ..identification.fit import ModalFit
from .gains import GainProblem, Response, TuningCase, paper_problem

__all__ = ["TwoGroupResult", "measured_response", "robust_problem", "two_group_search"]


def robust_problem(
    cases: Sequence[tuple[Response, Sequence[float]]], case: TuningCase
) -> GainProblem:
    """One problem for several load cases: rows of every case stacked, each case weighted by
    the uniform-drive response at its kept mode so that no case dominates by scale."""
    if not cases:
        message = "robust_problem needs at least one load case"
        raise TuningError(message)
    parts = [paper_problem(response, frequencies, case) for response, frequencies in cases]
    rows, targets, freqs = [], [], []
    for part in parts:
        weight = 1.0 / float(np.abs(part.target).max() or 1.0)
        rows.append(np.asarray(part.h) * weight)
        targets.append(np.asarray(part.target) * weight)
        freqs.append(part.frequency_hz)
    first = parts[0]
    return GainProblem(
        h=np.vstack(rows),
        target=np.concatenate(targets),
        frequency_hz=np.concatenate(freqs),
        lower=first.lower,
        upper=first.upper,
        groups=first.groups,
        uniform=first.uniform,
    )


def measured_response(fit: ModalFit) -> Response:
    """Response function from a modal fit of measured data (valid inside the fitted band)."""
    return fit.frequency_response


@dataclass(frozen=True)
class TwoGroupResult:
    """Outcome of :func:`two_group_search`."""

    level: float
    peak_db: float
    uniform_peak_db: float
    levels: Array
    peaks_db: Array


def two_group_search(
    peak_of: Callable[[float], float],
    *,
    low: float = 0.0,
    high: float = 1.5,
    tolerance: float = 1e-4,
    scan: int = 31,
) -> TwoGroupResult:
    """Level of group 2 (group 1 at 1) minimising ``peak_of(level)``, the mode-2 peak above
    static in dB of a measured or simulated response.

    A coarse scan brackets the minimum (the peak falls as the anti-resonance reaches the
    mode, then rises again, as the paper reports); a bounded scalar search refines it.
    """
    if not low < high:
        message = f"search range [{low}, {high}] is empty"
        raise TuningError(message)
    levels = np.linspace(low, high, scan)
    peaks = np.asarray([peak_of(float(level)) for level in levels])
    if not np.all(np.isfinite(peaks)):
        message = "the peak function returned non-finite values"
        raise TuningError(message)
    k = int(np.argmin(peaks))
    left, right = levels[max(k - 1, 0)], levels[min(k + 1, scan - 1)]
    best = scipy.optimize.minimize_scalar(
        peak_of, bounds=(left, right), method="bounded", options={"xatol": tolerance}
    )
    level = float(best.x) if best.fun <= peaks[k] else float(levels[k])
    return TwoGroupResult(
        level=level,
        peak_db=float(min(best.fun, peaks[k])),
        uniform_peak_db=float(peak_of(1.0)),
        levels=levels,
        peaks_db=peaks,
    )


def mode_peak_db(
    h: NDArray[np.complex128],
    frequency_hz: Array,
    static: float,
    around_hz: float,
    width: float = 0.15,
) -> float:
    """Largest |h| within +-``width`` of ``around_hz`` over |static|, in dB."""
    band = np.abs(frequency_hz / around_hz - 1) <= width
    if not band.any():
        message = f"no frequency within {width:.0%} of {around_hz} Hz"
        raise TuningError(message)
    return 20 * math.log10(float(np.abs(h[band]).max()) / abs(static))

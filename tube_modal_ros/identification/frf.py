"""Frequency-response estimation: per-line multisine, Welch H1/H2, chirps, stepped sines.

One layout for every estimate: ``h[output, input, frequency]`` with frequencies in Hz.
For an interleaved multisine each input is known only at its own lines; the other entries
of ``h`` are NaN and their coherence 0 (:attr:`FrequencyResponse.excited` tells which).

Per-line estimator (periodic excitation, P periods after the transient ones):
``H(l) = mean_p Y_p(l) / U(l)``, its standard deviation ``std_p Y_p(l) / sqrt(P) / |U(l)|``
and the coherence ``|mean Y|^2 / mean |Y_p|^2`` (what a Welch estimate with a rectangular
window of one period gives). Free detection lines show noise plus nonlinear distortion;
their level against the noise of the excited lines is reported.

Welch estimators follow scipy.signal (``csd``): ``H1 = S_yu S_uu^-1`` (several inputs at
once), ``H2 = S_yy / S_uy`` (one input), multiple coherence
``S_yu S_uu^-1 S_uy / S_yy``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from ..arrays import Array, Complex
from ..errors import IdentificationError
from .excitation import Excitation

__all__ = [
    "FrequencyResponse",
    "chirp_response",
    "per_line",
    "stepped_sine_response",
    "welch_h1",
    "welch_h2",
]


@dataclass(frozen=True)
class FrequencyResponse:
    """An estimated (or computed) frequency response.

    Attributes
    ----------
    frequency_hz
        Lines, strictly increasing, (F,).
    h
        Response, (outputs, inputs, F); NaN where an input was not excited.
    coherence
        Magnitude-squared coherence in [0, 1], same shape; 0 where not excited.
    inputs, outputs
        Labels.
    unit
        Unit of ``h``.
    noise
        Standard deviation of each estimate (same unit and shape), if known.
    distortion_to_noise_db
        Level at the detection lines over the noise level, if measured.
    odd_distortion_db, even_distortion_db
        For an odd multisine: the level at the free odd lines (odd nonlinear distortion)
        and at the even lines (even distortion), each over the noise level at those lines
        (about 0 dB for a linear plant).
    """

    frequency_hz: Array
    h: Complex
    coherence: Array
    inputs: tuple[str, ...]
    outputs: tuple[str, ...] = ("tip_displacement",)
    unit: str = "m/V"
    noise: Array | None = None
    distortion_to_noise_db: float | None = None
    odd_distortion_db: float | None = None
    even_distortion_db: float | None = None

    def __post_init__(self) -> None:
        f = np.asarray(self.frequency_hz)
        shape = (len(self.outputs), len(self.inputs), len(f))
        if np.shape(self.h) != shape or np.shape(self.coherence) != shape:
            message = f"h and coherence must have shape {shape}, got {np.shape(self.h)}"
            raise IdentificationError(message)
        if len(f) > 1 and np.any(np.diff(f) <= 0):
            message = "frequency_hz must be strictly increasing"
            raise IdentificationError(message)

    @property
    def excited(self) -> NDArray[np.bool_]:
        """Where ``h`` holds an estimate."""
        return np.isfinite(self.h)

    def for_input(self, index: int, output: int = 0) -> tuple[Array, Complex, Array]:
        """(frequency, h, coherence) of one input at its excited lines."""
        mask = self.excited[output, index]
        return (
            self.frequency_hz[mask],
            self.h[output, index, mask],
            self.coherence[output, index, mask],
        )

    def combined(self, gains: ArrayLike, output: int = 0) -> tuple[Array, Complex]:
        """Response of all inputs driven with ``gains`` at the lines where all are known."""
        g = np.asarray(gains, dtype=float)
        mask = self.excited[output].all(axis=0)
        return self.frequency_hz[mask], g @ self.h[output][:, mask]


def _as_rows(signal: ArrayLike, name: str) -> Array:
    x = np.asarray(signal, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2:
        message = f"{name} must be (channels, samples), got shape {x.shape}"
        raise IdentificationError(message)
    if not np.all(np.isfinite(x)):
        message = f"{name} holds NaN or Inf"
        raise IdentificationError(message)
    return x


def _names(given: Sequence[str] | None, count: int, stem: str) -> tuple[str, ...]:
    if given is None:
        return tuple(f"{stem}_{k}" for k in range(1, count + 1))
    if len(given) != count:
        message = f"{count} {stem} names needed, got {len(given)}"
        raise IdentificationError(message)
    return tuple(given)


def per_line(
    excitation: Excitation,
    output: ArrayLike,
    *,
    drive: ArrayLike | None = None,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    unit: str = "m/V",
) -> FrequencyResponse:
    """Per-line estimate from a periodic multisine, odd or not (transient periods discarded).

    Parameters
    ----------
    excitation
        The multisine that was played.
    output
        Measured output(s), (outputs, samples) or (samples,), covering the whole experiment.
    drive
        The drive actually applied, (channels, samples); default the excitation itself.
    """
    if excitation.slots or excitation.steps:
        message = f"per_line needs a periodic multisine, got a {excitation.kind}"
        raise IdentificationError(message)
    y = _as_rows(output, "output")
    n, total = excitation.period_samples, excitation.total_samples
    if y.shape[1] != total:
        message = f"output has {y.shape[1]} samples, the excitation {total}"
        raise IdentificationError(message)
    u = excitation.period if drive is None else _as_rows(drive, "drive")
    if drive is not None and u.shape != (excitation.channels, total):
        message = f"drive must be ({excitation.channels}, {total}), got {u.shape}"
        raise IdentificationError(message)
    skip = excitation.transient_periods * n
    used = excitation.repeats - excitation.transient_periods
    y_periods = np.fft.rfft(y[:, skip:].reshape(y.shape[0], used, n), axis=2)
    if drive is None:
        u_mean = np.fft.rfft(u, axis=1)
    else:
        u_mean = np.fft.rfft(u[:, skip:].reshape(u.shape[0], used, n), axis=2).mean(axis=1)
    y_mean = y_periods.mean(axis=1)  # (outputs, bins)
    power = (np.abs(y_periods) ** 2).mean(axis=1)
    spread = y_periods.std(axis=1, ddof=1) if used > 1 else np.full(y_mean.shape, np.nan)
    lines = np.unique(np.concatenate(excitation.lines))
    shape = (y.shape[0], excitation.channels, len(lines))
    h = np.full(shape, np.nan + 0j)
    coherence = np.zeros(shape)
    noise = np.full(shape, np.nan)
    for j, own in enumerate(excitation.lines):
        where = np.searchsorted(lines, own)
        h[:, j, where] = y_mean[:, own] / u_mean[j, own]
        coherence[:, j, where] = np.abs(y_mean[:, own]) ** 2 / power[:, own]
        noise[:, j, where] = spread[:, own] / math.sqrt(used) / np.abs(u_mean[j, own])
    levels: dict[str, float | None] = {"all": None, "odd": None, "even": None}
    detection = excitation.detection
    if detection.size and used > 1:
        excited_noise = float(np.mean(spread[:, lines] ** 2 / used))
        detected = float(np.mean(np.abs(y_mean[:, detection]) ** 2))
        if excited_noise > 0:
            levels["all"] = 10 * math.log10(detected / excited_noise)
        if np.all(lines % 2 == 1):  # an odd multisine: odd and even distortion apart
            for name, parity in (("odd", 1), ("even", 0)):
                levels[name] = _over_noise(
                    y_mean, spread, used, detection[detection % 2 == parity]
                )
    return FrequencyResponse(
        frequency_hz=np.asarray(lines * excitation.resolution_hz, dtype=float),
        h=h,
        coherence=np.clip(coherence, 0.0, 1.0),
        inputs=_names(inputs, excitation.channels, "input"),
        outputs=_names(outputs, y.shape[0], "output"),
        unit=unit,
        noise=noise,
        distortion_to_noise_db=levels["all"],
        odd_distortion_db=levels["odd"],
        even_distortion_db=levels["even"],
    )


def _over_noise(
    y_mean: Complex, spread: Array, used: int, bins: NDArray[np.int64]
) -> float | None:
    """Power of the period mean at ``bins`` over the noise power of that mean estimated at
    the same bins from the spread between periods, in dB: about 0 where only noise is,
    the distortion-to-noise ratio where a periodic nonlinear response adds to it."""
    if not bins.size:
        return None
    noise = float(np.mean(spread[:, bins] ** 2 / used))
    if not noise > 0:
        return None
    return 10 * math.log10(float(np.mean(np.abs(y_mean[:, bins]) ** 2)) / noise)


def _segments(x: Array, window: Array, step: int) -> Complex:
    """Windowed segment spectra of every row, (rows, segments, bins)."""
    frames = np.lib.stride_tricks.sliding_window_view(x, window.size, axis=1)[:, ::step]
    return np.fft.rfft(frames * window, axis=2)


def _spectra(
    x: Array, y: Array, sample_rate_hz: float, window: str, nperseg: int, noverlap: int | None
) -> tuple[Array, Complex, Complex, Array]:
    """Welch auto- and cross-spectra (scipy.signal.csd scaling, density, one-sided)."""
    taper = np.asarray(scipy.signal.get_window(window, nperseg), dtype=float)
    overlap = nperseg // 2 if noverlap is None else noverlap
    step = nperseg - overlap
    u_seg = _segments(x, taper, step)
    y_seg = _segments(y, taper, step)
    count = u_seg.shape[1]
    scale = 1.0 / (sample_rate_hz * np.sum(taper**2) * count)
    suu = np.einsum("asf,bsf->fab", u_seg, np.conj(u_seg)) * scale
    syu = np.einsum("osf,isf->foi", y_seg, np.conj(u_seg)) * scale
    syy = np.einsum("osf,osf->fo", y_seg, np.conj(y_seg)).real * scale
    one_sided = np.full(nperseg // 2 + 1, 2.0)
    one_sided[0] = 1.0
    if nperseg % 2 == 0:
        one_sided[-1] = 1.0
    f = np.asarray(np.fft.rfftfreq(nperseg, 1.0 / sample_rate_hz), dtype=float)
    return (
        f,
        suu * one_sided[:, None, None],
        syu * one_sided[:, None, None],
        syy * one_sided[:, None],
    )


def _welch(
    inputs: ArrayLike,
    outputs: ArrayLike,
    sample_rate_hz: float,
    nperseg: int,
    noverlap: int | None,
    window: str,
    band_hz: tuple[float, float] | None,
) -> tuple[Array, Array, Array, Complex, Complex, Array]:
    """Checked signals and their spectra inside the band: x, y, f, S_uu, S_yu, S_yy."""
    x, y = _as_rows(inputs, "inputs"), _as_rows(outputs, "outputs")
    if x.shape[1] != y.shape[1]:
        message = f"inputs have {x.shape[1]} samples, outputs {y.shape[1]}"
        raise IdentificationError(message)
    if not 8 <= nperseg <= x.shape[1]:
        message = f"nperseg must be in [8, {x.shape[1]}], got {nperseg}"
        raise IdentificationError(message)
    f, suu, syu, syy = _spectra(x, y, sample_rate_hz, window, nperseg, noverlap)
    keep = np.ones(len(f), dtype=bool)
    if band_hz is not None:
        keep &= (f >= band_hz[0]) & (f <= band_hz[1])
    keep &= np.abs(np.linalg.det(suu)) > 0
    if not keep.any():
        message = "the inputs carry no power in the requested band"
        raise IdentificationError(message)
    return x, y, f[keep], suu[keep], syu[keep], syy[keep]


def welch_h1(
    inputs: ArrayLike,
    outputs: ArrayLike,
    sample_rate_hz: float,
    *,
    nperseg: int = 4096,
    noverlap: int | None = None,
    window: str = "hann",
    band_hz: tuple[float, float] | None = None,
    input_names: Sequence[str] | None = None,
    output_names: Sequence[str] | None = None,
    unit: str = "m/V",
) -> FrequencyResponse:
    """H1 = S_yu S_uu^-1 with Welch averaging, and the multiple coherence."""
    x, y, f, suu, syu, syy = _welch(
        inputs, outputs, sample_rate_hz, nperseg, noverlap, window, band_hz
    )
    h = np.linalg.solve(suu.transpose(0, 2, 1), syu.transpose(0, 2, 1)).transpose(0, 2, 1)
    explained = np.real(np.einsum("foi,fio->fo", h, np.conj(syu).transpose(0, 2, 1)))
    multiple = np.clip(explained / syy, 0.0, 1.0)  # (F, outputs)
    coherence = np.repeat(multiple.T[:, None, :], x.shape[0], axis=1)
    return FrequencyResponse(
        frequency_hz=f,
        h=np.asarray(h.transpose(1, 2, 0), dtype=complex),
        coherence=coherence,
        inputs=_names(input_names, x.shape[0], "input"),
        outputs=_names(output_names, y.shape[0], "output"),
        unit=unit,
    )


def welch_h2(
    inputs: ArrayLike,
    outputs: ArrayLike,
    sample_rate_hz: float,
    *,
    nperseg: int = 4096,
    noverlap: int | None = None,
    window: str = "hann",
    band_hz: tuple[float, float] | None = None,
    unit: str = "m/V",
) -> FrequencyResponse:
    """H2 = S_yy / S_uy for one input (unbiased by input-side noise, biased by output noise)."""
    if _as_rows(inputs, "inputs").shape[0] != 1:
        message = f"H2 is defined for one input, got {_as_rows(inputs, 'inputs').shape[0]}"
        raise IdentificationError(message)
    _, y, f, suu, syu, syy = _welch(
        inputs, outputs, sample_rate_hz, nperseg, noverlap, window, band_hz
    )
    cross = syu[:, :, 0]
    usable = np.abs(cross).min(axis=1) > 0
    f, suu, cross, syy = f[usable], suu[usable], cross[usable], syy[usable]
    h = np.asarray((syy / np.conj(cross)).T[:, None, :], dtype=complex)
    coherence = (np.abs(cross) ** 2 / (suu[:, 0, 0].real[:, None] * syy)).T
    return FrequencyResponse(
        frequency_hz=f,
        h=h,
        coherence=np.clip(coherence, 0, 1)[:, None, :],
        inputs=("input_1",),
        outputs=tuple(f"output_{k + 1}" for k in range(y.shape[0])),
        unit=unit,
    )


def chirp_response(
    excitation: Excitation,
    output: ArrayLike,
    *,
    inputs: Sequence[str] | None = None,
    unit: str = "m/V",
) -> FrequencyResponse:
    """H1 of each channel from its own chirp slot (rectangular window of one chirp period)."""
    if excitation.kind != "chirp":
        message = f"chirp_response needs a chirp, got a {excitation.kind}"
        raise IdentificationError(message)
    y = _as_rows(output, "output")
    if y.shape[1] != excitation.total_samples:
        message = f"output has {y.shape[1]} samples, the excitation {excitation.total_samples}"
        raise IdentificationError(message)
    n = excitation.cycle_samples
    bins = excitation.lines[0]
    shape = (y.shape[0], excitation.channels, len(bins))
    h = np.empty(shape, dtype=complex)
    coherence = np.empty(shape)
    for channel, start, length in excitation.slots:
        skip = excitation.transient_periods * n
        segment = slice(start + skip, start + length)
        estimate = welch_h1(
            excitation.period[channel, segment],
            y[:, segment],
            excitation.sample_rate_hz,
            nperseg=n,
            noverlap=0,
            window="boxcar",
        )
        where = np.searchsorted(estimate.frequency_hz, bins * excitation.resolution_hz)
        h[:, channel, :] = estimate.h[:, 0, where]
        coherence[:, channel, :] = estimate.coherence[:, 0, where]
    return FrequencyResponse(
        frequency_hz=np.asarray(bins * excitation.resolution_hz, dtype=float),
        h=h,
        coherence=coherence,
        inputs=_names(inputs, excitation.channels, "input"),
        outputs=tuple(f"output_{k + 1}" for k in range(y.shape[0])),
        unit=unit,
    )


def stepped_sine_response(
    excitation: Excitation, output: ArrayLike, *, unit: str = "m/V"
) -> FrequencyResponse:
    """Lock-in estimate at every step of a stepped sine (settling samples discarded)."""
    if excitation.kind != "stepped_sine":
        message = f"stepped_sine_response needs a stepped sine, got a {excitation.kind}"
        raise IdentificationError(message)
    y = _as_rows(output, "output")
    channel = int(np.nonzero(np.any(excitation.period != 0, axis=1))[0][0])
    frequency, h, coherence = [], [], []
    for f, start, settle, count in excitation.steps:
        part = slice(start + settle, start + settle + count)
        t = np.arange(count) / excitation.sample_rate_hz
        probe = np.exp(-2j * math.pi * f * t)
        u = excitation.period[channel, part] @ probe
        out = y[:, part] @ probe
        frequency.append(f)
        h.append(out / u)
        residual = y[:, part] - np.real(np.outer(out, np.conj(probe)) * 2 / count)
        signal = np.abs(out) ** 2 * 2 / count
        noise = (residual**2).sum(axis=1)
        coherence.append(signal / (signal + noise))
    order = np.argsort(frequency)
    hh = np.asarray(h)[order].T
    full = np.full((y.shape[0], excitation.channels, len(order)), np.nan + 0j)
    full[:, channel, :] = hh
    coh = np.zeros(full.shape)
    coh[:, channel, :] = np.asarray(coherence)[order].T
    return FrequencyResponse(
        frequency_hz=np.asarray(frequency)[order],
        h=full,
        coherence=coh,
        inputs=tuple(f"input_{k + 1}" for k in range(excitation.channels)),
        outputs=tuple(f"output_{k + 1}" for k in range(y.shape[0])),
        unit=unit,
    )

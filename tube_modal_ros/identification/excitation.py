"""Excitation signals for identifying every section: multisines, chirps, stepped sines.

A periodic multisine puts one line on every DFT bin of its period within the band; the
lines are interleaved across channels (bin k goes to channel k mod J, optionally with a
free detection bin after every J excited ones), so one experiment identifies all sections
at once. Schroeder phases keep the crest factor low. An odd multisine excites odd bins
only and leaves one odd bin per group free, so that odd and even nonlinear distortion show
apart. Chirps (linear or logarithmic) are periodic too, played on one channel after the
other, so that a Welch estimate with a rectangular window of one chirp period is free of
leakage. A stepped sine holds each
frequency for whole cycles after settling.

All signals are deterministic functions of the sample index, so a node can stream any range
of them in blocks.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..arrays import Array
from ..errors import IdentificationError

__all__ = [
    "Excitation",
    "chirp",
    "multisine",
    "odd_multisine",
    "stepped_sine",
]


@dataclass(frozen=True)
class Excitation:
    """A drive signal for ``channels`` inputs, defined sample by sample.

    Attributes
    ----------
    kind
        Its entry in the excitation table (:mod:`.kinds`): ``multisine``, ``odd_multisine``,
        ``chirp`` or ``stepped_sine``.
    sample_rate_hz
        Sample rate.
    period
        One period of the signal, (channels, period_samples), in V (for a stepped sine the
        whole signal).
    repeats
        Number of periods played, transient ones included.
    transient_periods
        Leading periods to discard in the estimate (the plant settles).
    cycle_samples
        Samples of the basic waveform (a multisine period, one chirp); the DFT bins of
        ``lines`` refer to it.
    lines
        For each channel, the DFT bins (of one cycle) it excites; chirps list the bins of
        their band, stepped sines none.
    detection
        Bins left free on purpose, to see noise and nonlinear distortion.
    slots
        For sequential signals (chirps): (channel, first_sample, samples) of each slot.
    steps
        For a stepped sine: (frequency_hz, first_sample, settle_samples, samples) per step.
    """

    kind: str
    sample_rate_hz: float
    period: Array
    repeats: int
    transient_periods: int
    cycle_samples: int
    lines: tuple[NDArray[np.int64], ...]
    detection: NDArray[np.int64]
    slots: tuple[tuple[int, int, int], ...] = ()
    steps: tuple[tuple[float, int, int, int], ...] = ()

    @property
    def channels(self) -> int:
        """Number of channels."""
        return int(self.period.shape[0])

    @property
    def period_samples(self) -> int:
        """Samples per period."""
        return int(self.period.shape[1])

    @property
    def total_samples(self) -> int:
        """Samples of the whole experiment."""
        return self.period_samples * self.repeats

    @property
    def duration_s(self) -> float:
        """Length of the experiment in seconds."""
        return self.total_samples / self.sample_rate_hz

    @property
    def resolution_hz(self) -> float:
        """Frequency spacing of the DFT bins of one cycle."""
        return self.sample_rate_hz / self.cycle_samples

    def frequency_hz(self, channel: int) -> Array:
        """Frequencies excited on ``channel``."""
        return np.asarray(self.lines[channel] * self.resolution_hz, dtype=float)

    def samples(self, first_sample: int, count: int) -> Array:
        """Drive of all channels for samples ``first_sample .. first_sample + count - 1``,
        (channels, count)."""
        return self.sample_major(first_sample, count).T

    @functools.cached_property
    def _rows(self) -> Array:
        rows = np.ascontiguousarray(self.period.T)  # (period_samples, channels)
        rows.flags.writeable = False
        return rows

    def sample_major(self, first_sample: int, count: int) -> Array:
        """The same samples as :meth:`samples`, sample-major (count, channels), as a
        ``SignalBlock`` carries them: copied from the period in whole slices (a read-only
        view of it where the range lies within one period)."""
        if first_sample < 0 or count < 0 or first_sample + count > self.total_samples:
            message = (
                f"samples {first_sample}..{first_sample + count} are outside the excitation "
                f"[0, {self.total_samples})"
            )
            raise IdentificationError(message)
        rows = self._rows
        size = rows.shape[0]
        start = first_sample % size
        if start + count <= size:
            return rows[start : start + count]
        out = np.empty((count, rows.shape[1]))
        head = size - start
        out[:head] = rows[start:]
        full, tail = divmod(count - head, size)
        if full:
            out[head : head + full * size].reshape(full, size, -1)[:] = rows
        if tail:
            out[head + full * size :] = rows[:tail]
        return out

    def crest_factor(self) -> Array:
        """Peak over RMS of each channel (of its active part)."""
        out = []
        for row in self.period:
            active = row[row != 0] if np.any(row != 0) else row
            rms = math.sqrt(float(np.mean(active**2))) if active.size else 0.0
            out.append(float(np.max(np.abs(row))) / rms if rms > 0 else math.inf)
        return np.asarray(out)


def _check_band(sample_rate_hz: float, low: float, high: float) -> None:
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        message = f"sample_rate_hz must be > 0, got {sample_rate_hz!r}"
        raise IdentificationError(message)
    if not 0 < low < high < sample_rate_hz / 2:
        message = (
            f"band [{low!r}, {high!r}] Hz must satisfy 0 < low < high < Nyquist "
            f"({sample_rate_hz / 2:g} Hz)"
        )
        raise IdentificationError(message)


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        message = f"{name} must be > 0, got {value!r}"
        raise IdentificationError(message)


def _check_periods(periods: int, transient_periods: int) -> None:
    if periods < 1 or transient_periods < 0:
        message = (
            f"periods must be >= 1 and transient_periods >= 0, got {periods}, {transient_periods}"
        )
        raise IdentificationError(message)


def _multisine_period(
    channels: int,
    sample_rate_hz: float,
    frequency_min_hz: float,
    frequency_max_hz: float,
    resolution_hz: float,
    rms_v: float,
) -> int:
    """Samples per period of a multisine of these settings (checked)."""
    _check_band(sample_rate_hz, frequency_min_hz, frequency_max_hz)
    _check_positive("rms_v", rms_v)
    _check_positive("resolution_hz", resolution_hz)
    if channels < 1:
        message = f"channels must be >= 1, got {channels}"
        raise IdentificationError(message)
    samples = sample_rate_hz / resolution_hz
    if abs(samples - round(samples)) > 1e-9 * samples:
        message = (
            f"resolution_hz {resolution_hz!r} must divide sample_rate_hz {sample_rate_hz!r} "
            "into a whole number of samples per period"
        )
        raise IdentificationError(message)
    return round(samples)


def _band_bins(low_hz: float, high_hz: float, resolution_hz: float) -> NDArray[np.int64]:
    """The DFT bins of one cycle inside the band [low_hz, high_hz]."""
    return np.arange(math.ceil(low_hz / resolution_hz), math.floor(high_hz / resolution_hz) + 1)


def _period(lines: Sequence[NDArray[np.int64]], n: int, rms_v: float, seed: int | None) -> Array:
    """One period (channels, n) with unit lines on each channel's bins and ``rms_v`` RMS:
    Schroeder phases for ``seed`` None, else uniform random phases of that seed."""
    rng = np.random.default_rng(seed)
    period = np.zeros((len(lines), n))
    for j, own in enumerate(lines):
        count = len(own)
        k = np.arange(1, count + 1)
        if seed is None:
            phase = -math.pi * k * (k - 1) / count
        else:
            phase = rng.uniform(-math.pi, math.pi, count)
        spectrum = np.zeros(n // 2 + 1, dtype=complex)
        spectrum[own] = np.exp(1j * phase)
        row = np.fft.irfft(spectrum, n)
        period[j] = row * (rms_v / math.sqrt(np.mean(row**2)))
    return period


def multisine(
    channels: int,
    *,
    sample_rate_hz: float = 1e6,
    frequency_min_hz: float = 1e3,
    frequency_max_hz: float = 120e3,
    resolution_hz: float = 50.0,
    rms_v: float = 5.0,
    periods: int = 24,
    transient_periods: int = 1,
    detection_lines: bool = False,
    phases: str = "schroeder",
    seed: int = 0,
) -> Excitation:
    """Periodic multisine with lines interleaved across ``channels``.

    Parameters
    ----------
    resolution_hz
        Line spacing; the period is ``sample_rate_hz / resolution_hz`` samples (an integer).
    rms_v
        RMS value of each channel.
    periods, transient_periods
        Periods used for the estimate, and leading periods for the plant to settle.
    detection_lines
        Leave one free bin after every ``channels`` excited ones.
    phases
        ``schroeder`` (low crest factor) or ``random`` (seeded).
    """
    n = _multisine_period(
        channels, sample_rate_hz, frequency_min_hz, frequency_max_hz, resolution_hz, rms_v
    )
    _check_periods(periods, transient_periods)
    bins = _band_bins(frequency_min_hz, frequency_max_hz, resolution_hz)
    stride = channels + (1 if detection_lines else 0)
    if len(bins) < stride:
        message = f"the band holds {len(bins)} lines, fewer than the {stride} needed"
        raise IdentificationError(message)
    position = np.arange(len(bins)) % stride
    lines = tuple(bins[position == j] for j in range(channels))
    detection = bins[position == channels] if detection_lines else np.zeros(0, dtype=np.int64)
    if phases not in ("schroeder", "random"):
        message = f"phases must be schroeder or random, got {phases!r}"
        raise IdentificationError(message)
    period = _period(lines, n, rms_v, None if phases == "schroeder" else seed)
    return Excitation(
        kind="multisine",
        sample_rate_hz=float(sample_rate_hz),
        period=period,
        repeats=periods + transient_periods,
        transient_periods=transient_periods,
        cycle_samples=n,
        lines=lines,
        detection=detection,
    )


def odd_multisine(
    channels: int,
    *,
    sample_rate_hz: float = 1e6,
    frequency_min_hz: float = 1e3,
    frequency_max_hz: float = 120e3,
    resolution_hz: float = 50.0,
    rms_v: float = 5.0,
    periods: int = 24,
    transient_periods: int = 1,
    seed: int = 0,
) -> Excitation:
    """Random-phase odd multisine with detection bins (Pintelon and Schoukens, System
    Identification: A Frequency Domain Approach, 2nd ed., sec. 4.2 and 3.7).

    Only odd bins of the band are excited; of every group of consecutive odd bins one,
    chosen at random, is left free and the others go to the channels in turn (each channel
    gets ``ceil(3 / channels)`` bins per group, so a single channel excites three of every
    four odd bins). A static nonlinearity of even degree puts power on the even bins only,
    one of odd degree on the odd bins only, so the free odd bins see odd distortion, the
    even bins even distortion, both against the noise the periods show (:func:`.frf.per_line`
    reports both). The phases are uniform random (seeded): the estimate is then the best
    linear approximation of a nonlinear plant, as for a random-phase multisine.
    """
    n = _multisine_period(
        channels, sample_rate_hz, frequency_min_hz, frequency_max_hz, resolution_hz, rms_v
    )
    _check_periods(periods, transient_periods)
    bins = _band_bins(frequency_min_hz, frequency_max_hz, resolution_hz)
    odd = bins[bins % 2 == 1]
    per_group = channels * math.ceil(3 / channels)
    size = per_group + 1
    if len(odd) < size:
        message = (
            f"the band holds {len(odd)} odd lines, fewer than the {size} of one group "
            f"({per_group} excited, 1 free) for {channels} channels"
        )
        raise IdentificationError(message)
    rng = np.random.default_rng(seed)
    owner = np.empty(len(odd), dtype=np.int64)  # channel of each odd bin, -1 if free
    for start in range(0, len(odd), size):
        group = np.arange(start, min(start + size, len(odd)))
        free = group[rng.integers(group.size)] if group.size == size else -1
        taken = group[group != free]
        owner[taken] = np.arange(taken.size) % channels
        if free >= 0:
            owner[free] = -1
    lines = tuple(odd[owner == j] for j in range(channels))
    # Every bin between the first and the last excited one that no channel carries: what a
    # recorded drive shows, so that a bag's analysis finds the same detection bins.
    excited = np.sort(np.concatenate(lines))
    detection = np.setdiff1d(np.arange(excited[0], excited[-1] + 1), excited)
    return Excitation(
        kind="odd_multisine",
        sample_rate_hz=float(sample_rate_hz),
        period=_period(lines, n, rms_v, int(rng.integers(2**31))),
        repeats=periods + transient_periods,
        transient_periods=transient_periods,
        cycle_samples=n,
        lines=lines,
        detection=detection.astype(np.int64),
    )


def chirp(
    channels: int,
    *,
    sample_rate_hz: float = 1e6,
    frequency_min_hz: float = 1e3,
    frequency_max_hz: float = 120e3,
    resolution_hz: float = 50.0,
    amplitude_v: float = 5.0,
    periods: int = 4,
    transient_periods: int = 1,
    method: str = "linear",
) -> Excitation:
    """Periodic chirp played on each channel in turn (the others at 0 V).

    One chirp lasts one period of ``sample_rate_hz / resolution_hz`` samples and sweeps
    ``frequency_min_hz`` to ``frequency_max_hz`` (``linear`` or ``logarithmic``); each channel
    gets ``transient_periods + periods`` repetitions in its own slot.
    """
    _check_band(sample_rate_hz, frequency_min_hz, frequency_max_hz)
    _check_positive("amplitude_v", amplitude_v)
    _check_positive("resolution_hz", resolution_hz)
    if method not in ("linear", "logarithmic"):
        message = f"method must be linear or logarithmic, got {method!r}"
        raise IdentificationError(message)
    n = round(sample_rate_hz / resolution_hz)
    t = np.arange(n) / sample_rate_hz
    duration = n / sample_rate_hz
    f0, f1 = frequency_min_hz, frequency_max_hz
    if method == "linear":
        phase = 2 * math.pi * (f0 * t + (f1 - f0) * t**2 / (2 * duration))
    else:
        rate = math.log(f1 / f0) / duration
        phase = 2 * math.pi * f0 * (np.exp(rate * t) - 1) / rate
    one = amplitude_v * np.sin(phase)
    per_slot = periods + transient_periods
    period = np.zeros((channels, n * per_slot * channels))
    slots = []
    for j in range(channels):
        start = j * n * per_slot
        period[j, start : start + n * per_slot] = np.tile(one, per_slot)
        slots.append((j, start, n * per_slot))
    bins = _band_bins(f0, f1, resolution_hz)
    return Excitation(
        kind="chirp",
        sample_rate_hz=float(sample_rate_hz),
        period=period,
        repeats=1,
        transient_periods=transient_periods,
        cycle_samples=n,
        lines=tuple(bins for _ in range(channels)),
        detection=np.zeros(0, dtype=np.int64),
        slots=tuple(slots),
    )


def stepped_sine(
    channel: int,
    channels: int,
    frequencies_hz: Sequence[float],
    *,
    sample_rate_hz: float = 1e6,
    amplitude_v: float = 5.0,
    cycles: int = 50,
    settle_s: float = 10e-3,
) -> Excitation:
    """Sine steps on one ``channel``: each frequency settles, then runs whole cycles."""
    f = np.asarray(frequencies_hz, dtype=float)
    if f.size == 0 or np.any(f <= 0) or np.any(f >= sample_rate_hz / 2):
        message = "frequencies_hz must be non-empty and inside (0, Nyquist)"
        raise IdentificationError(message)
    if not 0 <= channel < channels:
        message = f"channel {channel} is outside [0, {channels})"
        raise IdentificationError(message)
    pieces, steps, start = [], [], 0
    for frequency in f:
        settle = round(settle_s * sample_rate_hz)
        measure = round(cycles * sample_rate_hz / frequency)
        t = np.arange(settle + measure) / sample_rate_hz
        pieces.append(amplitude_v * np.sin(2 * math.pi * frequency * t))
        steps.append((float(frequency), start, settle, measure))
        start += settle + measure
    period = np.zeros((channels, start))
    period[channel] = np.concatenate(pieces)
    return Excitation(
        kind="stepped_sine",
        sample_rate_hz=float(sample_rate_hz),
        period=period,
        repeats=1,
        transient_periods=0,
        cycle_samples=start,
        lines=tuple(np.zeros(0, dtype=np.int64) for _ in range(channels)),
        detection=np.zeros(0, dtype=np.int64),
        steps=tuple(steps),
    )

"""Building blocks of the streaming devices: sample bookkeeping and exact discrete filters.

A device (:mod:`.device`) takes blocks ``(first_sample, samples)`` and keeps its state
across blocks, so that any split of a signal into blocks gives the same output as one call.
:class:`SampleCounter` refuses a block whose ``first_sample`` is not the next expected index
(the state is kept); :func:`check_finite` names the first non-finite input and sample.

:class:`DiscreteFilter` discretises a continuous-time filter exactly for the hold its input
has: a zero-order hold for a signal held between samples (the amplifier's input, as a DAC
holds it), a first-order hold for one linear between samples (the sensor's input, a
continuous displacement), so a device's frequency response is the response of the discrete
system it runs, evaluated on the unit circle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from ..arrays import Array
from ..errors import DeviceError

__all__ = [
    "DiscreteFilter",
    "SampleCounter",
    "allpass_lag",
    "butterworth",
    "check_finite",
]


def all_finite(values: Array) -> bool:
    """True if ``values`` holds no NaN or Inf: a finite sum says so at once, and only an
    overflowing or non-finite sum needs the element-wise check."""
    with np.errstate(over="ignore", invalid="ignore"):
        if math.isfinite(float(np.sum(values))):
            return True
    return bool(np.isfinite(values).all())


def check_finite(block: Array, first_sample: int, device: str, names: Sequence[str]) -> None:
    """Raise :class:`DeviceError` naming the first non-finite channel and sample."""
    if all_finite(block):
        return
    bad = ~np.isfinite(block)
    if bad.any():
        columns = np.nonzero(bad.any(axis=0))[0]
        k = int(columns[0])
        channel = int(np.nonzero(bad[:, k])[0][0])
        message = (
            f"{device}: input {names[channel]} sample {first_sample + k} is "
            f"{float(block[channel, k])!r}; only finite values are allowed"
        )
        raise DeviceError(message)


class SampleCounter:
    """Tracks the next expected sample index of a stream."""

    def __init__(self, device: str) -> None:
        self.device = device
        self.next_sample: int | None = None

    def check(self, first_sample: int, count: int) -> None:
        """Refuse a block that does not continue the stream (nothing is changed)."""
        if first_sample < 0:
            message = f"{self.device}: first_sample must be >= 0, got {first_sample}"
            raise DeviceError(message)
        if self.next_sample is not None and first_sample != self.next_sample:
            kind = "gap" if first_sample > self.next_sample else "overlap"
            message = (
                f"{self.device}: non-contiguous block ({kind}): expected first_sample "
                f"{self.next_sample}, got {first_sample}"
            )
            raise DeviceError(message)

    def advance(self, first_sample: int, count: int) -> None:
        """Record that ``count`` samples from ``first_sample`` were taken."""
        self.next_sample = first_sample + count

    def reset(self) -> None:
        """Accept any index next."""
        self.next_sample = None


def butterworth(bandwidth_hz: float, order: int) -> tuple[Array, Array]:
    """Continuous Butterworth low-pass of unit DC gain (numerator, denominator in s)."""
    if order not in (1, 2):
        message = f"filter order must be 1 or 2, got {order}"
        raise DeviceError(message)
    if not (math.isfinite(bandwidth_hz) and bandwidth_hz > 0):
        message = f"bandwidth_hz must be > 0, got {bandwidth_hz!r}"
        raise DeviceError(message)
    b, a = scipy.signal.butter(order, 2 * math.pi * bandwidth_hz, analog=True)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


@dataclass
class DiscreteFilter:
    """A SISO filter discretised exactly and run with carried state.

    Parameters
    ----------
    numerator, denominator
        Continuous transfer function in s (highest power first), or coefficients in
        z^-1 when ``discrete`` is true.
    sample_rate_hz
        Sample rate of the stream.
    hold
        How the input behaves between samples: ``zoh`` (held, as a DAC output) or ``foh``
        (linear, as a continuous signal that was sampled).
    """

    numerator: Array
    denominator: Array
    sample_rate_hz: float

    discrete: bool = False
    hold: str = "zoh"

    def __post_init__(self) -> None:
        if self.discrete:
            b, a = self.numerator, self.denominator
        else:
            dt = 1.0 / self.sample_rate_hz
            if self.hold not in ("zoh", "foh"):
                message = f"hold must be zoh or foh, got {self.hold!r}"
                raise DeviceError(message)
            b, a, _ = scipy.signal.cont2discrete((self.numerator, self.denominator), dt, self.hold)
        self.b = np.atleast_1d(np.squeeze(np.asarray(b, dtype=float)))
        self.a = np.atleast_1d(np.asarray(a, dtype=float))
        self.b = self.b / self.a[0]
        self.a = self.a / self.a[0]
        self._zero_state = np.zeros(max(len(self.a), len(self.b)) - 1)
        self.state = self._zero_state.copy()

    def process(self, x: Array) -> Array:
        """Filter ``x`` (1-D), continuing from the current state."""
        if not self.state.size:
            return self.b[0] * x
        y, self.state = scipy.signal.lfilter(self.b, self.a, x, zi=self.state)
        return np.asarray(y)

    def reset(self) -> None:
        """Zero the state."""
        self.state = self._zero_state.copy()

    def frequency_response(self, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
        """Response of the discrete filter at ``frequency_hz``."""
        w = 2 * math.pi * np.asarray(frequency_hz, dtype=float) / self.sample_rate_hz
        _, h = scipy.signal.freqz(self.b, self.a, worN=w)
        return np.asarray(h)


def allpass_lag(lag_deg: float, frequency_hz: float, sample_rate_hz: float) -> tuple[Array, Array]:
    """Discrete first-order all-pass (a + z^-1) / (1 + a z^-1) lagging ``lag_deg`` at f.

    Unit gain at every frequency; the lag grows smoothly with frequency (a fractional delay
    of (1 - a) / (1 + a) samples at low frequency).
    """
    theta = 2 * math.pi * frequency_hz / sample_rate_hz
    target = math.radians(lag_deg)
    if not 0 < theta < math.pi or not 0 <= target < math.pi / 2:
        message = f"cannot lag {lag_deg} degrees at {frequency_hz} Hz"
        raise DeviceError(message)

    def lag(a: float) -> float:
        return theta - 2 * math.atan2(a * math.sin(theta), 1 + a * math.cos(theta)) - target

    coefficient = scipy.optimize.brentq(lag, -0.999999, 1.0, xtol=1e-15)
    return np.array([coefficient, 1.0]), np.array([1.0, coefficient])

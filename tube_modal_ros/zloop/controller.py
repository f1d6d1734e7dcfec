"""Z controllers: integral (I, PI) with anti-windup, notch filters, integral resonant control.

A controller acts on the error ``e = r - y`` and on the measurement ``y`` itself:

    u = s N(z) [ C(z) e + K(z) y ],   C(z) = k_i T / (1 - z^-1) + k_p,

``s`` the sign of the plant's static gain, ``N`` a cascade of notches (placed on fitted
modes), ``K`` the inner damping filter of integral resonant control (Aphale, Fleming and
Moheimani 2007; Fleming and Leang 2013): with a feedthrough ``D`` (|D| larger than the
plant's static gain, opposite sign) the damping controller ``Gamma / s`` in positive feedback
around ``y + D u`` equals ``K(s) = Gamma / (s + Gamma |D|)`` acting on ``y`` alone, a
low-pass in positive feedback (loop gain below one at DC) that adds damping to the first
resonances; the integral term then tracks. The loop gain is ``L = s z^-d N (C - K) P``.
The measurement reaches the controller ``delay`` samples late (the computation); the
command is held by the DAC between samples.

Everything is discrete at the sample rate: notches and the damping filter are mapped from
their continuous form with the bilinear transform prewarped at their own frequency, so a
notch sits exactly on the frequency it was placed on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array, Complex
from ..errors import TuningError

__all__ = ["STRUCTURES", "Controller", "Notch"]

STRUCTURES = ("I", "PI", "I+notch", "IRC")


@dataclass(frozen=True)
class Notch:
    """A notch ``(s^2 + 2 zeta_z w s + w^2) / (s^2 + 2 zeta_p w s + w^2)``: centre, the pole
    damping ``width`` (its -3 dB width is about 2 width x centre) and depth in dB."""

    frequency_hz: float
    width: float = 0.05
    depth_db: float = 30.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            message = f"notch frequency_hz must be > 0, got {self.frequency_hz!r}"
            raise TuningError(message)
        if not 0 < self.width < 1:
            message = f"notch width must be in (0, 1), got {self.width!r}"
            raise TuningError(message)
        if not 0 < self.depth_db <= 80:
            message = f"notch depth_db must be in (0, 80], got {self.depth_db!r}"
            raise TuningError(message)

    def sos(self, sample_rate_hz: float) -> Array:
        """The discrete biquad (b0, b1, b2, a1, a2)."""
        if self.frequency_hz >= sample_rate_hz / 2:
            message = (
                f"notch at {self.frequency_hz:g} Hz is above Nyquist ({sample_rate_hz / 2:g} Hz)"
            )
            raise TuningError(message)
        w = 2 * math.pi * self.frequency_hz
        zeta_z = self.width * 10 ** (-self.depth_db / 20)
        return _bilinear(
            (1.0, 2 * zeta_z * w, w * w), (1.0, 2 * self.width * w, w * w), w, sample_rate_hz
        )


def _bilinear(
    num: tuple[float, ...], den: tuple[float, ...], prewarp_rad_s: float, sample_rate_hz: float
) -> Array:
    """Second-order (or padded first-order) continuous section -> discrete biquad, the
    bilinear transform prewarped at ``prewarp_rad_s``."""
    c = prewarp_rad_s / math.tan(prewarp_rad_s / (2 * sample_rate_hz))
    b = np.zeros(3)
    a = np.zeros(3)
    for coeffs, target in ((num, b), (den, a)):
        p = np.zeros(3)
        p[3 - len(coeffs) :] = coeffs
        # p0 s^2 + p1 s + p2 with s = c (1 - z^-1) / (1 + z^-1), times (1 + z^-1)^2
        target[0] = p[0] * c * c + p[1] * c + p[2]
        target[1] = -2 * p[0] * c * c + 2 * p[2]
        target[2] = p[0] * c * c - p[1] * c + p[2]
    return np.array([b[0], b[1], b[2], a[1], a[2]]) / a[0]


def _sos_response(sos: Array, frequency_hz: Array, sample_rate_hz: float) -> Complex:
    z1 = np.exp(-2j * math.pi * frequency_hz / sample_rate_hz)
    h = np.ones(frequency_hz.shape, dtype=complex)
    for b0, b1, b2, a1, a2 in sos:
        h *= (b0 + b1 * z1 + b2 * z1 * z1) / (1 + a1 * z1 + a2 * z1 * z1)
    return h


@dataclass(frozen=True)
class Controller:
    """A z controller at one sample rate.

    Attributes
    ----------
    structure
        One of :data:`STRUCTURES` (a label: what is in force follows from the fields).
    ki
        Integral gain (command volts per metre of error per second), >= 0.
    kp
        Proportional gain (V/m).
    notches
        Notch filters in series with the command.
    damping_gain, feedthrough
        Integral resonant control: ``Gamma`` (V/(m s)) and ``|D|`` (m/V); zero ``Gamma``
        means no damping loop.
    sign
        Sign of the plant's static gain (+1 or -1).
    delay_samples
        Samples between the measurement and the command computed from it (>= 1).
    sample_rate_hz
        Rate of the loop.
    """

    structure: str = "I"
    ki: float = 0.0
    kp: float = 0.0
    notches: tuple[Notch, ...] = field(default=())
    damping_gain: float = 0.0
    feedthrough: float = 0.0
    delay_samples: int = 1
    sample_rate_hz: float = 1e6
    sign: int = 1

    def __post_init__(self) -> None:
        if self.structure not in STRUCTURES:
            message = f"structure {self.structure!r} is not one of {', '.join(STRUCTURES)}"
            raise TuningError(message)
        for name in ("ki", "kp", "damping_gain", "feedthrough"):
            value = getattr(self, name)
            if not math.isfinite(value):
                message = f"{name} must be finite, got {value!r}"
                raise TuningError(message)
        if self.sign not in (1, -1):
            message = f"sign must be +1 or -1, got {self.sign!r}"
            raise TuningError(message)
        if self.ki < 0 or self.kp < 0 or self.damping_gain < 0 or self.feedthrough < 0:
            message = "ki, kp, damping_gain and feedthrough must be >= 0 (the sign is sign)"
            raise TuningError(message)
        if self.damping_gain > 0 and self.feedthrough <= 0:
            message = "integral resonant control needs a feedthrough |D| > 0"
            raise TuningError(message)
        if not isinstance(self.delay_samples, int) or not 1 <= self.delay_samples <= 1000:
            message = f"delay_samples must be an integer in [1, 1000], got {self.delay_samples!r}"
            raise TuningError(message)
        if not (math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            message = f"sample_rate_hz must be > 0, got {self.sample_rate_hz!r}"
            raise TuningError(message)

    def scaled(self, factor: float) -> Controller:
        """The same controller with its tracking gains (ki, kp) times ``factor``."""
        return replace(self, ki=self.ki * factor, kp=self.kp * factor)

    # discrete form ------------------------------------------------------------------------
    @property
    def ki_t(self) -> float:
        """Integrator increment per unit error and sample, signed."""
        return self.sign * self.ki / self.sample_rate_hz

    def series_sos(self) -> Array:
        """The notches as biquads, (n, 5); one unit section when there are none."""
        if not self.notches:
            return np.array([[1.0, 0.0, 0.0, 0.0, 0.0]])
        return np.stack([n.sos(self.sample_rate_hz) for n in self.notches])

    def inner_sos(self) -> Array:
        """The damping filter ``K`` as one biquad (zero when there is none)."""
        if self.damping_gain <= 0:
            return np.array([[0.0, 0.0, 0.0, 0.0, 0.0]])
        pole = self.damping_gain * self.feedthrough  # rad/s
        warp = min(pole, 0.4 * 2 * math.pi * self.sample_rate_hz)
        section = _bilinear((self.damping_gain,), (1.0, pole), warp, self.sample_rate_hz)
        section[:3] *= self.sign
        return section[None, :]

    # frequency responses -----------------------------------------------------------------
    def responses(self, frequency_hz: ArrayLike) -> tuple[Complex, Complex, Complex]:
        """``(s C, s K, N)`` on the unit circle at ``frequency_hz``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        z1 = np.exp(-2j * math.pi * f / self.sample_rate_hz)
        c = np.asarray(self.ki_t / (1 - z1) + self.sign * self.kp, dtype=complex)
        k = _sos_response(self.inner_sos(), f, self.sample_rate_hz)
        n = _sos_response(self.series_sos(), f, self.sample_rate_hz)
        return c, k, n

    def loop_gain(self, plant: Complex, frequency_hz: ArrayLike) -> Complex:
        """Loop gain ``L = s z^-d N (C - K) P`` for the plant response ``P`` (command to
        measurement) at ``frequency_hz``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        c, k, n = self.responses(f)
        delay = np.exp(-2j * math.pi * f * self.delay_samples / self.sample_rate_hz)
        return delay * n * (c - k) * plant

    def tracking(self, plant: Complex, frequency_hz: ArrayLike) -> Complex:
        """Reference to measurement, ``T = P N C / (1 + L)``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        c, _, n = self.responses(f)
        return plant * n * c / (1 + self.loop_gain(plant, f))

    def describe(self) -> str:
        """One line: the structure and its numbers."""
        parts = [f"{self.structure}: ki {self.ki:.4g} V/(m s)"]
        if self.kp:
            parts.append(f"kp {self.kp:.4g} V/m")
        parts.extend(
            f"notch {n.frequency_hz / 1e3:.2f} kHz (width {n.width:g}, {n.depth_db:g} dB)"
            for n in self.notches
        )
        if self.damping_gain:
            parts.append(
                f"damping Gamma {self.damping_gain:.4g} rad/s, |D| {self.feedthrough:.4g} m/V"
            )
        parts.append(f"delay {self.delay_samples} sample(s)")
        return ", ".join(parts)

"""Z controllers: integral (I, PI) with anti-windup, notch filters, and two damping loops
with the integrator in their tracking form: integral resonant control (IRC) and positive
position feedback (PPF).

A controller acts on the error ``e = r - y`` and on the measurement ``y`` itself:

    u = N(z) [ F(z) C(z) e + K(z) y ],   C(z) = s (k_i T / (1 - z^-1) + k_p),

``s`` the sign of the plant's static gain, ``N`` a cascade of notches (placed on fitted
modes) and ``K`` a damping filter in positive feedback on the measurement:

- IRC (Aphale, Fleming and Moheimani 2007; Fleming 2010): with a feedthrough ``D`` (|D|
  larger than the plant's static gain, opposite sign) the damping controller ``Gamma / s``
  around ``y + D u`` equals ``K(s) = s Gamma / (s + Gamma |D|)`` on ``y`` alone, a first-order
  low-pass whose loop gain stays below one at DC;
- PPF (Goh and Caughey 1985; Fanson and Caughey 1990): ``K(s) = s g w_f^2 / (s^2 + 2 zeta_f
  w_f s + w_f^2)``, a second-order filter tuned near mode 1, ``g |P(0)| < 1``.

In the tracking form the integrator's output passes through the damping loop:
``u = K (k_i/s e + y)`` of the literature, here written with ``F = K / K(0)`` (unity at DC)
so that ``k_i`` keeps its meaning (command volts per metre of error per second at low
frequency): the integral action rolls off with ``K`` above its corner instead of cancelling
the damping there. Without a damping loop ``F = 1`` and ``K = 0``.

The loop gain is ``L = z^-d N (F C - K) P``, the tracking ``T = P N F C / (1 + L)``. The
measurement reaches the controller ``delay`` samples late (the computation); the command is
held by the DAC between samples.

Everything is discrete at the sample rate: notches and the damping filters are mapped from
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

STRUCTURES = ("I", "PI", "I+notch", "IRC", "PPF")
UNIT_SECTION = (1.0, 0.0, 0.0, 0.0, 0.0)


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
    """First- or second-order continuous section -> discrete biquad, the bilinear transform
    prewarped at ``prewarp_rad_s`` (a first-order section stays first order: ``b2 = a2 =
    0``, no pole at z = -1)."""
    c = prewarp_rad_s / math.tan(prewarp_rad_s / (2 * sample_rate_hz))
    order = max(len(num), len(den)) - 1
    b = np.zeros(3)
    a = np.zeros(3)
    for coeffs, target in ((num, b), (den, a)):
        p = np.zeros(3)
        p[3 - len(coeffs) :] = coeffs
        if order == 2:
            # p0 s^2 + p1 s + p2 with s = c (1 - z^-1) / (1 + z^-1), times (1 + z^-1)^2
            target[0] = p[0] * c * c + p[1] * c + p[2]
            target[1] = -2 * p[0] * c * c + 2 * p[2]
            target[2] = p[0] * c * c - p[1] * c + p[2]
        else:
            # p1 s + p2, times (1 + z^-1)
            target[0] = p[1] * c + p[2]
            target[1] = -p[1] * c + p[2]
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
        means no IRC loop.
    ppf_hz, ppf_zeta, ppf_gain
        Positive position feedback: the filter's frequency, damping ratio and DC gain
        ``g`` (V/m); zero ``ppf_gain`` means no PPF loop.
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
    ppf_hz: float = 0.0
    ppf_zeta: float = 0.0
    ppf_gain: float = 0.0
    delay_samples: int = 1
    sample_rate_hz: float = 1e6
    sign: int = 1

    def __post_init__(self) -> None:
        if self.structure not in STRUCTURES:
            message = f"structure {self.structure!r} is not one of {', '.join(STRUCTURES)}"
            raise TuningError(message)
        for name in ("ki", "kp", "damping_gain", "feedthrough", "ppf_hz", "ppf_zeta", "ppf_gain"):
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
        if self.ppf_gain < 0:
            message = f"ppf_gain must be >= 0 (the sign is sign), got {self.ppf_gain!r}"
            raise TuningError(message)
        if self.ppf_gain > 0:
            if not 0 < self.ppf_hz < self.sample_rate_hz / 2:
                message = (
                    f"ppf_hz must be in (0, {self.sample_rate_hz / 2:g}) Hz, got {self.ppf_hz!r}"
                )
                raise TuningError(message)
            if not 0 < self.ppf_zeta < 1:
                message = f"ppf_zeta must be in (0, 1), got {self.ppf_zeta!r}"
                raise TuningError(message)
        if self.damping_gain > 0 and self.ppf_gain > 0:
            message = "one damping loop at a time: IRC (damping_gain) or PPF (ppf_gain)"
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
            return np.array([UNIT_SECTION])
        return np.stack([n.sos(self.sample_rate_hz) for n in self.notches])

    @property
    def damped(self) -> bool:
        """A damping loop (IRC or PPF) is in force: the integrator is in its tracking form."""
        return self.damping_gain > 0 or self.ppf_gain > 0

    def inner_sos(self) -> Array:
        """The damping filter ``K`` as one biquad, signed (zero when there is none)."""
        fs = self.sample_rate_hz
        if self.damping_gain > 0:
            pole = self.damping_gain * self.feedthrough  # rad/s
            warp = min(pole, 0.4 * 2 * math.pi * fs)
            section = _bilinear((self.damping_gain,), (1.0, pole), warp, fs)
        elif self.ppf_gain > 0:
            w = 2 * math.pi * self.ppf_hz
            section = _bilinear(
                (self.ppf_gain * w * w,), (1.0, 2 * self.ppf_zeta * w, w * w), w, fs
            )
        else:
            return np.array([[0.0, 0.0, 0.0, 0.0, 0.0]])
        section[:3] *= self.sign
        return section[None, :]

    def track_sos(self) -> Array:
        """``F = K / K(0)``, through which the tracking terms pass (unity without damping)."""
        if not self.damped:
            return np.array([UNIT_SECTION])
        section = self.inner_sos()[0].copy()
        dc = section[:3].sum() / (1 + section[3] + section[4])
        section[:3] /= dc
        return section[None, :]

    # frequency responses -----------------------------------------------------------------
    def paths(self, frequency_hz: ArrayLike) -> tuple[Complex, Complex]:
        """``(E, Y)`` with ``u = E e + Y y``: ``E = N F C`` from the error, ``Y = N K``
        from the measurement, on the unit circle at ``frequency_hz``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        z1 = np.exp(-2j * math.pi * f / self.sample_rate_hz)
        c = np.asarray(self.ki_t / (1 - z1) + self.sign * self.kp, dtype=complex)
        k = _sos_response(self.inner_sos(), f, self.sample_rate_hz)
        n = _sos_response(self.series_sos(), f, self.sample_rate_hz)
        track = _sos_response(self.track_sos(), f, self.sample_rate_hz)
        return n * track * c, n * k

    def loop_gain(self, plant: Complex, frequency_hz: ArrayLike) -> Complex:
        """Loop gain ``L = z^-d (E - Y) P`` for the plant response ``P`` (command to
        measurement) at ``frequency_hz``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        e, y = self.paths(f)
        delay = np.exp(-2j * math.pi * f * self.delay_samples / self.sample_rate_hz)
        return delay * (e - y) * plant

    def tracking(self, plant: Complex, frequency_hz: ArrayLike) -> Complex:
        """Reference to measurement, ``T = P E / (1 + L)``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        e, _ = self.paths(f)
        return plant * e / (1 + self.loop_gain(plant, f))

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
        if self.ppf_gain:
            parts.append(
                f"PPF {self.ppf_hz / 1e3:.2f} kHz, zeta {self.ppf_zeta:.3g}, "
                f"g {self.ppf_gain:.4g} V/m"
            )
        if self.damped:
            parts.append("integrator in tracking form")
        parts.append(f"delay {self.delay_samples} sample(s)")
        return ", ".join(parts)

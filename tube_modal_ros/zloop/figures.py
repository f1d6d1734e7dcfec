"""Loop figures from a loop gain and a closed loop on a frequency grid (design or measured).

Definitions used everywhere in the z-loop reports:

- crossover: the lowest frequency where the loop gain ``|L|`` falls through 1;
- phase margin: the angle between ``L`` and -1 (``180 deg - |arg L|``) at every crossing
  of ``|L| = 1``, the smallest;
- gain margin: ``1 / |L|`` where ``L`` crosses the negative real axis, the smallest (inf
  where it never does);
- modulus margin: the least distance of ``L`` from -1, ``min |1 + L|`` (the inverse of the
  sensitivity peak);
- -3 dB and -6 dB points: the lowest frequency where the closed loop ``|T|`` (reference to
  measurement) falls below -3 dB and -6 dB of its low-frequency value; at a 6 dB gain margin
  ``|T|`` can sit on a shelf just above -3 dB up to the first resonance, so the -3 dB point
  alone is ill-conditioned and the crossover is the figure to compare;
- peaking: the largest ``|T|`` in dB.

Crossings are located between grid points by linear interpolation (in log frequency for
magnitudes); a measured loop gain is read only where its noise is small against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..arrays import Array, Complex

__all__ = ["LoopFigures", "loop_figures"]


@dataclass(frozen=True)
class LoopFigures:
    """Figures of one loop (frequencies in Hz, margins in dB and degrees)."""

    crossover_hz: float
    phase_margin_deg: float
    gain_margin_db: float
    modulus_margin: float
    minus3_hz: float
    minus6_hz: float
    peaking_db: float
    mode2_loop_gain_db: float

    def meets(self, gain_margin_db: float, phase_margin_deg: float, modulus: float) -> bool:
        """True where every margin reaches its bound."""
        return (
            self.gain_margin_db >= gain_margin_db
            and self.phase_margin_deg >= phase_margin_deg
            and self.modulus_margin >= modulus
        )

    def short_of(self, gain_margin_db: float, phase_margin_deg: float, modulus: float) -> str:
        """ "" where every margin reaches its bound, else which ones do not, with both values."""
        short = []
        if not self.gain_margin_db >= gain_margin_db:
            short.append(f"gain margin {self.gain_margin_db:.2f} dB < {gain_margin_db:g} dB")
        if not self.phase_margin_deg >= phase_margin_deg:
            short.append(
                f"phase margin {self.phase_margin_deg:.1f} deg < {phase_margin_deg:g} deg"
            )
        if not self.modulus_margin >= modulus:
            short.append(f"modulus margin {self.modulus_margin:.3f} < {modulus:g}")
        return ", ".join(short)

    def margins_text(self) -> str:
        """``GM 6.2 dB, PM 51 deg, MM 0.52``."""
        gm = "inf" if math.isinf(self.gain_margin_db) else f"{self.gain_margin_db:.1f}"
        return f"GM {gm} dB, PM {self.phase_margin_deg:.0f} deg, MM {self.modulus_margin:.2f}"


def _falls_below(f: Array, magnitude: Array, level: float) -> float:
    below = np.nonzero(magnitude < level)[0]
    if not below.size:
        return math.nan
    k = int(below[0])
    if k == 0:
        return float(f[0])
    m0, m1 = math.log(magnitude[k - 1]), math.log(max(magnitude[k], 1e-300))
    t = (math.log(level) - m0) / (m1 - m0)
    return float(math.exp(math.log(f[k - 1]) + t * (math.log(f[k]) - math.log(f[k - 1]))))


def loop_figures(
    frequency_hz: Array,
    loop: Complex,
    closed: Complex,
    *,
    mode2_hz: float = math.nan,
    noise: Array | None = None,
) -> LoopFigures:
    """Figures of the loop gain ``loop`` and closed loop ``closed`` on ``frequency_hz``
    (ascending). With ``noise`` (the standard deviation of each measured ``loop`` value) the
    margins are read only from lines known to better than a quarter of their value (where
    the loop gain is large the plant input is small and its estimate is noise)."""
    f_closed = np.asarray(frequency_hz, dtype=float)
    f = f_closed
    if noise is not None:
        keep = np.asarray(noise) < 0.25 * np.abs(loop)
        f, loop = f[keep], loop[keep]
    magnitude = np.abs(loop)
    crossings = np.nonzero((magnitude[:-1] >= 1) & (magnitude[1:] < 1))[0]
    ups = np.nonzero((magnitude[:-1] < 1) & (magnitude[1:] >= 1))[0]
    crossover = _falls_below(f, magnitude, 1.0) if crossings.size else math.nan
    phase_margins = []
    for k in np.concatenate([crossings, ups]).tolist():
        m0, m1 = math.log(magnitude[k]), math.log(magnitude[k + 1])
        t = -m0 / (m1 - m0) if m1 != m0 else 0.0
        value = loop[k] + t * (loop[k + 1] - loop[k])
        phase_margins.append(180.0 - abs(math.degrees(math.atan2(value.imag, value.real))))
    phase_margin = min(phase_margins) if phase_margins else 180.0
    im = loop.imag
    sign_change = np.nonzero(np.signbit(im[:-1]) != np.signbit(im[1:]))[0]
    gains = []
    for k in sign_change.tolist():
        t = im[k] / (im[k] - im[k + 1]) if im[k] != im[k + 1] else 0.0
        re = loop[k].real + t * (loop[k + 1].real - loop[k].real)
        if re < 0:
            gains.append(-re)
    gain_margin = -20 * math.log10(max(gains)) if gains else math.inf
    closed_mag = np.abs(closed)
    reference = closed_mag[0]
    with np.errstate(divide="ignore"):
        mode2 = (
            20 * math.log10(float(np.interp(mode2_hz, f, magnitude)))
            if math.isfinite(mode2_hz) and f[0] <= mode2_hz <= f[-1]
            else math.nan
        )
    return LoopFigures(
        crossover_hz=crossover,
        phase_margin_deg=float(phase_margin),
        gain_margin_db=float(gain_margin),
        modulus_margin=float(np.abs(1 + loop).min()),
        minus3_hz=_falls_below(f_closed, closed_mag / reference, 10 ** (-3 / 20)),
        minus6_hz=_falls_below(f_closed, closed_mag / reference, 10 ** (-6 / 20)),
        peaking_db=float(20 * math.log10(closed_mag.max() / reference)),
        mode2_loop_gain_db=mode2,
    )

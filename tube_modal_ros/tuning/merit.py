"""Figures of merit: mode peaks above static, phase lag, integral-control bandwidth.

The bandwidth figure asks what a plain integral controller C(s) = k / s reaches: k is set
for a 6 dB gain margin (python-control ``stability_margins`` on k = 1, then k = gm / 2),
and the bandwidth is the first frequency where the closed loop T = kG/s / (1 + kG/s)
falls below -3 dB. Lightly damped modes above crossover limit k; modal
actuation and load balancing remove or cancel them and so raise the bandwidth.

This is an ideal figure of the nominal model alone (no sensor, amplifier, hold or
computation delay; a notch exactly on the model's own mode-1 poles): an upper bound that no
loop on the bench reaches. The loop as closed and measured on the bench is
:mod:`..zloop` (``tube-modal loop``, ``tube-modal loop-report``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array
from ..errors import TuningError
from ..physics.modal import ModalModel

__all__ = ["Merit", "integral_bandwidth", "merit", "peak_gains_db", "phase_lag_deg"]


def peak_gains_db(
    model: ModalModel,
    gains: ArrayLike,
    modes: Sequence[int],
    width: float = 0.05,
    points: int = 801,
) -> Array:
    """Largest response within +-``width`` of each mode (1-based) over the static gain, dB."""
    single = model.with_gains(gains)
    static = abs(float(single.static_gain()[0]))
    if static == 0:
        message = "the gains give zero static gain: peaks over static are undefined"
        raise TuningError(message)
    out = []
    for mode in modes:
        if not 1 <= mode <= model.n_modes:
            message = f"mode {mode} is outside [1, {model.n_modes}]"
            raise TuningError(message)
        f0 = model.natural_frequency_hz[mode - 1]
        f = np.linspace((1 - width) * f0, (1 + width) * f0, points)
        out.append(20 * math.log10(float(np.abs(single.frequency_response(f)).max()) / static))
    return np.asarray(out)


def phase_lag_deg(model: ModalModel, gains: ArrayLike, frequency_hz: float) -> float:
    """Phase lag (positive degrees, unwrapped from 0 Hz) of the combined drive at f."""
    f = np.linspace(0.0, frequency_hz, 4001)
    h = model.with_gains(gains).frequency_response(f)[0, 0]
    return float(-np.degrees(np.unwrap(np.angle(h)))[-1])


def integral_bandwidth(
    model: ModalModel,
    gains: ArrayLike,
    gain_margin_db: float = 6.0,
    notch_first_mode: bool = True,
) -> tuple[float, float]:
    """(integral gain k in 1/s per (m/V), closed-loop -3 dB bandwidth in Hz).

    The margins come from python-control on frequency-response data of the loop (a dense
    logarithmic grid, refined around every mode); a 60-state modal model is too stiff for
    the polynomial route. With ``notch_first_mode`` the controller carries the notch an AFM
    loop uses on its first resonance (zeros on the mode-1 poles, poles at damping 0.5), so
    that the modes above it, which modal actuation and load balancing act on, set the gain;
    without it the first mode alone limits k whatever the drive.
    """
    import control

    single = model.with_gains(gains)
    static = float(single.static_gain()[0])
    if static == 0:
        message = "zero static gain: an integral controller cannot close the loop"
        raise TuningError(message)
    grid = [np.geomspace(10.0, 5e5, 6000)]
    for f0, zeta in zip(model.natural_frequency_hz, model.damping_ratio, strict=True):
        grid.append(f0 * (1 + np.linspace(-8, 8, 161) * max(zeta, 1e-4)))
    f = np.unique(np.concatenate(grid))
    f = f[f > 0]
    w = 2 * math.pi * f
    loop = single.frequency_response(f)[0, 0] / static / (1j * w)
    if notch_first_mode:
        w1, z1 = model.omega_rad_s[0], float(model.damping_ratio[0])
        s_ = 1j * w
        loop *= (s_**2 + 2 * z1 * w1 * s_ + w1**2) / (s_**2 + 2 * 0.5 * w1 * s_ + w1**2)
    gm = float(control.stability_margins(control.frd(loop, w))[0])
    if not math.isfinite(gm) or gm <= 0:
        message = f"no finite gain margin (got {gm!r})"
        raise TuningError(message)
    k = gm / 10 ** (gain_margin_db / 20)
    closed = np.abs(k * loop / (1 + k * loop))
    below = np.nonzero(closed < 1 / math.sqrt(2))[0]
    bandwidth = float(f[below[0]]) if below.size else math.inf
    return k / static, bandwidth


@dataclass(frozen=True)
class Merit:
    """Figures of merit of one drive."""

    name: str
    static_gain_m_per_v: float
    peaks_db: Array
    phase_lag_deg: float
    integral_gain: float
    bandwidth_hz: float


def merit(
    name: str,
    model: ModalModel,
    gains: ArrayLike,
    modes: Sequence[int] = (1, 2, 3),
    phase_at_hz: float = 30e3,
) -> Merit:
    """All figures for one drive of one model."""
    g = np.asarray(gains, dtype=float)
    k, bandwidth = integral_bandwidth(model, g)
    return Merit(
        name,
        float(model.with_gains(g).static_gain()[0]),
        peak_gains_db(model, g, modes),
        phase_lag_deg(model, g, phase_at_hz),
        k,
        bandwidth,
    )

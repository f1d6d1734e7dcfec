"""The sample loop of the z controller, compiled: controller -> amplifier -> tube -> sensor.

One call runs a block of samples through the closed loop with every state carried in the
arrays it is given (so a block split anywhere gives the same result). Per sample ``k``:

1. the controller reads the measurement of sample ``k - delay`` (the ADC value the
   computation had; ``delay >= 1``) and forms the error ``e = r - y``;
2. integral action with conditional integration (the increment is skipped while the last
   command was held at a limit in the direction of the increment: anti-windup), plus the
   proportional term, through the tracking filter (unity at DC; unity without a damping
   loop), plus the damping filter on the measurement, through the series filter
   (notches); the command is held in the DAC range, and the injection (a test signal
   at the plant input) is added before the range;
3. each amplifier channel: gain times the section gain, its discrete filter, slew limit,
   hard limits (the :mod:`..devices.amplifier` equations);
4. the plant in its exact discrete form (first-order hold of the amplifier's output, the
   :mod:`..devices.plant` equations);
5. the signal fed back: the tip displacement plus the topography, and in contact mode the
   deflection cannot go below zero (the tip leaves the surface);
6. the sensor: noise, its discrete filter, range and resolution (:mod:`..devices.sensor`).

Outputs per sample: measured feedback, error, command, tip displacement, true feedback.
"""

from __future__ import annotations

import os
from pathlib import Path


def _cache_dir() -> str:
    """Where numba keeps the compiled loop: ``NUMBA_CACHE_DIR`` if set, else the user's cache.

    Never beside the source: an installed package tree that gains files pip did not install
    outlives an uninstall and shadows the next install of the package.
    """
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return given
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return str(Path(base) / "tube_modal_ros" / "numba")


import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

# numba reads NUMBA_CACHE_DIR once, at its first import (which may have been elsewhere), and
# picks the cache's place when a function is decorated: set before the decorators below.
numba.config.CACHE_DIR = _cache_dir()  # type: ignore[attr-defined]

__all__ = ["COUNTERS", "OUTPUTS", "run_block"]

OUTPUTS = ("measured", "error", "command", "tip_displacement", "feedback")
COUNTERS = (
    "command_limited",
    "windup_held",
    "amplifier_clipped",
    "slew_limited",
    "contact_lost",
    "sensor_saturated",
)


@njit(cache=True, nogil=True, inline="always")
def _sos(sos: np.ndarray, state: np.ndarray, x: float) -> float:
    """Cascade of biquads (b0, b1, b2, a1, a2), transposed direct form II."""
    for i in range(sos.shape[0]):
        y = sos[i, 0] * x + state[i, 0]
        state[i, 0] = sos[i, 1] * x - sos[i, 3] * y + state[i, 1]
        state[i, 1] = sos[i, 2] * x - sos[i, 4] * y
        x = y
    return x


@njit(cache=True, nogil=True, inline="always")
def _tdf2(b: np.ndarray, a: np.ndarray, state: np.ndarray, x: float) -> float:
    """One sample of lfilter(b, a) (a[0] == 1), state as scipy keeps it."""
    order = state.shape[0]
    if order == 0:
        return b[0] * x
    y = b[0] * x + state[0]
    for j in range(order - 1):
        state[j] = b[j + 1] * x - a[j + 1] * y + state[j + 1]
    state[order - 1] = b[order] * x - a[order] * y
    return y


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _tube(
    u: float,
    gains: np.ndarray,
    amp_b: np.ndarray,
    amp_a: np.ndarray,
    amp_state: np.ndarray,
    amp_limits: np.ndarray,
    amp_out: np.ndarray,
    modal: np.ndarray,
    gain_t: np.ndarray,
    direct: np.ndarray,
    modal_state: np.ndarray,
    counters: np.ndarray,
) -> float:
    """One sample of the amplifier channels and the plant: the tip displacement.

    The plant's arrays are laid out mode by mode in rows of one real quantity each, so that
    every step is a loop over the modes in contiguous memory (vectorised): ``modal`` holds
    the rows lam.real, lam.imag, beta.real, beta.imag, residue.real, residue.imag and a
    scratch row for the modal force; ``gain_t`` the modal gains (channels, modes);
    ``modal_state`` the rows of the state's real and imaginary parts."""
    step, v_lo, v_hi = amp_limits[0], amp_limits[1], amp_limits[2]
    channels = gains.shape[0]
    modes = modal.shape[1]
    y = 0.0
    for c in range(channels):
        linear = _tdf2(amp_b[c], amp_a[c], amp_state[c], u * gains[c])
        v = amp_out[c]
        change = linear - v
        if change > step:
            v += step
            counters[3] += 1
        elif change < -step:
            v -= step
            counters[3] += 1
        else:
            v = linear
        if v > v_hi:
            v = v_hi
            counters[2] += 1
        elif v < v_lo:
            v = v_lo
            counters[2] += 1
        amp_out[c] = v
        y += direct[c] * v
    force = modal[6]
    v0 = amp_out[0]
    for i in range(modes):
        force[i] = gain_t[0, i] * v0
    for c in range(1, channels):
        v = amp_out[c]
        for i in range(modes):
            force[i] += gain_t[c, i] * v
    lr, li, br, bi, rr, ri = modal[0], modal[1], modal[2], modal[3], modal[4], modal[5]
    wr, wi = modal_state[0], modal_state[1]
    acc = 0.0
    for i in range(modes):
        a, b = wr[i], wi[i]
        acc += rr[i] * a - ri[i] * b
        wr[i] = lr[i] * a - li[i] * b + br[i] * force[i]
        wi[i] = lr[i] * b + li[i] * a + bi[i] * force[i]
    return y + 2.0 * acc


@njit(cache=True, nogil=True, fastmath=True)
def run_block(
    reference: np.ndarray,
    topography: np.ndarray,
    injection: np.ndarray,
    noise: np.ndarray,
    control: np.ndarray,  # ki_t, kp, cmd_lo, cmd_hi, contact (0/1)
    series_sos: np.ndarray,
    series_state: np.ndarray,
    inner_sos: np.ndarray,
    inner_state: np.ndarray,
    track_sos: np.ndarray,
    track_state: np.ndarray,
    loop_state: np.ndarray,  # integrator, saturation flag (-1, 0, +1)
    delay_line: np.ndarray,
    delay_pos: np.ndarray,  # (1,) int64
    gains: np.ndarray,
    amp_b: np.ndarray,
    amp_a: np.ndarray,
    amp_state: np.ndarray,
    amp_limits: np.ndarray,  # step, low, high
    amp_out: np.ndarray,
    modal: np.ndarray,
    gain_t: np.ndarray,
    direct: np.ndarray,
    modal_state: np.ndarray,
    sensor_b: np.ndarray,
    sensor_a: np.ndarray,
    sensor_state: np.ndarray,
    sensor_limits: np.ndarray,  # range, resolution
    out: np.ndarray,
    counters: np.ndarray,
) -> None:
    n = reference.shape[0]
    ki_t, kp, cmd_lo, cmd_hi = control[0], control[1], control[2], control[3]
    contact = control[4] > 0.5
    s_range, s_res = sensor_limits[0], sensor_limits[1]
    depth = delay_line.shape[0]
    for k in range(n):
        pos = delay_pos[0]
        y_used = delay_line[pos]
        e = reference[k] - y_used
        increment = ki_t * e
        flag = loop_state[1]
        if (flag > 0.5 and increment > 0) or (flag < -0.5 and increment < 0):
            counters[1] += 1
        else:
            loop_state[0] += increment
        tracked = _sos(track_sos, track_state, loop_state[0] + kp * e)
        pre = tracked + _sos(inner_sos, inner_state, y_used)
        u = _sos(series_sos, series_state, pre) + injection[k]
        if u > cmd_hi:
            u = cmd_hi
            loop_state[1] = 1.0
            counters[0] += 1
        elif u < cmd_lo:
            u = cmd_lo
            loop_state[1] = -1.0
            counters[0] += 1
        else:
            loop_state[1] = 0.0
        y = _tube(
            u,
            gains,
            amp_b,
            amp_a,
            amp_state,
            amp_limits,
            amp_out,
            modal,
            gain_t,
            direct,
            modal_state,
            counters,
        )
        fed = y + topography[k]
        if contact and fed < 0.0:
            fed = 0.0
            counters[4] += 1
        m = _tdf2(sensor_b, sensor_a, sensor_state, fed + noise[k])
        if m > s_range:
            m = s_range
            counters[5] += 1
        elif m < -s_range:
            m = -s_range
            counters[5] += 1
        if s_res > 0:
            m = np.round(m / s_res) * s_res
            m = min(max(m, -s_range), s_range)
        delay_line[pos] = m
        delay_pos[0] = (pos + 1) % depth
        out[k, 0] = m
        out[k, 1] = e
        out[k, 2] = u
        out[k, 3] = y
        out[k, 4] = fed

"""Closed-loop sweeps on the bench: tracking, loop gain and margins as measured.

Two periodic multisine experiments on a running :class:`~.loop.ZLoop` (limits inactive at
these levels, checked: a sweep that drove any limit is refused):

- the reference: a multisine added to the reference gives ``T = Y / R`` (reference to the
  measured displacement) and ``E / R`` (reference to error);
- the plant input: a multisine ``w`` added to the command gives the loop gain broken at the
  plant input, ``L = -U_c / U`` with ``U`` the command and ``U_c = U - W`` the controller's
  own part (exact for any loop, noise averaged over periods);
- the topography: a multisine under the tip (a disturbance at the measured output) gives
  disturbance -> error, whose magnitude stays below -3 dB up to ``rejection_hz``: the
  band in which the loop follows a surface.

The figures (:mod:`.figures`) are taken on the measured lines, each with the same
definitions as the design's, so the two can be set side by side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..arrays import Array, Complex
from ..devices.bench import Bench
from ..errors import DeviceError
from ..identification.excitation import multisine
from ..physics.modal import ModalModel
from .controller import Controller
from .figures import LoopFigures, loop_figures
from .loop import ZLoop

__all__ = [
    "ClosedLoopSweep",
    "StepResponse",
    "closed_loop_sweep",
    "margin_uncertainty",
    "measure_moved",
    "shifted_bench",
    "step_response",
]


@dataclass(frozen=True)
class ClosedLoopSweep:
    """Measured closed-loop responses on the multisine lines."""

    frequency_hz: Array
    tracking: Complex  # reference -> measured displacement
    error: Complex  # reference -> error
    loop_gain: Complex  # broken at the plant input
    figures: LoopFigures
    noise: Array  # standard deviation of the loop-gain estimate per line
    disturbance: Complex  # topography (a disturbance at the measured output) -> error
    rejection_hz: float  # lowest frequency where |disturbance -> error| rises above -3 dB
    uncertainty: dict[str, float]  # of the margins: see :func:`margin_uncertainty`


def _spectrum(
    signal: Array, period: int, transient: int, bins: NDArray[np.int64]
) -> tuple[Complex, Array]:
    """Mean spectrum of the steady periods at ``bins`` and the standard deviation of the
    mean across periods."""
    steady = signal[transient * period :].reshape(-1, period)
    spectra = np.fft.rfft(steady, axis=1)[:, bins]
    mean = spectra.mean(axis=0)
    std = (
        spectra.std(axis=0, ddof=1) / math.sqrt(steady.shape[0])
        if steady.shape[0] > 1
        else np.zeros(bins.size)
    )
    return mean, np.abs(std)


def closed_loop_sweep(
    loop: ZLoop,
    *,
    frequency_min_hz: float = 20.0,
    frequency_max_hz: float = 100e3,
    resolution_hz: float = 20.0,
    reference_rms_m: float = 10e-9,
    injection_rms_v: float = 1.0,
    periods: int = 8,
    transient_periods: int = 2,
    mode2_hz: float = math.nan,
) -> ClosedLoopSweep:
    """Measure tracking and loop gain of ``loop`` (from its current state on)."""
    fs = loop.sample_rate_hz
    shape = multisine(
        1,
        sample_rate_hz=fs,
        frequency_min_hz=frequency_min_hz,
        frequency_max_hz=frequency_max_hz,
        resolution_hz=resolution_hz,
        rms_v=1.0,
        periods=periods,
        transient_periods=transient_periods,
    )
    signal = shape.sample_major(0, shape.total_samples)[:, 0]
    period = shape.period_samples
    bins = np.asarray(shape.lines[0], dtype=np.int64)
    f = bins * fs / period
    before = loop.counters.as_dict()
    hold = loop.integrator_v
    out_r = loop.run(reference=reference_rms_m * signal)
    w = injection_rms_v * signal
    out_w = loop.run(injection=w)
    out_h = loop.run(topography=reference_rms_m * signal)
    after = loop.counters.as_dict()
    limited = {
        k: after[k] - before[k]
        for k in ("command_limited", "amplifier_clipped", "slew_limited", "contact_lost")
    }
    if any(limited.values()):
        busy = ", ".join(f"{k} {v}" for k, v in limited.items() if v)
        message = (
            f"closed-loop sweep drove the loop into its limits ({busy}; integrator at "
            f"{hold:.2f} V): lower reference_rms_m or injection_rms_v"
        )
        raise DeviceError(message)
    y, _ = _spectrum(out_r[:, 0], period, transient_periods, bins)
    e, _ = _spectrum(out_r[:, 1], period, transient_periods, bins)
    r, _ = _spectrum(reference_rms_m * signal, period, transient_periods, bins)
    u, u_std = _spectrum(out_w[:, 2], period, transient_periods, bins)
    wf, _ = _spectrum(w, period, transient_periods, bins)
    tracking = y / r
    eh, _ = _spectrum(out_h[:, 1], period, transient_periods, bins)
    disturbance = eh / r
    magnitude = np.abs(disturbance)
    above = np.nonzero(magnitude > 10 ** (-3 / 20))[0]
    rejection = float(f[above[0]]) if above.size else math.inf
    gain = -(u - wf) / u
    noise = np.abs(wf) * u_std / np.abs(u) ** 2
    figures = loop_figures(f, gain, tracking, mode2_hz=mode2_hz, noise=noise)
    uncertainty = margin_uncertainty(f, gain, noise)
    return ClosedLoopSweep(
        f, tracking, e / r, gain, figures, noise, disturbance, rejection, uncertainty
    )


def margin_uncertainty(frequency_hz: Array, loop: Complex, noise: Array) -> dict[str, float]:
    """Two standard deviations of each measured margin, from the noise of the loop gain at
    the line it is read at (the lines :func:`.figures.loop_figures` reads): the modulus
    margin ``2 sigma`` at the least ``|1 + L|``; the phase margin ``2 sigma / |L|`` (rad ->
    deg) at the crossing of least margin; the gain margin ``20 log10(1 + 2 sigma / |L|)`` at
    the crossing of the negative real axis nearest -1."""
    keep = np.asarray(noise) < 0.25 * np.abs(loop)
    lg, sd = loop[keep], np.asarray(noise)[keep]
    out = {"gain_margin_db": 0.0, "phase_margin_deg": 0.0, "modulus_margin": 0.0}
    if lg.size < 2:
        return out
    k = int(np.argmin(np.abs(1 + lg)))
    out["modulus_margin"] = float(2 * sd[k])
    magnitude = np.abs(lg)
    over = magnitude >= 1
    cross = np.nonzero(over[:-1] != over[1:])[0]
    if cross.size:
        pm = 180 - np.abs(np.degrees(np.angle(lg[cross])))
        j = int(cross[np.argmin(pm)])
        out["phase_margin_deg"] = float(np.degrees(2 * max(sd[j], sd[j + 1]) / magnitude[j]))
    im = lg.imag
    axis = np.nonzero((np.signbit(im[:-1]) != np.signbit(im[1:])) & (lg.real[:-1] < 0))[0]
    if axis.size:
        j = int(axis[np.argmax(np.abs(lg[axis]))])
        out["gain_margin_db"] = float(20 * math.log10(1 + 2 * sd[j] / magnitude[j]))
    return out


@dataclass(frozen=True)
class MovedMeasurement:
    """A controller measured on the bench as it is and with its modes moved."""

    nominal: ClosedLoopSweep
    moved: tuple[tuple[str, ClosedLoopSweep], ...]
    worst: LoopFigures  # each figure at its worst over the moved benches (margins: least)
    uncertainty: dict[str, float]  # the largest over the moved benches


def worst_of(figures: list[LoopFigures]) -> LoopFigures:
    """Each figure at its worst: least margins, crossover and -3/-6 dB points, most peaking
    and loop gain at mode 2."""

    def least(name: str) -> float:
        values = [getattr(f, name) for f in figures if math.isfinite(getattr(f, name))]
        return min(values) if values else math.nan

    def most(name: str) -> float:
        values = [getattr(f, name) for f in figures if math.isfinite(getattr(f, name))]
        return max(values) if values else math.nan

    return LoopFigures(
        crossover_hz=least("crossover_hz"),
        phase_margin_deg=min(f.phase_margin_deg for f in figures),
        gain_margin_db=min(f.gain_margin_db for f in figures),
        modulus_margin=min(f.modulus_margin for f in figures),
        minus3_hz=least("minus3_hz"),
        minus6_hz=least("minus6_hz"),
        peaking_db=most("peaking_db"),
        mode2_loop_gain_db=most("mode2_loop_gain_db"),
    )


def measure_moved(
    bench: Bench,
    gains: Array,
    controller: Controller,
    binding_mode_hz: float,
    *,
    shift: float = 0.01,
    mode2_hz: float = math.nan,
) -> MovedMeasurement:
    """Close ``controller`` on ``bench`` and measure it (a closed-loop sweep after 50 ms),
    then on four benches like it: every mode moved ``+shift`` and ``-shift`` together, and
    the mode nearest ``binding_mode_hz`` alone moved by each (the definition of a moved mode
    the design certifies: :func:`shifted_bench`)."""

    def sweep(on: Bench) -> ClosedLoopSweep:
        on.reset()
        loop = ZLoop(on, gains, controller)
        loop.run(samples=int(0.05 * on.sample_rate_hz))
        return closed_loop_sweep(loop, mode2_hz=mode2_hz)

    nominal = sweep(bench)
    mode = nearest_mode(bench, binding_mode_hz)
    f0 = float(np.sort(bench.model.natural_frequency_hz)[mode - 1])
    moved: list[tuple[str, ClosedLoopSweep]] = []
    for sign in (1, -1):
        moved.append(
            (f"all modes {sign * shift:+.1%}", sweep(shifted_bench(bench, 1 + sign * shift)))
        )
    for sign in (1, -1):
        label = f"mode {mode} ({f0 / 1e3:.1f} kHz) {sign * shift:+.1%}"
        moved.append((label, sweep(modified_bench(bench, mode, frequency=1 + sign * shift))))
    bench.reset()
    worst = worst_of([m.figures for _, m in moved])
    uncertainty = {k: max(m.uncertainty[k] for _, m in moved) for k in moved[0][1].uncertainty}
    return MovedMeasurement(nominal, tuple(moved), worst, uncertainty)


def nearest_mode(bench: Bench, frequency_hz: float) -> int:
    """The bench's mode (1-based, in frequency order) nearest ``frequency_hz``."""
    f = np.sort(bench.model.natural_frequency_hz)
    if not math.isfinite(frequency_hz):
        return 1
    return int(np.argmin(np.abs(f / frequency_hz - 1))) + 1


def shifted_bench(bench: Bench, factor: float) -> Bench:
    """A bench like ``bench`` with every mode moved by ``factor``: its natural frequency
    times ``factor``, its damping ratio and its static contribution kept (modal gains times
    ``factor**2``: a change of modal mass), the definition :mod:`.design` certifies."""
    model: ModalModel = bench.model
    moved = replace(
        model,
        natural_frequency_hz=model.natural_frequency_hz * factor,
        modal_gain=model.modal_gain * factor**2,
    )
    return Bench(moved, bench.amplifier.config, bench.sensor.config)


@dataclass(frozen=True)
class StepResponse:
    """The loop's answer to a topography step (the error after the step)."""

    overshoot: float  # largest excursion past the new level, over the step
    settling_s: float  # time until the error stays within the band
    band: float  # the settling band, fraction of the step


def step_response(
    loop: ZLoop, step_m: float = 20e-9, *, duration_s: float = 0.01, band: float = 0.05
) -> StepResponse:
    """Settle the loop, put a topography step of ``step_m`` under it and time the error's
    decay: settling time to within ``band`` of the step, and the overshoot (ringing). The
    error is read through a 10 us moving mean, so that the sensor's noise alone (0.7 nm per
    sample at the default density) does not count as unsettled."""
    fs = loop.sample_rate_hz
    settle = int(0.005 * fs)
    loop.run(samples=settle)
    n = int(duration_s * fs)
    out = loop.run(topography=np.full(n, step_m))
    window = max(1, round(10e-6 * fs))
    raw = out[:, 1] / -step_m  # 1 right after the step, 0 when tracked
    error = np.convolve(raw, np.ones(window) / window)[: raw.size]
    outside = np.nonzero(np.abs(error) > band)[0]
    settling = (outside[-1] + 1) / fs if outside.size else 0.0
    if outside.size and outside[-1] == n - 1:
        settling = math.inf
    overshoot = float(max(0.0, -error.min()))
    return StepResponse(overshoot, float(settling), band)


def modified_bench(
    bench: Bench, mode: int, *, frequency: float = 1.0, damping: float = 1.0
) -> Bench:
    """A bench like ``bench`` with one mode (1-based, in frequency order) moved: its natural
    frequency times ``frequency`` (static contribution kept) and its damping ratio times
    ``damping``; the other modes as they are."""
    model: ModalModel = bench.model
    order = np.argsort(model.natural_frequency_hz)
    k = int(order[mode - 1])
    f = model.natural_frequency_hz.copy()
    zeta = model.damping_ratio.copy()
    gain = model.modal_gain.copy()
    f[k] *= frequency
    zeta[k] *= damping
    gain[k] *= frequency**2
    moved = replace(model, natural_frequency_hz=f, damping_ratio=zeta, modal_gain=gain)
    return Bench(moved, bench.amplifier.config, bench.sensor.config)

"""The closed z loop on the bench, sample by sample, as one device.

:class:`ZLoop` takes the bench's own parts (the amplifier's channel filters, gains, slew and
limits; the plant's exact discrete modal system; the sensor's filter, noise stream, range and
resolution) and a :class:`~.controller.Controller`, and runs them in the compiled sample loop
of :mod:`.kernel`. Its inputs per sample are the reference, the topography under the tip and
an injection at the plant input (a test signal); its outputs are those of
:data:`.kernel.OUTPUTS`. With the controller's gains at zero the loop is the open bench: the
same numbers as :class:`~..devices.bench.Bench` for the same drive (a test holds it to that).

In contact mode the fed-back signal is the cantilever deflection ``z + h`` (tip displacement
plus topography), which cannot go below zero: where the tube pulls the tip off the surface
the deflection is zero and the sample counts as out of contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array, Complex
from ..devices.bench import Bench
from ..devices.device import Device
from ..errors import DeviceError
from .controller import Controller
from .kernel import COUNTERS, OUTPUTS, run_block

__all__ = ["LoopCounters", "ZLoop", "command_range", "steady_state"]


def steady_state(sos: Array, value: float) -> Array:
    """The states (transposed direct form II) of the biquad cascade ``sos`` with ``value``
    at its input for ever: the filter then starts without a bump."""
    state = np.zeros((sos.shape[0], 2))
    x = float(value)
    for i, (b0, b1, b2, a1, a2) in enumerate(sos):
        y = x * (b0 + b1 + b2) / (1 + a1 + a2)
        state[i, 1] = b2 * x - a2 * y
        state[i, 0] = b1 * x - a1 * y + state[i, 1]
        x = y
    return state


def command_range(bench: Bench, gains: Array) -> tuple[float, float]:
    """The command range (V) over which every channel stays inside its hard limits."""
    cfg = bench.amplifier.config
    low, high = -np.inf, np.inf
    for g in gains:
        reach = g * cfg.gain_v_per_v
        if reach == 0:
            continue
        ends = sorted((cfg.limit_low_v / reach, cfg.limit_high_v / reach))
        low, high = max(low, ends[0]), min(high, ends[1])
    if not low < high:
        message = "the section gains leave no command range inside the amplifier limits"
        raise DeviceError(message)
    return float(low), float(high)


@dataclass(frozen=True)
class LoopCounters:
    """Samples of a stream with each limit or fault active."""

    command_limited: int
    windup_held: int
    amplifier_clipped: int
    slew_limited: int
    contact_lost: int
    sensor_saturated: int

    def as_dict(self) -> dict[str, int]:
        """Name -> count."""
        return {name: int(getattr(self, name)) for name in COUNTERS}


class ZLoop(Device):
    """Controller, amplifier, tube and sensor in one sample-synchronous loop.

    Parameters
    ----------
    bench
        The bench whose parts the loop runs (its amplifier, plant and sensor settings).
    gains
        Section (channel) gains: the command times each is a channel's input.
    controller
        The z controller (its sample rate must be the bench's).
    contact
        Feed back the deflection of a tip in contact (clamped at zero) instead of the plain
        sum of tip displacement and topography.
    """

    def __init__(
        self,
        bench: Bench,
        gains: ArrayLike,
        controller: Controller,
        *,
        contact: bool = False,
    ) -> None:
        super().__init__(
            "z_loop", bench.sample_rate_hz, ("reference", "topography", "injection"), OUTPUTS
        )
        g = bench.amplifier.check_gains(gains)
        if abs(controller.sample_rate_hz - bench.sample_rate_hz) > 1e-9 * bench.sample_rate_hz:
            message = (
                f"controller sample rate {controller.sample_rate_hz:g} Hz differs from the "
                f"bench's {bench.sample_rate_hz:g} Hz"
            )
            raise DeviceError(message)
        self.bench = bench
        self.gains = g
        self.contact = bool(contact)
        self.command_range_v = command_range(bench, g)
        amp = bench.amplifier
        filters = [chain[0] for chain in amp.filters]
        order = max(max(f.a.size, f.b.size) for f in filters) - 1
        self._amp_b = np.zeros((len(filters), order + 1))
        self._amp_a = np.zeros((len(filters), order + 1))
        for k, f in enumerate(filters):
            self._amp_b[k, : f.b.size] = f.b
            self._amp_a[k, : f.a.size] = f.a
        cfg = amp.config
        self._amp_limits = np.array([cfg.max_step_v, cfg.limit_low_v, cfg.limit_high_v])
        plant = bench.plant
        lam, beta, residues = plant.lam, plant.beta, plant.residues
        self._modal = np.ascontiguousarray(
            np.stack(
                [
                    lam.real,
                    lam.imag,
                    beta.real,
                    beta.imag,
                    residues.real,
                    residues.imag,
                    np.zeros(lam.size),
                ]
            )
        )
        self._gain_t = np.ascontiguousarray(np.asarray(plant.b).T)
        self._direct = np.ascontiguousarray(plant.d)
        sensor = bench.sensor
        order_s = max(sensor.filter.a.size, sensor.filter.b.size) - 1
        self._sensor_b = np.zeros(order_s + 1)
        self._sensor_a = np.zeros(order_s + 1)
        self._sensor_b[: sensor.filter.b.size] = sensor.filter.b
        self._sensor_a[: sensor.filter.a.size] = sensor.filter.a
        self._sensor_limits = np.array([sensor.config.range_m, sensor.config.resolution_m])
        self._order = (order, order_s, plant.lam.size)
        self.controller = controller
        self.delay_line: Array = np.zeros(controller.delay_samples)
        self.delay_pos = np.zeros(1, dtype=np.int64)
        self._zero_state()

    # configuration -------------------------------------------------------------------------
    def set_controller(self, controller: Controller) -> None:
        """Change the controller in a running loop: the integrator keeps its value (no bump)
        and the filters of the new controller start at rest."""
        if abs(controller.sample_rate_hz - self.sample_rate_hz) > 1e-9 * self.sample_rate_hz:
            message = f"controller sample rate {controller.sample_rate_hz:g} Hz is not the loop's"
            raise DeviceError(message)
        old_delay = self.controller.delay_samples
        self.controller = controller
        self._controller_arrays()
        self.track_state = steady_state(self._track, self.integrator_v)
        if controller.delay_samples != old_delay:
            last = self.delay_line[(self.delay_pos[0] - 1) % old_delay]
            self.delay_line = np.full(controller.delay_samples, last)
            self.delay_pos = np.zeros(1, dtype=np.int64)

    def _controller_arrays(self) -> None:
        c = self.controller
        low, high = self.command_range_v
        self._control = np.array([c.ki_t, c.sign * c.kp, low, high, float(self.contact)])
        self._series = np.ascontiguousarray(c.series_sos())
        self._inner = np.ascontiguousarray(c.inner_sos())
        self._track = np.ascontiguousarray(c.track_sos())
        self.series_state = np.zeros((self._series.shape[0], 2))
        self.inner_state = np.zeros((self._inner.shape[0], 2))
        self.track_state = np.zeros((self._track.shape[0], 2))

    def _zero_state(self) -> None:
        order, order_s, modes = self._order
        channels = self.gains.size
        self._controller_arrays()
        low, high = self.command_range_v
        self.loop_state = np.array([min(max(0.0, low), high), 0.0])
        self.track_state = steady_state(self._track, self.loop_state[0])
        self.delay_line = np.zeros(self.controller.delay_samples)
        self.delay_pos = np.zeros(1, dtype=np.int64)
        self.amp_state = np.zeros((channels, order))
        cfg = self.bench.amplifier.config
        self.amp_out = np.full(channels, min(max(0.0, cfg.limit_low_v), cfg.limit_high_v))
        self.modal_state = np.zeros((2, modes))  # real and imaginary parts
        self.sensor_state = np.zeros(order_s)
        self._rng = np.random.default_rng(self.bench.sensor.config.seed)
        self._counters = np.zeros(len(COUNTERS), dtype=np.int64)

    @property
    def counters(self) -> LoopCounters:
        """Counts since the start of the stream."""
        return LoopCounters(*(int(v) for v in self._counters))

    def hold_integrator(self, value_v: float) -> None:
        """Set the integrator (V of command), clamped to the command range: with the
        controller's gains at zero the command stays there."""
        low, high = self.command_range_v
        self.loop_state[0] = min(max(float(value_v), low), high)
        self.track_state = steady_state(self._track, self.loop_state[0])

    @property
    def integrator_v(self) -> float:
        """The integrator's value (V of command)."""
        return float(self.loop_state[0])

    # streaming -----------------------------------------------------------------------------
    def _process(self, x: Array) -> Array:
        n = x.shape[0]
        cfg = self.bench.sensor.config
        noise: Array = np.zeros(n)
        if cfg.noise_density_m_rthz > 0:
            noise = np.asarray(cfg.noise_std_m * self._rng.standard_normal(n))
        out = np.empty((n, len(OUTPUTS)))
        run_block(
            np.ascontiguousarray(x[:, 0]),
            np.ascontiguousarray(x[:, 1]),
            np.ascontiguousarray(x[:, 2]),
            noise,
            self._control,
            self._series,
            self.series_state,
            self._inner,
            self.inner_state,
            self._track,
            self.track_state,
            self.loop_state,
            self.delay_line,
            self.delay_pos,
            self.gains,
            self._amp_b,
            self._amp_a,
            self.amp_state,
            self._amp_limits,
            self.amp_out,
            self._modal,
            self._gain_t,
            self._direct,
            self.modal_state,
            self._sensor_b,
            self._sensor_a,
            self.sensor_state,
            self._sensor_limits,
            out,
            self._counters,
        )
        return out

    def _reset(self) -> None:
        self._zero_state()

    def run(
        self,
        reference: ArrayLike | None = None,
        topography: ArrayLike | None = None,
        injection: ArrayLike | None = None,
        *,
        samples: int | None = None,
    ) -> Array:
        """Run whole signals (each ``(n,)`` or ``None`` for zeros) from the next sample on."""
        given = [
            np.asarray(s, dtype=float).reshape(-1)
            for s in (reference, topography, injection)
            if s is not None
        ]
        n = samples if samples is not None else (given[0].size if given else 0)
        columns = []
        for signal in (reference, topography, injection):
            column = np.zeros(n) if signal is None else np.asarray(signal, dtype=float).reshape(-1)
            if column.size != n:
                message = f"z_loop: signals of {column.size} and {n} samples"
                raise DeviceError(message)
            columns.append(column)
        return self.process(self.next_sample or 0, np.stack(columns, axis=1))

    # analysis ------------------------------------------------------------------------------
    def plant_response(self, frequency_hz: ArrayLike) -> Complex:
        """Small-signal command -> measurement of the bench with these gains (exact)."""
        h = self.bench.frequency_response(frequency_hz)[0]
        return self.gains @ h

    def frequency_response(self, frequency_hz: ArrayLike) -> Complex:
        """Small-signal closed loop (limits inactive), ``h[output, input, f]`` for the
        measured output from the reference and the topography (contact off)."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        p = self.plant_response(f)
        sensor = self.bench.sensor.frequency_response(f)[0, 0]
        loop = self.controller.loop_gain(p, f)
        out = np.zeros((len(OUTPUTS), 3, f.size), dtype=complex)
        out[0, 0] = self.controller.tracking(p, f)
        out[0, 1] = sensor / (1 + loop)
        return out

"""Multi-channel piezo amplifier: gains, bandwidth, phase mismatch, hard limits, slew rate.

Each channel (one per section or group of sections) computes

    v_out = clip(slew(F_k(G * v_in)), v_low, v_high)

where ``G`` is the amplifier gain (V/V), ``F_k`` the channel's linear dynamics (a first- or
second-order Butterworth low-pass of its own bandwidth, times an optional all-pass that lags
the channel by a given phase at a reference frequency, the small channel-to-channel phase
differences the paper blames for imperfect mode suppression), ``slew`` limits the change per
sample to the slew rate and ``clip`` holds the hard output limits. Because the previous
output lies inside the limits, clipping after the slew limiter never creates a step larger
than the slew rate: both bounds hold for every input.

The amplifier is a :class:`~.device.Device` with one input per channel; the inputs for one
command multiplied by the section gains are :meth:`Amplifier.drives` of it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import Array
from ..errors import DeviceError
from .device import Device
from .streams import DiscreteFilter, allpass_lag, butterworth, check_finite

__all__ = ["Amplifier", "AmplifierConfig"]


def _per_channel(name: str, value: float | Sequence[float], channels: int) -> tuple[float, ...]:
    values = (value,) * channels if isinstance(value, (int, float)) else tuple(value)
    if len(values) != channels:
        message = f"{name} needs {channels} values (one per channel), got {len(values)}"
        raise DeviceError(message)
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class AmplifierConfig:
    """Settings of an amplifier; the hard limits cannot be changed once it runs.

    Attributes
    ----------
    channels
        Number of output channels.
    sample_rate_hz
        Sample rate of input and output streams.
    gain_v_per_v
        Amplifier gain.
    bandwidth_hz, filter_order
        -3 dB bandwidth of each channel and the order (1 or 2) of its Butterworth response.
    phase_mismatch_deg, phase_reference_hz
        Extra phase lag of each channel at the reference frequency (all-pass, unit gain).
    limit_low_v, limit_high_v
        Hard output limits.
    slew_rate_v_per_us
        Largest output change per microsecond.
    channel_names
        Labels used in errors and reports.
    """

    channels: int = 5
    sample_rate_hz: float = 1e6
    gain_v_per_v: float = 1.0
    bandwidth_hz: float | tuple[float, ...] = 300e3
    filter_order: int = 1
    phase_mismatch_deg: float | tuple[float, ...] = 0.0
    phase_reference_hz: float = 50e3
    limit_low_v: float = -30.0
    limit_high_v: float = 130.0
    slew_rate_v_per_us: float = 10.0
    channel_names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.channels, int) or self.channels < 1:
            message = f"channels must be an integer >= 1, got {self.channels!r}"
            raise DeviceError(message)
        if not (math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            message = f"sample_rate_hz must be > 0, got {self.sample_rate_hz!r}"
            raise DeviceError(message)
        if not (math.isfinite(self.gain_v_per_v) and self.gain_v_per_v > 0):
            message = f"gain_v_per_v must be > 0, got {self.gain_v_per_v!r}"
            raise DeviceError(message)
        if not self.limit_low_v < self.limit_high_v:
            message = (
                f"limit_low_v ({self.limit_low_v}) must be below limit_high_v "
                f"({self.limit_high_v})"
            )
            raise DeviceError(message)
        if not (math.isfinite(self.slew_rate_v_per_us) and self.slew_rate_v_per_us > 0):
            message = f"slew_rate_v_per_us must be > 0, got {self.slew_rate_v_per_us!r}"
            raise DeviceError(message)
        for bandwidth in _per_channel("bandwidth_hz", self.bandwidth_hz, self.channels):
            if not 0 < bandwidth < self.sample_rate_hz / 2:
                message = (
                    f"bandwidth_hz {bandwidth!r} is outside the allowed range "
                    f"(0, {self.sample_rate_hz / 2:g}) (below Nyquist)"
                )
                raise DeviceError(message)
        for lag in _per_channel("phase_mismatch_deg", self.phase_mismatch_deg, self.channels):
            if not 0 <= lag < 90:
                message = f"phase_mismatch_deg {lag!r} is outside the allowed range [0, 90)"
                raise DeviceError(message)
        if self.channel_names and len(self.channel_names) != self.channels:
            message = f"channel_names needs {self.channels} names"
            raise DeviceError(message)

    @property
    def names(self) -> tuple[str, ...]:
        """Channel labels."""
        return self.channel_names or tuple(f"channel_{k}" for k in range(1, self.channels + 1))

    @property
    def max_step_v(self) -> float:
        """Largest output change per sample."""
        return self.slew_rate_v_per_us * 1e6 / self.sample_rate_hz

    def channel_filters(self, channel: int) -> list[DiscreteFilter]:
        """Discrete linear dynamics of one channel: gain and Butterworth (ZOH), then the
        all-pass of its phase mismatch (exact lag at ``phase_reference_hz``)."""
        bandwidth = _per_channel("bandwidth_hz", self.bandwidth_hz, self.channels)[channel]
        lag = _per_channel("phase_mismatch_deg", self.phase_mismatch_deg, self.channels)[channel]
        num, den = butterworth(bandwidth, self.filter_order)
        filters = [DiscreteFilter(num * self.gain_v_per_v, den, self.sample_rate_hz)]
        if lag > 0:
            b, a = allpass_lag(lag, self.phase_reference_hz, self.sample_rate_hz)
            filters.append(DiscreteFilter(b, a, self.sample_rate_hz, discrete=True))
        return filters


def _cascade(stages: list[DiscreteFilter]) -> DiscreteFilter:
    """One discrete filter equal to ``stages`` in series."""
    if len(stages) == 1:
        return stages[0]
    b, a = np.ones(1), np.ones(1)
    for stage in stages:
        b, a = np.convolve(b, stage.b), np.convolve(a, stage.a)  # in powers of z^-1
    return DiscreteFilter(b, a, stages[0].sample_rate_hz, discrete=True)


class Amplifier(Device):
    """Streaming amplifier with carried filter states, limits and counters: one input and
    one output per channel."""

    def __init__(self, config: AmplifierConfig, gains: ArrayLike | None = None) -> None:
        super().__init__("amplifier", config.sample_rate_hz, config.names, config.names)
        self.config = config
        # Each channel's stages run as one filter (their product): one pass per channel.
        self.filters = [[_cascade(config.channel_filters(k))] for k in range(config.channels)]
        self.gains = np.ones(config.channels)
        self.command_v = 0.0  # the common command in force: its last sample, 0 at rest
        if gains is not None:
            self.set_gains(gains)
        self.output_v = np.clip(np.zeros(config.channels), config.limit_low_v, config.limit_high_v)
        self.clipped_samples = np.zeros(config.channels, dtype=np.int64)
        self.slew_limited_samples = np.zeros(config.channels, dtype=np.int64)

    # gains ------------------------------------------------------------------------------
    def check_gains(
        self, gains: ArrayLike, command_range_v: float = 0.0, command_v: float = 0.0
    ) -> Array:
        """Validated gains; refuse (nothing changed) wrong length, non-finite values, or
        gains whose steady output for a command of +-``command_range_v``, or for the command
        ``command_v`` in force (the last sample of the common command), leaves the limits."""
        g = np.asarray(gains, dtype=float).reshape(-1)
        if g.shape != (self.config.channels,):
            message = f"gains must have {self.config.channels} entries, got {g.size}"
            raise DeviceError(message)
        bad = np.nonzero(~np.isfinite(g))[0]
        if bad.size:
            message = (
                f"gain of {self.config.names[bad[0]]} is {float(g[bad[0]])!r}; must be finite"
            )
            raise DeviceError(message)
        if command_range_v > 0:
            with np.errstate(over="ignore"):  # a gain of 1e308 reaches inf V: refused below
                reach = np.abs(g) * self.config.gain_v_per_v * command_range_v
            over = np.nonzero(
                (reach > self.config.limit_high_v) | (-reach < self.config.limit_low_v)
            )[0]
            if over.size:
                k = over[0]
                message = (
                    f"gain {float(g[k])!r} of {self.config.names[k]} would drive "
                    f"+-{reach[k]:.1f} V for a +-{command_range_v:g} V command, past the hard "
                    f"limits [{self.config.limit_low_v}, {self.config.limit_high_v}] V"
                )
                raise DeviceError(message)
        with np.errstate(over="ignore", invalid="ignore"):
            now = g * self.config.gain_v_per_v * command_v
        over = np.nonzero((now > self.config.limit_high_v) | (now < self.config.limit_low_v))[0]
        if over.size:
            k = over[0]
            message = (
                f"gain {float(g[k])!r} of {self.config.names[k]} would drive {now[k]:.1f} V at "
                f"the command in force, {command_v:g} V, past the hard limits "
                f"[{self.config.limit_low_v}, {self.config.limit_high_v}] V"
            )
            raise DeviceError(message)
        return g

    def set_gains(self, gains: ArrayLike, command_range_v: float = 0.0) -> None:
        """Set the section gains used by :meth:`command` (validated first)."""
        self.gains = self.check_gains(gains, command_range_v)

    # streaming --------------------------------------------------------------------------
    def drives(self, command_v: ArrayLike, first_sample: int = 0) -> Array:
        """The channels' inputs for one command ``(n,)``: ``gain_k * command``, (n, channels)."""
        u = np.asarray(command_v, dtype=float).reshape(-1)
        check_finite(u[None, :], first_sample, "amplifier", ("command",))
        if u.size:
            self.command_v = float(u[-1])
        return u[:, None] * self.gains[None, :]

    def _process(self, x: Array) -> Array:
        # Channel rows contiguous: the filters and the limit checks run on contiguous memory.
        rows = np.ascontiguousarray(x.T)
        linear = np.empty(rows.shape)
        for k, chain in enumerate(self.filters):
            row = rows[k]
            for stage in chain:
                row = stage.process(row)
            linear[k] = row
        return self._limit(linear).T

    def _limit(self, linear: Array) -> Array:
        cfg = self.config
        step = cfg.max_step_v
        previous = self.output_v.copy()
        if not linear.shape[1]:
            return linear
        # Fast path: where no sample needs limiting, the output is the linear signal.
        low, high = linear.min(axis=1), linear.max(axis=1)
        inside = (low >= cfg.limit_low_v) & (high <= cfg.limit_high_v)
        quiet = inside & (np.abs(linear[:, 0] - previous) <= step)
        # No step within a row exceeds its span; only rows spanning more need the steps.
        for k in np.nonzero(quiet & (high - low > step))[0].tolist():
            quiet[k] = np.abs(np.diff(linear[k])).max() <= step
        if quiet.all():
            self.output_v = linear[:, -1].copy()
            return linear
        out = linear.copy()
        for k in range(cfg.channels):
            if quiet[k]:
                continue
            y = previous[k]
            row = linear[k]
            for i in range(row.size):
                target = row[i]
                change = target - y
                if change > step:
                    y += step
                    self.slew_limited_samples[k] += 1
                elif change < -step:
                    y -= step
                    self.slew_limited_samples[k] += 1
                else:
                    y = target
                if y > cfg.limit_high_v:
                    y = cfg.limit_high_v
                    self.clipped_samples[k] += 1
                elif y < cfg.limit_low_v:
                    y = cfg.limit_low_v
                    self.clipped_samples[k] += 1
                out[k, i] = y
        self.output_v = out[:, -1].copy() if out.shape[1] else previous
        return out

    def _reset(self) -> None:
        """Zero the filters, the output and the counters."""
        for chain in self.filters:
            for stage in chain:
                stage.reset()
        self.output_v = np.clip(
            np.zeros(self.config.channels), self.config.limit_low_v, self.config.limit_high_v
        )
        self.clipped_samples[:] = 0
        self.slew_limited_samples[:] = 0
        self.command_v = 0.0

    def frequency_response(self, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
        """Small-signal response (limits inactive), ``h[channel, channel, n_freq]``: each
        channel drives its own output only."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        out = np.zeros((self.config.channels, self.config.channels, f.size), dtype=complex)
        for k, chain in enumerate(self.filters):
            out[k, k] = 1.0
            for stage in chain:
                out[k, k] *= stage.frequency_response(f)
        return out

"""Capacitive displacement sensor: bandwidth, noise, range and resolution.

The measured signal is ``quantise(clip(F(x + n)))``: white displacement noise ``n`` of the
given density (m/sqrt(Hz), drawn from a seeded generator so a run is reproducible and any
split into blocks draws the same numbers) is added to the true displacement ``x``, shaped by
the sensor response ``F`` (a second-order Butterworth low-pass of 100 kHz by default, as a
MicroSense-type probe, discretised with the displacement linear between samples), held in
the measuring range and rounded to the resolution. Samples
outside the range are counted and flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import Array
from ..errors import DeviceError
from .device import Device
from .streams import DiscreteFilter, butterworth

__all__ = ["Sensor", "SensorConfig"]


@dataclass(frozen=True)
class SensorConfig:
    """Settings of the capacitive sensor.

    Attributes
    ----------
    sample_rate_hz
        Sample rate of input and output.
    bandwidth_hz, filter_order
        -3 dB bandwidth and Butterworth order (1 or 2).
    noise_density_m_rthz
        Displacement noise density, in m/sqrt(Hz); 0 turns noise off.
    range_m
        Measuring range +-range_m.
    resolution_m
        Quantisation step; 0 for none.
    seed
        Seed of the noise generator.
    """

    sample_rate_hz: float = 1e6
    bandwidth_hz: float = 100e3
    filter_order: int = 2
    noise_density_m_rthz: float = 1e-12
    range_m: float = 50e-6
    resolution_m: float = 1e-13
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            message = f"sample_rate_hz must be > 0, got {self.sample_rate_hz!r}"
            raise DeviceError(message)
        if not 0 < self.bandwidth_hz < self.sample_rate_hz / 2:
            message = (
                f"bandwidth_hz {self.bandwidth_hz!r} is outside the allowed range "
                f"(0, {self.sample_rate_hz / 2:g})"
            )
            raise DeviceError(message)
        for name in ("noise_density_m_rthz", "resolution_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                message = f"{name} must be >= 0, got {value!r}"
                raise DeviceError(message)
        if not (math.isfinite(self.range_m) and self.range_m > 0):
            message = f"range_m must be > 0, got {self.range_m!r}"
            raise DeviceError(message)

    @property
    def noise_std_m(self) -> float:
        """Standard deviation of the white noise per sample (density over fs / 2)."""
        return self.noise_density_m_rthz * math.sqrt(self.sample_rate_hz / 2)


class Sensor(Device):
    """Streaming sensor with carried filter state and a reproducible noise stream."""

    def __init__(self, config: SensorConfig) -> None:
        super().__init__(
            "sensor", config.sample_rate_hz, ("displacement",), ("measured_displacement",)
        )
        self.config = config
        # The displacement is a continuous signal: linear between samples (first-order hold).
        self.filter = DiscreteFilter(
            *butterworth(config.bandwidth_hz, config.filter_order),
            config.sample_rate_hz,
            hold="foh",
        )
        self._rng = np.random.default_rng(config.seed)
        self.saturated_samples = 0  # in this stream
        self.last_saturated_samples = 0  # in the last block

    def _process(self, x: Array) -> Array:
        cfg = self.config
        true = x[:, 0]
        if cfg.noise_density_m_rthz > 0:
            true = true + cfg.noise_std_m * self._rng.standard_normal(true.size)
        y = self.filter.process(true)
        outside = np.abs(y) > cfg.range_m
        y = np.clip(y, -cfg.range_m, cfg.range_m)
        if cfg.resolution_m > 0:
            y = np.clip(
                np.round(y / cfg.resolution_m) * cfg.resolution_m, -cfg.range_m, cfg.range_m
            )
        self.last_saturated_samples = int(outside.sum())
        self.saturated_samples += self.last_saturated_samples
        return y[:, None]

    def _reset(self) -> None:
        """Zero the filter, restart the noise stream."""
        self.filter.reset()
        self._rng = np.random.default_rng(self.config.seed)
        self.saturated_samples = 0
        self.last_saturated_samples = 0

    def reseed(self, *key: int) -> None:
        """Draw the noise from the config's seed and ``key`` from now on: another
        reproducible realisation (a capture of a frame instrument each its own)."""
        self._rng = np.random.default_rng((self.config.seed, *key))

    def frequency_response(self, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
        """Response of the sensor's discrete filter, ``h[1, 1, n_freq]``."""
        return self.filter.frequency_response(frequency_hz)[None, None, :]

"""What the Red Pitaya frame driver and the nodes on it share: the boards' numbers, the board
addresses, the DAC grid, where a period's burst starts (:func:`frame_phase`), the loopback's
reference, :class:`Frame` and the frame driver's own errors."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..arrays import Array
from .base import InstrumentError, SettingRefusedError

__all__ = [
    "ADC_HZ",
    "DAC_STEP",
    "DECIMATION_FACTORS",
    "FRAME",
    "PORT",
    "Frame",
    "SynchronisationError",
    "TriggerTimeoutError",
    "dac_grid",
    "frame_phase",
    "parse_addresses",
    "reference_bins",
    "reference_period",
]

ADC_HZ = 125e6
FRAME = 16384
DAC_STEP = 2.0**-13  # 14-bit DAC over +-1 V
PORT = 5000
DECIMATION_FACTORS = (1, 2, 4, 8, *range(16, 65537))


class SynchronisationError(InstrumentError):
    """A board's outputs are not on board 0's clock or trigger (the loopback shows it)."""


class TriggerTimeoutError(InstrumentError):
    """A capture's trigger never fired, or its buffer never filled."""


def parse_addresses(text: str | Sequence[str]) -> list[tuple[str, int]]:
    """``host[:port]`` per board (comma-separated, or a sequence) as (host, port)."""
    items = [t.strip() for t in text.split(",")] if isinstance(text, str) else list(text)
    out = []
    for item in items:
        if not item:
            message = f"an empty board address in {text!r}: give host or host:port per board"
            raise SettingRefusedError(message)
        host, sep, port = item.rpartition(":")
        if not sep:
            host, port = item, str(PORT)
        if not port.isdigit() or not 0 < int(port) < 65536:
            message = f"board address {item!r}: the port must be 1..65535"
            raise SettingRefusedError(message)
        out.append((host, int(port)))
    if not 1 <= len(out) <= 3:
        message = f"a rack has 1 to 3 boards, got {len(out)} addresses ({text!r})"
        raise SettingRefusedError(message)
    return out


def dac_grid(volts: Array) -> Array:
    """Volts on the boards' 14-bit DAC grid (what a board plays of them)."""
    grid = np.round(np.asarray(volts, dtype=float) / DAC_STEP) * DAC_STEP
    return np.clip(grid, -1.0, 1.0 - DAC_STEP)


def frame_phase(period_v: Array) -> int:
    """The sample of a period (channels, N) where every channel is nearest 0 V: where the
    boards start and end their bursts."""
    return int(np.argmin(np.abs(np.asarray(period_v, dtype=float)).max(axis=0)))


def reference_bins(samples: int) -> NDArray[np.int64]:
    """The DFT bins of the loopback's reference: every bin up to a quarter of the rate."""
    return np.arange(1, samples // 4)


def reference_period(samples: int) -> Array:
    """The loopback's reference: a random-phase multisine on :func:`reference_bins`, 0.12 V
    rms (room to start it at 0 V anywhere), on the DAC grid (a fixed seed: the same on every
    run)."""
    rng = np.random.default_rng(20260)
    spectrum = np.zeros(samples // 2 + 1, dtype=complex)
    bins = reference_bins(samples)
    spectrum[bins] = np.exp(1j * rng.uniform(-math.pi, math.pi, bins.size))
    wave = np.fft.irfft(spectrum, samples)
    return dac_grid(wave * 0.12 / np.sqrt(np.mean(wave**2)))


@dataclass(frozen=True)
class Frame:
    """One capture.

    Attributes
    ----------
    index
        Capture number since the waveforms were loaded (0, 1, ...).
    first_period
        Whole periods of settling between the trigger and the frame.
    trigger_to_frame
        ADC samples from the trigger to the frame's first sample (the settling and the
        part of a period before the period's sample 0, where the burst started).
    sensor_v, loopback_v
        Input 1 (the sensor) and input 2 (the reference, zeros without one) of board 0,
        (FRAME,) volts.
    triggered_s
        Host time (``time.monotonic``) of the trigger.
    gap_s
        Host time between the previous frame's trigger and this one's (NaN for the first):
        the signal between frames is not captured.
    skew_samples
        The last board's delay against board 0, from the reference (NaN without one).
    """

    index: int
    first_period: int
    trigger_to_frame: int
    sensor_v: Array
    loopback_v: Array
    triggered_s: float
    gap_s: float
    skew_samples: float

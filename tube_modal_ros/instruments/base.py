"""The instrument interface under the device nodes: one object owns a device's outputs and
inputs (as ros2_control's hardware interface owns its hardware).

An :class:`Instrument` says what it can do (:class:`Capabilities`), is configured and answers
with what the hardware actually set (:class:`Settings`), starts, writes output blocks and
reads input blocks at explicit sample indices that come from the device's own counters, and
stops with its outputs at 0 V (safe to repeat). Every fault of the hardware is a typed error
(:class:`UnderrunError`, :class:`OverrunError`, :class:`DiscontinuityError`,
:class:`SettingRefusedError`, :class:`DeviceLostError`); nothing is ever padded.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..arrays import Array
from ..errors import TubeModalError

__all__ = [
    "Capabilities",
    "DeviceLostError",
    "DiscontinuityError",
    "Instrument",
    "InstrumentError",
    "OverrunError",
    "SettingRefusedError",
    "Settings",
    "UnderrunError",
]


class InstrumentError(TubeModalError):
    """A fault of an instrument, with the vendor's code where it has one."""

    def __init__(self, message: str, code: int = 0, sample: int | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.sample = sample


class UnderrunError(InstrumentError):
    """The outputs ran out of samples: the host did not write in time."""


class OverrunError(InstrumentError):
    """Input samples were overwritten before they were read: the host read too late."""


class DiscontinuityError(InstrumentError):
    """A block does not start where the device's counter is."""


class SettingRefusedError(InstrumentError):
    """A channel, range or rate the device does not have; nothing was started."""


class DeviceLostError(InstrumentError):
    """The device or its server went away."""


@dataclass(frozen=True)
class Capabilities:
    """What an instrument can do."""

    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    output_range_v: tuple[float, float]
    input_range_v: tuple[float, float]
    max_rate_hz: float
    streaming: bool  # continuous blocks (else periodic frames)
    max_frame: int = 0  # samples of a frame, for a frame instrument
    latency_samples: int = 0  # output-to-input delay the device adds


@dataclass(frozen=True)
class Settings:
    """What the hardware set: the rate it runs at, its channels and ranges."""

    rate_hz: float
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    output_range_v: tuple[float, float]
    input_range_v: tuple[float, float]
    buffer_samples: int


class Instrument(ABC):
    """One device's outputs and inputs (see the module documentation)."""

    @property
    @abstractmethod
    def capabilities(self) -> Capabilities:
        """What the device can do."""

    @abstractmethod
    def configure(self, rate_hz: float, buffer_samples: int) -> Settings:
        """Set the device up with its outputs at 0 V; what it actually set.

        :raises SettingRefusedError: a rate, channel or range the device lacks.
        """

    @abstractmethod
    def start(self, first_block: Array) -> None:
        """Start outputs and inputs on one clock, the outputs from ``first_block``
        (samples, outputs) written first (sample 0)."""

    @abstractmethod
    def write(self, first_sample: int, block: Array) -> None:
        """Write output samples ``first_sample ..`` (samples, outputs), in volts.

        :raises DiscontinuityError: ``first_sample`` is not the device's write position.
        :raises UnderrunError: the outputs had run dry before this block.
        """

    @abstractmethod
    def read(self, count: int) -> tuple[int, Array]:
        """The next ``count`` input samples: the device's index of the first, and the
        samples (count, inputs) in volts.

        :raises OverrunError: samples were lost before they were read.
        """

    @abstractmethod
    def stop(self) -> None:
        """Outputs to 0 V and stop (safe to repeat, also after a fault)."""

    @abstractmethod
    def close(self) -> None:
        """Stop and release the device."""

    def __enter__(self) -> Instrument:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def check_block(block: Array, outputs: int, limits_v: tuple[float, float]) -> Array:
    """A block of output volts, refused (never clipped) when it has the wrong shape, a value
    that is not finite or a value past the device's range."""
    data = np.asarray(block, dtype=float)
    if data.ndim != 2 or data.shape[1] != outputs or not data.shape[0]:
        message = f"an output block must be (samples, {outputs}), got {data.shape}"
        raise SettingRefusedError(message)
    if not np.isfinite(data).all():
        message = "an output block holds values that are not finite"
        raise SettingRefusedError(message)
    low, high = limits_v
    if data.min() < low or data.max() > high:
        message = (
            f"an output block reaches [{data.min():.3f}, {data.max():.3f}] V, past the "
            f"device's range [{low:g}, {high:g}] V: nothing written"
        )
        raise SettingRefusedError(message)
    return data

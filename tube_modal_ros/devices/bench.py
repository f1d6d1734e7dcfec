"""The simulated bench: amplifier -> plant -> sensor, streamed block by block.

Its exact small-signal response (the composite of the three discrete systems it runs) is
what an identification of the bench should find.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..physics.modal import ModalModel, modal_model
from ..physics.scanner import Scanner
from .amplifier import Amplifier, AmplifierConfig
from .plant import Plant
from .sensor import Sensor, SensorConfig

__all__ = ["Bench", "BenchRun"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BenchRun:
    """Signals of one run of the bench."""

    drive_v: Array
    voltages_v: Array
    displacement_m: Array
    measured_m: Array


class Bench:
    """Amplifier, plant and sensor sharing one sample rate.

    Parameters
    ----------
    model
        Modal model with one input per amplifier channel.
    amplifier, sensor
        Device settings; the amplifier gets one channel per model input.
    """

    def __init__(
        self,
        model: ModalModel,
        amplifier: AmplifierConfig | None = None,
        sensor: SensorConfig | None = None,
    ) -> None:
        amp = amplifier or AmplifierConfig(
            channels=model.n_inputs, channel_names=model.input_names
        )
        sens = sensor or SensorConfig(sample_rate_hz=amp.sample_rate_hz)
        self.model = model
        self.amplifier = Amplifier(amp)
        self.plant = Plant(model, amp.sample_rate_hz)
        self.sensor = Sensor(sens)
        self.next_sample = 0

    @classmethod
    def for_scanner(
        cls,
        scanner: Scanner,
        *,
        method: str = "fe",
        n_modes: int = 30,
        amplifier: AmplifierConfig | None = None,
        sensor: SensorConfig | None = None,
    ) -> Bench:
        """A bench around the modal model of ``scanner`` (inputs = its amplifier channels)."""
        model = modal_model(scanner, method, n_modes, channels=True)
        return cls(model, amplifier, sensor)

    @property
    def sample_rate_hz(self) -> float:
        """Common sample rate."""
        return self.amplifier.config.sample_rate_hz

    def step(self, first_sample: int, drive_v: ArrayLike) -> tuple[Array, Array, Array]:
        """One block through the chain: (voltages, displacement, measured)."""
        voltages = self.amplifier.drive(first_sample, drive_v)
        displacement = self.plant.process(first_sample, voltages)
        measured = self.sensor.measure(first_sample, displacement).displacement_m
        self.next_sample = first_sample + voltages.shape[1]
        return voltages, displacement, measured

    def run(self, drive_v: ArrayLike, block: int = 10_000) -> BenchRun:
        """Play a whole drive signal (channels, n) from the current sample on."""
        drive = np.asarray(drive_v, dtype=float)
        pieces = []
        for start in range(0, drive.shape[1], block):
            pieces.append(self.step(self.next_sample, drive[:, start : start + block]))
        voltages, displacement, measured = (
            np.concatenate(p, axis=-1) for p in zip(*pieces, strict=True)
        )
        return BenchRun(drive, voltages, displacement, measured)

    def reset(self) -> None:
        """Reset every device and restart at sample 0."""
        self.amplifier.reset()
        self.plant.reset()
        self.sensor.reset()
        self.next_sample = 0

    def frequency_response(self, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
        """Exact small-signal response drive -> measurement, ``h[1, channels, n_freq]``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        amp = self.amplifier.frequency_response(f)
        plant = self.plant.frequency_response(f)[0]
        sensor = self.sensor.frequency_response(f)
        return (amp * plant * sensor[None, :])[None, :, :]

"""The simulated bench: amplifier -> plant -> sensor, streamed block by block.

Its exact small-signal response (the composite of the three discrete systems it runs) is
what an identification of the bench should find. :class:`BenchTruth` describes a bench that
is not the nominal model: the plant on another model (by default the axisymmetric solid with
the flexible disk), a seeded spread of each section's piezo coefficient, the amplifier's
per-channel phase mismatch and the sensor's noise; :func:`truth_from_parameters` reads it
from the parameters that the plant_sim, amplifier and sensor nodes take.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array
from ..physics.modal import ModalModel, section_spread
from ..physics.models import modal_model
from ..physics.scanner import Scanner
from .amplifier import Amplifier, AmplifierConfig
from .device import Chain
from .plant import Plant
from .sensor import Sensor, SensorConfig

__all__ = ["Bench", "BenchRun", "BenchTruth", "truth_from_file", "truth_from_parameters"]


@dataclass(frozen=True)
class BenchRun:
    """Signals of one run of the bench, sample-major ``(n, columns)``."""

    drive_v: Array
    voltages_v: Array
    displacement_m: Array
    measured_m: Array


@dataclass(frozen=True)
class BenchTruth:
    """What the simulated bench is, as opposed to the nominal model of the scanner.

    The defaults are those of the demo: the axisymmetric model (flexible disk and base),
    3 % spread of the piezo coefficient, a phase mismatch of up to 1.6 degrees at 50 kHz
    between amplifier channels, 1e-12 m/sqrt(Hz) sensor noise.
    """

    method: str = "axisymmetric"
    modes: int = 30
    piezo_spread: float = 0.03
    spread_seed: int = 0
    phase_mismatch_deg: tuple[float, ...] = (0.0, 0.8, 1.6, 0.4, 1.2)
    noise_density_m_rthz: float = 1e-12
    sensor_seed: int = 0
    amplifier: Mapping[str, Any] = field(default_factory=dict)  # other AmplifierConfig fields
    sensor: Mapping[str, Any] = field(default_factory=dict)  # other SensorConfig fields

    def model(self, scanner: Scanner) -> ModalModel:
        """The plant's modal model (channels tied as the scanner says)."""
        factors = (
            section_spread(scanner.n_sections, self.piezo_spread, self.spread_seed)
            if self.piezo_spread > 0
            else None
        )
        return modal_model(
            scanner, self.method, self.modes, channels=True, section_factors=factors
        )

    def bench(self, scanner: Scanner, model: ModalModel | None = None) -> Bench:
        """A bench of this truth (``model``: the plant's model, if already solved)."""
        plant = model if model is not None else self.model(scanner)
        channels = plant.n_inputs
        mismatch = tuple(self.phase_mismatch_deg)
        if len(mismatch) != channels:
            mismatch = (mismatch + (0.0,) * channels)[:channels]
        amplifier = AmplifierConfig(
            channels=channels,
            channel_names=plant.input_names,
            phase_mismatch_deg=mismatch,
            **dict(self.amplifier),
        )
        sensor = SensorConfig(
            sample_rate_hz=amplifier.sample_rate_hz,
            noise_density_m_rthz=self.noise_density_m_rthz,
            seed=self.sensor_seed,
            **dict(self.sensor),
        )
        return Bench(plant, amplifier, sensor)


def truth_from_parameters(
    plant_sim: Mapping[str, Any], amplifier: Mapping[str, Any], sensor: Mapping[str, Any]
) -> BenchTruth:
    """The truth that nodes with these parameters simulate (node defaults where absent)."""
    channels_mismatch = amplifier.get("phase_mismatch_deg") or ()
    return BenchTruth(
        method=str(plant_sim.get("model.method", "fe")),
        modes=int(plant_sim.get("model.modes", 30)),
        piezo_spread=float(plant_sim.get("model.piezo_spread", 0.0)),
        spread_seed=int(plant_sim.get("model.spread_seed", 0)),
        phase_mismatch_deg=tuple(float(x) for x in channels_mismatch),
        noise_density_m_rthz=float(sensor.get("sensor.noise_density_m_rthz", 1e-12)),
        sensor_seed=int(sensor.get("sensor.seed", 0)),
    )


def truth_from_file(path: str | Path) -> BenchTruth:
    """The truth that the suite's nodes simulate with the parameter file ``path`` (its
    plant_sim, amplifier and sensor sections, as a ``/tube`` suite reads them)."""
    from ..config import load_parameter_file, parameters_for_node

    entries = load_parameter_file(path)
    return truth_from_parameters(
        *(parameters_for_node(entries, f"/tube/{n}") for n in ("plant_sim", "amplifier", "sensor"))
    )


class Bench(Chain):
    """Amplifier, plant and sensor in series at one sample rate: a device with one input
    per amplifier channel and the measured displacement as its output.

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
        super().__init__("bench", (self.amplifier, self.plant, self.sensor))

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

    def step(self, first_sample: int, drive_v: ArrayLike) -> tuple[Array, Array, Array]:
        """One block ``(n, channels)`` through the chain: (voltages, displacement, measured)."""
        self.process(first_sample, drive_v)
        voltages, displacement, measured = self.last
        return voltages, displacement, measured

    def run(self, drive_v: ArrayLike, block: int = 10_000) -> BenchRun:
        """Play a whole drive signal ``(n, channels)`` from the current sample on."""
        drive = self.samples(drive_v)
        start_at = self.next_sample or 0
        pieces = [
            self.step(start_at + start, drive[start : start + block])
            for start in range(0, drive.shape[0], block)
        ]
        voltages, displacement, measured = (
            np.concatenate(p, axis=0) for p in zip(*pieces, strict=True)
        )
        return BenchRun(drive, voltages, displacement, measured)

    def drive_peak(
        self, gains: ArrayLike, f0_hz: float, *, width: float = 0.05, points: int = 8001
    ) -> tuple[float, float]:
        """Peak of the exact response to the channels driven with ``gains`` within
        ``width`` of ``f0_hz``: (dB above its value at 100 Hz, frequency of the peak)."""
        g = np.asarray(gains, dtype=float)
        static = abs(complex(g @ self.frequency_response([100.0])[0][:, 0]))
        f = np.linspace((1 - width) * f0_hz, (1 + width) * f0_hz, points)
        magnitude = np.abs(g @ self.frequency_response(f)[0])
        top = int(np.argmax(magnitude))
        return float(20 * np.log10(magnitude[top] / static)), float(f[top])

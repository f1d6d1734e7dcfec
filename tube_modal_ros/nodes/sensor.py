"""``sensor`` node: capacitive sensor with bandwidth, noise, range and resolution.

The ``sensor.*`` parameters may be set while the node runs; a change takes effect at the
next stream start (a block with ``first_sample`` 0), so that no stream is measured half
with one setting and half with another.

Subscribes ``displacement``; publishes ``measured_displacement``. A block with
``first_sample`` 0 starts a new stream (filter at rest, noise stream restarted).

With ``instrument.kind`` ``nidaqmx`` the sensor is real: the node reads the device's AI
channel (``instrument.channels``, ``ai0``) instead, one block for each block the amplifier
wrote (``section_voltages``), scaled by ``instrument.sensor_m_per_v`` (the sensor's
calibration), at the index of the device's read counter (:mod:`.instrument_io`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

from ..devices.sensor import Sensor, SensorConfig
from ..runtime import api
from ..runtime.interfaces import msg
from .common import DeviceNode, declare, main_for
from .frame_io import FrameInput
from .instrument_io import InstrumentInput, declare_instrument
from .managed import ManagedDevice
from .streams import SignalWriter

__all__ = ["SensorNode", "main"]


class SensorNode(DeviceNode, ManagedDevice):
    """The capacitive sensor as a ROS 2 node."""

    spin_threads = 1  # no callback waits for another: one thread, no hand-offs

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("sensor", "sensor", namespace=namespace, context=context)
        spec = {
            "bandwidth_hz": (100e3, "-3 dB bandwidth in Hz", 1.0, self.sample_rate_hz / 2),
            "filter_order": (2, "Butterworth order", 1, 2),
            "noise_density_m_rthz": (1e-12, "noise density in m/sqrt(Hz)", 0.0, 1e-6),
            "range_m": (50e-6, "measuring range +- in m", 1e-9, 1.0),
            "resolution_m": (1e-13, "quantisation step in m", 0.0, 1e-6),
            "seed": (0, "noise seed", 0, 2**31 - 1),
        }
        settings = {
            key: declare(
                self,
                f"sensor.{key}",
                default,
                f"{text}; takes effect at the next stream start",
                low=low,
                high=high,
                apply=functools.partial(self._new_setting, key),
            )
            for key, (default, text, low, high) in spec.items()
        }
        config = SensorConfig(sample_rate_hz=self.sample_rate_hz, **settings)
        self.pending: SensorConfig | None = None
        self.device: Sensor = Sensor(config)
        self.measured = SignalWriter(self, msg.SignalBlock, "measured_displacement")
        instrument = declare_instrument(self, "ai0")
        m_per_v = declare(
            self,
            "instrument.sensor_m_per_v",
            5e-6,
            "the sensor's calibration: metres per volt at the AI channel",
            low=1e-12,
            high=1.0,
            read_only=True,
        )
        self.input: InstrumentInput | FrameInput | None = None
        if instrument is None:
            self.create_subscription(
                msg.SignalBlock, "displacement", self.on_displacement, api.SIGNAL
            )
        else:
            if instrument.kind == "redpitaya":
                frames = FrameInput(self, instrument, m_per_v)
                self.input = frames
                ended = (msg.SweepStatus.DONE, msg.SweepStatus.FAILED, msg.SweepStatus.ABORTED)
                self.create_subscription(
                    msg.SweepStatus,
                    "sweep_status",
                    lambda s: frames.on_sweep_status(s, msg.SweepStatus.RUNNING, ended),
                    50,
                )
            else:
                self.input = InstrumentInput(self, instrument, m_per_v)
            self.create_subscription(
                msg.SignalBlock, "section_voltages", self.on_written, api.SIGNAL
            )
            self.create_timer(0.05 if isinstance(self.input, FrameInput) else 0.2, self.tick_input)
            self.start_lifecycle(self.input, None)
            self.get_logger().info(f"input on {instrument.channels} of {instrument.where}")
        self.create_timer(1.0, self.publish_health)
        self.refuse_unknown("sensor.", "instrument.")

    def _new_setting(self, key: str, value: Any) -> Any:
        # SensorConfig checks the combination; a refused value raises DeviceError here.
        dataclasses.replace(self.pending or self.device.config, **{key: value})

        def put() -> None:
            self.pending = dataclasses.replace(self.pending or self.device.config, **{key: value})

        return put

    def start_stream(self) -> None:
        """Count the last stream's saturation; take pending settings; filter at rest."""
        self.health.count("saturated_samples", self.device.saturated_samples)
        if self.pending is not None:
            self.device, self.pending = Sensor(self.pending), None
        self.device.reset()

    def on_displacement(self, block: Any) -> None:
        """Measure one block."""
        measured = self.stream(block, "displacement", 1)
        if measured is not None:
            self.measured.publish(self.signal_block(block, measured, "m"))

    def on_written(self, block: Any) -> None:
        """The amplifier wrote a block to the device: read as many samples of the input."""
        assert self.input is not None
        if not self.input.usable(block):
            return
        measured = self.input.take(block)
        for out in measured if isinstance(measured, list) else [measured]:
            if out is not None:
                self.measured.publish(out)

    def tick_input(self) -> None:
        """End an idle stream; publish what a frame instrument measured late."""
        assert self.input is not None
        for measured in self.input.tick() or ():
            self.measured.publish(measured)

    def on_stop(self) -> None:
        """The input stopped and the device released before the node goes."""
        part = getattr(self, "input", None)  # None also when the node failed to start
        if part is not None:
            part.cleanup()

    def publish_health(self) -> None:
        """Diagnostics: saturation and rejected blocks."""
        self.health.values = {"saturated_samples_stream": self.device.saturated_samples}
        if self.input is not None:
            self.health.values["instrument"] = self.input.params.where
            self.health.values["lifecycle_state"] = self.lifecycle_label()
            if isinstance(self.input, FrameInput):
                self.health.values.update(self.input.health())
        self.health.publish()


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros sensor``."""
    return main_for(SensorNode, args)

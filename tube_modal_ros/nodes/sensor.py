"""``sensor`` node: capacitive sensor with bandwidth, noise, range and resolution.

Subscribes ``displacement``; publishes ``measured_displacement``. A block with
``first_sample`` 0 starts a new stream (filter at rest, noise stream restarted).
"""

from __future__ import annotations

from typing import Any

from ..devices.sensor import Sensor, SensorConfig
from ..errors import TubeModalError
from ..runtime import api
from ..runtime.convert import block_samples, signal_block
from ..runtime.interfaces import msg
from .common import SuiteNode, declare, main_for

__all__ = ["SensorNode", "main"]


class SensorNode(SuiteNode):
    """The capacitive sensor as a ROS 2 node."""

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("sensor", "sensor", namespace=namespace, context=context)
        self.sample_rate_hz = declare(
            self, "sample_rate_hz", 1e6, "sample rate in Hz", low=1e3, high=1e8
        )
        config = SensorConfig(
            sample_rate_hz=self.sample_rate_hz,
            bandwidth_hz=declare(
                self, "sensor.bandwidth_hz", 100e3, "Hz", low=1.0, high=self.sample_rate_hz / 2
            ),
            filter_order=declare(
                self, "sensor.filter_order", 2, "Butterworth order", low=1, high=2
            ),
            noise_density_m_rthz=declare(
                self, "sensor.noise_density_m_rthz", 1e-12, "m/sqrt(Hz)", low=0.0, high=1e-6
            ),
            range_m=declare(self, "sensor.range_m", 50e-6, "+- range in m", low=1e-9, high=1.0),
            resolution_m=declare(self, "sensor.resolution_m", 1e-13, "m", low=0.0, high=1e-6),
            seed=declare(self, "sensor.seed", 0, "noise seed", low=0, high=2**31 - 1),
        )
        self.device = Sensor(config)
        self.measured = self.create_publisher(msg.SignalBlock, "measured_displacement", api.SIGNAL)
        self.create_subscription(msg.SignalBlock, "displacement", self.on_displacement, api.SIGNAL)
        self.create_timer(1.0, self.publish_health)

    def on_displacement(self, block: Any) -> None:
        """Measure one block."""
        try:
            data = block_samples(block, 1, self.sample_rate_hz)
            if block.first_sample == 0:
                self.health.count("saturated_samples", self.device.saturated_samples)
                self.device.reset()
            reading = self.device.measure(block.first_sample, data[:, 0])
        except TubeModalError as exc:
            self.health.reject("displacement", exc)
            return
        self.measured.publish(
            signal_block(
                block.first_sample,
                reading.displacement_m,
                self.sample_rate_hz,
                names=("measured_displacement",),
                unit="m",
                sweep_id=block.sweep_id,
                frame_id=self.get_name(),
            )
        )

    def publish_health(self) -> None:
        """Diagnostics: saturation and rejected blocks."""
        self.health.values = {"saturated_samples_stream": self.device.saturated_samples}
        self.health.publish()


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros sensor``."""
    return main_for(SensorNode, args)

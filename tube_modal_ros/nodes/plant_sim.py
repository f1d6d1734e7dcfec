"""``plant_sim`` node: the scanner's modal model, streamed exactly at the sample rate.

Subscribes ``section_voltages``; publishes ``displacement`` and the latched ``modes``. The
model comes from the ``scanner.*`` parameters (``model.method``: fe, ritz, rod, radial or
axisymmetric; ``model.modes``), with a seeded per-section spread of the piezo coefficient
(``model.piezo_spread``, ``model.spread_seed``) so that the simulated bench can differ from
the nominal model the way a real tube differs from its datasheet. A block with
``first_sample`` 0 starts a new stream at rest.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..devices.plant import Plant
from ..errors import DeviceError, ParameterError
from ..messages.convert import modal_summary
from ..physics.modal import section_spread
from ..physics.models import modal_model
from ..runtime import api
from ..runtime.interfaces import msg
from .common import DeviceNode, declare, main_for, now, scanner_parameters, setter
from .streams import SignalWriter

__all__ = ["METHODS", "PlantSimNode", "main"]

METHODS = ("fe", "ritz", "rod", "radial", "axisymmetric")


class PlantSimNode(DeviceNode):
    """The simulated tube as a ROS 2 node."""

    spin_threads = 1  # no callback waits for another: one thread, no hand-offs

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("plant_sim", "plant", namespace=namespace, context=context)
        scanner = scanner_parameters(self)
        method = declare(
            self,
            "model.method",
            "fe",
            "fe, ritz, rod, radial or axisymmetric",
            read_only=True,
        )
        modes = declare(self, "model.modes", 30, "modes kept", low=1, high=200, read_only=True)
        spread = declare(
            self,
            "model.piezo_spread",
            0.0,
            "relative standard deviation of each section's piezo coefficient",
            low=0.0,
            high=0.3,
            read_only=True,
        )
        seed = declare(
            self,
            "model.spread_seed",
            0,
            "seed of the spread",
            low=0,
            high=2**31 - 1,
            read_only=True,
        )
        self.voltage_limit = declare(
            self,
            "model.voltage_limit_v",
            500.0,
            "largest section voltage the simulated tube takes, in V; larger blocks are refused",
            low=1.0,
            high=1e5,
            apply=setter(self, "voltage_limit"),
        )
        if method not in METHODS:
            message = f"model.method {method!r} must be one of {', '.join(METHODS)}"
            raise ParameterError(message)
        factors = section_spread(scanner.n_sections, spread, seed) if spread > 0 else None
        self.model = modal_model(scanner, method, modes, channels=True, section_factors=factors)
        self.device = Plant(self.model, self.sample_rate_hz)
        self.health.values = {
            "model": f"{method}, {modes} modes",
            "scanner": scanner.name,
            "piezo_factors": "" if factors is None else ",".join(f"{f:.4f}" for f in factors),
        }
        self.displacement = SignalWriter(self, msg.SignalBlock, "displacement")
        self.modes = self.create_publisher(msg.ModalSummary, "modes", api.LATCHED)
        self.create_subscription(msg.SignalBlock, "section_voltages", self.on_voltages, api.SIGNAL)
        self.create_timer(1.0, self.health.publish)
        self.modes.publish(modal_summary(self.model, self.get_name(), stamp=now(self)))
        self.refuse_unknown("model.")

    def check_block(self, samples: Any) -> None:
        """Refuse section voltages beyond ``model.voltage_limit_v``."""
        peak = float(np.abs(samples).max()) if samples.size else 0.0
        if peak > self.voltage_limit:
            message = (
                f"section voltage {peak:g} V is beyond model.voltage_limit_v = "
                f"{self.voltage_limit:g} V"
            )
            raise DeviceError(message)

    def on_voltages(self, block: Any) -> None:
        """One block of section voltages in, one block of tip displacement out."""
        y = self.stream(block, "section_voltages", self.model.n_inputs)
        if y is None:
            return
        self.health.count("blocks")
        self.displacement.publish(self.signal_block(block, y, "m"))


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros plant_sim``."""
    return main_for(PlantSimNode, args)

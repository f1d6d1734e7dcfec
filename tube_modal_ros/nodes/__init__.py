"""ROS 2 nodes of the suite, one module per node, and the one table that lists them.

:data:`REGISTRY` is where a node is added: its executable name, its module (under
``tube_modal_ros.nodes``) and its class. ``tube-modal run``, the suite, the console scripts
of ``pyproject.toml`` (``tube-modal-<name>``) and the ``ros2 run`` executables of ``scripts/``
follow it; ``test/test_node_registry.py`` fails where one of them does not.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["GRAPH", "REGISTRY", "NodeEntry"]


class NodeEntry(NamedTuple):
    """One executable node: ``tube_modal_ros.nodes.<module>.<cls>`` and its ``main``."""

    module: str
    cls: str
    in_graph: bool  # one of the five nodes of a sweep-and-retune graph

    @property
    def path(self) -> str:
        """Import path of the node's module."""
        return f"tube_modal_ros.nodes.{self.module}"


REGISTRY: dict[str, NodeEntry] = {
    "amplifier": NodeEntry("amplifier", "AmplifierNode", True),
    "plant_sim": NodeEntry("plant_sim", "PlantSimNode", True),
    "sensor": NodeEntry("sensor", "SensorNode", True),
    "frf_identifier": NodeEntry("frf_identifier", "FrfIdentifierNode", True),
    "gain_optimizer": NodeEntry("gain_optimizer", "GainOptimizerNode", True),
    "bag_recorder": NodeEntry("bag_recorder", "BagRecorderNode", False),
    "bag_player": NodeEntry("bag_player", "BagPlayerNode", False),
    "z_controller": NodeEntry("z_controller", "ZControllerNode", False),
}
GRAPH: tuple[str, ...] = tuple(name for name, entry in REGISTRY.items() if entry.in_graph)

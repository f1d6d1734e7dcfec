"""The five suite nodes on one launch-free test graph, shared by the graph tests here."""

from __future__ import annotations

from typing import Any

from tube_modal_ros.nodes.amplifier import AmplifierNode
from tube_modal_ros.nodes.frf_identifier import FrfIdentifierNode
from tube_modal_ros.nodes.gain_optimizer import GainOptimizerNode
from tube_modal_ros.nodes.plant_sim import PlantSimNode
from tube_modal_ros.nodes.sensor import SensorNode

FIVE = {
    "amplifier": AmplifierNode,
    "plant_sim": PlantSimNode,
    "sensor": SensorNode,
    "frf_identifier": FrfIdentifierNode,
    "gain_optimizer": GainOptimizerNode,
}


def call_service(
    graph: Any, client: Any, srv_type: Any, name: str, request: Any, timeout: float = 120.0
) -> Any:
    """Call service ``name`` from ``client`` once it is ready; the reply (None on timeout)."""
    c = client.create_client(srv_type, name)
    assert graph.spin_until(c.service_is_ready, 10.0), name
    return graph.spin_until_future_complete(c.call_async(request), timeout)


def five_nodes(graph: Any, namespace: str) -> dict[str, Any]:
    """The five nodes, built on ``graph``'s context and added to its executor."""
    return {
        name: graph.add(cls(context=graph.context, namespace=namespace))
        for name, cls in FIVE.items()
    }

"""Hypothesis-generated input on every subscription and every service of a running graph.

For each generated message, the node it reaches either answers it (a downstream block, a
service reply) or counts it in ``/diagnostics``; no callback ever fails, and after the
whole campaign a valid sweep still ends DONE.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from suite_nodes import five_nodes

from tube_modal_ros.messages.convert import float64_array
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import msg, srv
from tube_modal_ros.runtime.testing import TestGraph

warnings.simplefilter("ignore", ThinShellWarning)
NS = "fuzz"
FUZZ = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1.0, -1.0, 1e308, -1e308, 5e-324]),
)
sizes = st.integers(min_value=0, max_value=60)


@pytest.fixture(scope="module")
def graph():
    with TestGraph(threads=6) as g:
        nodes = five_nodes(g, NS)
        client = g.node("fuzzer", NS)
        outputs: dict[str, list] = {}
        for topic in ("section_voltages", "displacement", "measured_displacement"):
            outputs[topic] = []
            client.create_subscription(msg.SignalBlock, topic, outputs[topic].append, api.SIGNAL)
        yield g, nodes, client, outputs
        for node in nodes.values():
            assert node.health.counts.get("callback_errors", 0) == 0, node.get_name()


def _tally(node) -> int:
    return sum(node.health.counts.values())


BLOCK_INPUTS = {
    "command": ("amplifier", "section_voltages"),
    "section_command": ("amplifier", "section_voltages"),
    "section_voltages": ("plant_sim", "displacement"),
    "displacement": ("sensor", "measured_displacement"),
    "measured_displacement": ("frf_identifier", None),
}

blocks = st.fixed_dictionaries(
    {
        "channels": st.integers(min_value=0, max_value=8),
        "rate": st.sampled_from([1e6, 1e6, 2e6, 0.0, -1.0, math.nan, math.inf, 1e-300]),
        "first": st.one_of(st.just(0), st.integers(min_value=0, max_value=2**64 - 1)),
        "data": st.lists(floats, max_size=60),
        "sweep": st.integers(min_value=0, max_value=2**32 - 1),
        "unit": st.text(max_size=20),
        "names": st.lists(st.text(max_size=10), max_size=6),
    }
)


@pytest.mark.parametrize("topic", sorted(BLOCK_INPUTS))
def test_every_generated_block_is_answered_or_counted(graph, topic) -> None:
    g, nodes, client, outputs = graph
    name, output = BLOCK_INPUTS[topic]
    node = nodes[name]
    pub = client.create_publisher(msg.SignalBlock, topic, api.SIGNAL)
    assert g.spin_until(lambda: pub.get_subscription_count() > 0, 10)

    @FUZZ
    @given(blocks)
    def one(fields) -> None:
        block = msg.SignalBlock(
            channels=fields["channels"],
            sample_rate=fields["rate"],
            first_sample=fields["first"],
            sweep_id=fields["sweep"],
            unit=fields["unit"],
            channel_names=fields["names"],
            data=float64_array(fields["data"]),
        )
        seen = len(outputs[output]) if output else 0
        before = _tally(node)
        pub.publish(block)
        assert g.spin_until(
            lambda: _tally(node) > before or (output is not None and len(outputs[output]) > seen),
            10,
        ), fields
        assert node.health.counts.get("callback_errors", 0) == 0

    one()
    client.destroy_publisher(pub)  # a second writer of a stream would stop the sweeps


def _answered(g, client, srv_type, name, requests) -> None:
    c = client.create_client(srv_type, name)
    assert g.spin_until(c.service_is_ready, 10)
    for request in requests:
        reply = g.spin_until_future_complete(c.call_async(request), 60)
        assert reply.success or reply.message, request


modes = st.lists(st.integers(min_value=0, max_value=2**32 - 1), max_size=4)


@FUZZ
@given(
    st.builds(
        srv.RunSweep.Request,
        excitation=st.sampled_from(["", "multisine", "chirp", "stepped_sine", "x" * 300]),
        frequency_min_hz=floats,
        frequency_max_hz=floats,
        amplitude_v=floats,
        duration_s=st.one_of(floats, st.just(0.0)),
        per_section=st.booleans(),
    )
)
def test_run_sweep_requests_are_answered(graph, request) -> None:
    g, nodes, client, _ = graph
    # A long sweep that was accepted is cut short so that the campaign goes on.
    nodes["frf_identifier"].timeout = 0.2
    _answered(g, client, srv.RunSweep, "run_sweep", [request])
    g.spin_until(lambda: nodes["frf_identifier"].session is None, 30)


@FUZZ
@given(
    st.builds(
        srv.OptimizeGains.Request,
        source=st.integers(min_value=0, max_value=255),
        case_number=st.integers(min_value=0, max_value=255),
        suppress_modes=modes,
        positive=st.booleans(),
        apply=st.booleans(),
    )
)
def test_optimize_gains_requests_are_answered(graph, request) -> None:
    g, _, client, _ = graph
    _answered(g, client, srv.OptimizeGains, "optimize_gains", [request])


@FUZZ
@given(
    st.builds(
        srv.SetGains.Request, gains=st.lists(floats, max_size=8), source=st.text(max_size=30)
    )
)
def test_set_gains_requests_are_answered_and_limits_hold(graph, request) -> None:
    g, nodes, client, _ = graph
    _answered(g, client, srv.SetGains, "set_gains", [request])
    amp = nodes["amplifier"]
    reach = np.abs(amp.device.gains) * amp.command_range_v
    assert np.all(np.isfinite(amp.device.gains)) and np.all(reach <= 130.0)


@settings(max_examples=8, deadline=None, suppress_health_check=FUZZ.suppress_health_check)
@given(
    st.builds(
        srv.Retune.Request,
        suppress_modes=modes,
        positive=st.booleans(),
        duration_s=st.sampled_from([math.nan, -1.0, 1e9, math.inf, 1e-9]),
    )
)
def test_retune_requests_are_answered(graph, request) -> None:
    g, _, client, _ = graph
    _answered(g, client, srv.Retune, "retune", [request])


def test_a_valid_sweep_is_done_after_the_campaign(graph) -> None:
    g, nodes, client, _ = graph
    nodes["frf_identifier"].timeout = 5.0
    statuses: list = []
    client.create_subscription(msg.SweepStatus, "sweep_status", statuses.append, 50)
    c = client.create_client(srv.RunSweep, "run_sweep")
    assert g.spin_until(c.service_is_ready, 10)
    reply = g.spin_until_future_complete(
        c.call_async(srv.RunSweep.Request(duration_s=0.03, per_section=True)), 30
    )
    assert reply.success, reply.message
    assert g.spin_until(
        lambda: any(
            s.sweep_id == reply.sweep_id and s.state == msg.SweepStatus.DONE for s in statuses
        ),
        60,
    )

"""The five nodes in one process over real DDS: sweep, retune, bad input, faults."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from suite_nodes import call_service as _call
from suite_nodes import five_nodes

from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.messages.convert import (
    float64_array,
    frequency_response_from_msg,
    signal_block,
)
from tube_modal_ros.nodes.plant_sim import PlantSimNode
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import msg, srv
from tube_modal_ros.runtime.testing import TestGraph

warnings.simplefilter("ignore", ThinShellWarning)
NS = "tube"


@pytest.fixture
def suite():
    with TestGraph(threads=4) as graph:
        nodes = five_nodes(graph, NS)
        client = graph.node("test_client", NS)
        yield graph, nodes, client


def test_sweep_matches_the_composite_model(suite) -> None:
    graph, nodes, client = suite
    responses: list = []
    client.create_subscription(
        msg.FrequencyResponse, "frequency_response", responses.append, api.LATCHED
    )
    reply = _call(graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request(per_section=True))
    assert reply.success and reply.sweep_id > 0
    assert graph.spin_until(lambda: any(r.sweep_id == reply.sweep_id for r in responses), 120)
    fr = frequency_response_from_msg(next(r for r in responses if r.sweep_id == reply.sweep_id))
    exact = Bench(nodes["plant_sim"].model).frequency_response(fr.frequency_hz)[0]
    good = (
        fr.excited[0]
        & (fr.coherence[0] >= 0.99)
        & (fr.frequency_hz >= 1e3)[None, :]
        & (fr.frequency_hz <= 120e3)[None, :]
    )
    ratio = fr.h[0][good] / exact[good]
    print(
        f"graph sweep: {good.sum()} lines, max |H| error {np.abs(np.abs(ratio) - 1).max():.2%}"
        f", phase {np.degrees(np.abs(np.angle(ratio))).max():.2f} deg"
    )
    assert good.sum() > 200
    assert np.abs(np.abs(ratio) - 1).max() <= 0.01
    assert np.degrees(np.abs(np.angle(ratio))).max() <= 1.0


def test_retune_suppresses_mode_2(suite) -> None:
    graph, _, client = suite
    reply = _call(
        graph,
        client,
        srv.Retune,
        "retune",
        srv.Retune.Request(suppress_modes=[2], positive=True),
        timeout=300,
    )
    print("retune:", reply.message, reply.gains)
    assert reply.success, reply.message
    assert reply.peak_before_db[1] - reply.peak_after_db[1] >= 20
    shift = reply.natural_frequency_after[0] / reply.natural_frequency[0] - 1
    assert abs(shift) < 0.005
    assert np.all(np.asarray(reply.gains) >= 0)


def test_a_robust_retune_reports_its_width_and_depth_and_keeps_the_span(suite) -> None:
    graph, _, client = suite
    bad = _call(
        graph, client, srv.Retune, "retune", srv.Retune.Request(objective="wide"), timeout=60
    )
    assert not bad.success
    assert "'wide' must be one of stroke, robust, paper" in bad.message, bad.message
    reply = _call(
        graph,
        client,
        srv.Retune,
        "retune",
        srv.Retune.Request(suppress_modes=[2], positive=False, objective="robust"),
        timeout=300,
    )
    print("robust retune:", reply.message, reply.gains, reply.robust_depth_db)
    assert reply.success, reply.message
    assert reply.objective == "robust"
    assert reply.robust_width == pytest.approx(0.01)
    assert 20.0 <= reply.robust_depth_db <= 30.0
    assert "robust: the response within 1.0% of the suppressed mode(s)" in reply.message
    assert reply.peak_before_db[1] - reply.peak_after_db[1] >= 20
    assert min(reply.gains) >= -30 / 130 - 1e-9  # the amplifier keeps its span
    assert max(reply.gains) == pytest.approx(1.0)


def test_bad_blocks_are_rejected_and_counted(suite) -> None:
    graph, nodes, client = suite
    pub = client.create_publisher(msg.SignalBlock, "section_voltages", api.SIGNAL)
    plant = nodes["plant_sim"]
    assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 10)
    good = np.zeros((100, 5))
    bad_nan = good.copy()
    bad_nan[3, 2] = math.nan
    partial = signal_block(0, good, 1e6)
    partial.data = partial.data[:-1]
    wrong_rate = signal_block(0, good, 2e6)
    blocks = [
        signal_block(0, bad_nan, 1e6),
        partial,
        wrong_rate,
        signal_block(0, good, 1e6),
        signal_block(150, good, 1e6),
        signal_block(50, good, 1e6),
        signal_block(100, good, 1e6),
    ]
    for block in blocks:
        pub.publish(block)
    assert graph.spin_until(lambda: plant.health.counts.get("rejected_blocks", 0) >= 5, 10)
    assert graph.spin_until(lambda: plant.health.counts.get("blocks", 0) >= 2, 10)
    assert plant.health.counts["rejected_blocks"] == 5


def test_an_unexpected_error_in_a_callback_is_contained(suite) -> None:
    graph, nodes, client = suite
    optimizer = nodes["gain_optimizer"]
    pub = client.create_publisher(msg.FrequencyResponse, "frequency_response", api.LATCHED)
    assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 10)
    bad = msg.FrequencyResponse(
        sweep_id=99,
        frequency=float64_array([1e3, 2e3]),
        inputs=["section_1"],
        output="tip",
        real=float64_array([1.0, 1.0]),
        imag=float64_array([0.0, 0.0]),
        coherence=float64_array([1.0]),  # one value for two lines
    )
    pub.publish(bad)

    def faults() -> int:
        counts = optimizer.health.counts
        return counts.get("callback_errors", 0) + counts.get("rejected_blocks", 0)

    assert graph.spin_until(lambda: faults() >= 1, 10)
    assert "frequency_response" in optimizer.health.last_error
    reply = _call(
        graph,
        client,
        srv.OptimizeGains,
        "optimize_gains",
        srv.OptimizeGains.Request(source=srv.OptimizeGains.Request.SOURCE_MODEL),
    )
    assert reply.success, reply.message  # the node goes on serving


def test_set_gains_refusals_change_nothing(suite) -> None:
    graph, nodes, client = suite
    amp = nodes["amplifier"]
    before = amp.device.gains.copy()
    for gains in ([1.0, 1.0], [1.0, math.nan, 1.0, 1.0, 1.0], [50.0] * 5):
        reply = _call(graph, client, srv.SetGains, "set_gains", srv.SetGains.Request(gains=gains))
        assert not reply.success and reply.message
        assert np.array_equal(amp.device.gains, before)
    results = amp.set_parameters([api.Parameter("limit_high_v", value=500.0)])
    assert not results[0].successful and "read-only" in results[0].reason
    assert amp.device.config.limit_high_v == 130.0


def test_second_sweep_is_refused_and_a_dead_plant_fails_the_sweep(suite) -> None:
    graph, nodes, client = suite
    nodes["frf_identifier"].timeout = 0.5
    graph.executor.remove_node(nodes["plant_sim"])
    nodes["plant_sim"].destroy_node()
    statuses: list = []
    client.create_subscription(msg.SweepStatus, "sweep_status", statuses.append, 50)
    first = _call(graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request(per_section=True))
    second = _call(
        graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request(per_section=True)
    )
    assert first.success and not second.success and "still running" in second.message
    assert graph.spin_until(
        lambda: any(
            s.sweep_id == first.sweep_id and s.state == msg.SweepStatus.FAILED for s in statuses
        ),
        10,
    )
    restarted = graph.add(PlantSimNode(context=graph.context, namespace=NS))
    assert restarted is not None
    third = _call(
        graph,
        client,
        srv.RunSweep,
        "run_sweep",
        srv.RunSweep.Request(per_section=False, duration_s=0.05),
    )
    assert third.success
    nodes["frf_identifier"].timeout = 5.0
    assert graph.spin_until(
        lambda: any(
            s.sweep_id == third.sweep_id and s.state == msg.SweepStatus.DONE for s in statuses
        ),
        60,
    )


def test_every_status_message_carries_a_stamp_and_its_node(suite) -> None:
    """The message comments promise a stamp and a node name; ``/diagnostics`` names carry
    the namespace, so two suites on one domain report apart."""
    import time

    from tube_modal_ros.runtime.interfaces import diagnostic_msgs

    graph, _, client = suite
    seen: dict[str, list] = {name: [] for name in ("gains", "modes", "status", "response", "diag")}
    client.create_subscription(
        msg.SectionGains, "section_gains", seen["gains"].append, api.LATCHED
    )
    client.create_subscription(msg.ModalSummary, "modes", seen["modes"].append, api.LATCHED)
    client.create_subscription(msg.SweepStatus, "sweep_status", seen["status"].append, 50)
    client.create_subscription(
        msg.FrequencyResponse, "frequency_response", seen["response"].append, api.LATCHED
    )
    client.create_subscription(
        diagnostic_msgs.DiagnosticArray, "/diagnostics", seen["diag"].append, 10
    )
    started = time.time()
    reply = _call(graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request(duration_s=0.05))
    assert reply.success, reply.message
    assert graph.spin_until(lambda: all(seen.values()) and len(seen["diag"]) >= 5, 60)
    frames = {
        "gains": "amplifier",
        "modes": "plant_sim",
        "status": "frf_identifier",
        "response": "frf_identifier",
    }
    for name, frame in frames.items():
        header = seen[name][-1].header
        assert header.frame_id == frame, (name, header.frame_id)
        assert abs(header.stamp.sec + header.stamp.nanosec * 1e-9 - started) < 120, name
    for array in seen["diag"]:
        assert array.header.stamp.sec > 0
        assert all(status.name.startswith(f"/{NS}/") for status in array.status), array.status


def test_every_scanner_parameter_is_read_only_empty_lists_too(suite) -> None:
    """The scanner is built once, at start: a set of any scanner.* parameter is refused.
    A list whose YAML value is empty (derived from the rest) is not declared at all, so it
    is refused as unknown and does not appear in a dump that could not be loaded back."""
    _, nodes, _ = suite
    node = nodes["plant_sim"]
    names = set(getattr(node, "_parameters", {}))
    for name, value in {
        "scanner.sections.channel_of_section": [1, 1, 1, 2, 2],
        "scanner.sections.z_ranges_mm": [0.0, 10.0],
        "scanner.damping.modal_damping_ratios": [0.01],
        "scanner.tube.length_mm": 31.0,
    }.items():
        try:
            (result,) = node.set_parameters([api.Parameter(name, value=value)])
            ok, reason = result.successful, result.reason
        except Exception as exc:  # rclpy raises for an undeclared parameter
            ok, reason = False, f"{type(exc).__name__}: {exc}"
        assert not ok, (name, reason)
        if isinstance(value, list):
            assert name not in names and "declared" in reason, (name, reason)
        else:
            assert "read-only" in reason, (name, reason)

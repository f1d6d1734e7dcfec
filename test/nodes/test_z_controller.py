"""The z_controller node on a graph with the five nodes: design from the measurement, scans
with lines, images and status, cancel, refusals."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from suite_nodes import call_service, five_nodes

from tube_modal_ros.config import default_config
from tube_modal_ros.messages.bags import scan_from_bag
from tube_modal_ros.nodes.bag_recorder import BagRecorderNode
from tube_modal_ros.nodes.z_controller import ZControllerNode
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import msg, sensor_msgs, srv

NS = "zc"
pytestmark = pytest.mark.xdist_group("z_controller")  # one graph, tests in order


@pytest.fixture(scope="module")
def suite(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    from tube_modal_ros.runtime.testing import TestGraph

    bag = tmp_path_factory.mktemp("zc") / "bag"
    args = [
        "--ros-args",
        "--params-file",
        str(default_config("pt130")),
        "-p",
        f"bag.path:={bag}",
        "-p",
        "bag.topics:=[scan_line, scan_status]",
    ]
    with TestGraph(threads=4, args=args) as graph:
        nodes = five_nodes(graph, NS)
        z = graph.add(ZControllerNode(context=graph.context, namespace=NS))
        recorder = graph.add(BagRecorderNode(context=graph.context, namespace=NS))
        client = graph.node("zc_client", namespace=NS)
        seen: dict[str, list[Any]] = {"lines": [], "status": [], "image": []}
        client.create_subscription(msg.ScanLine, "scan_line", seen["lines"].append, 50)
        client.create_subscription(msg.ScanStatus, "scan_status", seen["status"].append, 50)
        client.create_subscription(sensor_msgs.Image, "scan_image", seen["image"].append, 5)
        yield {
            "graph": graph,
            "z": z,
            "client": client,
            "seen": seen,
            "recorder": recorder,
            "bag": bag,
            **nodes,
        }


def _call(suite: dict[str, Any], srv_type: Any, name: str, request: Any) -> Any:
    reply = call_service(suite["graph"], suite["client"], srv_type, name, request, 300.0)
    assert reply is not None, name
    return reply


def _final(suite: dict[str, Any], scan_id: int, timeout: float = 120.0) -> Any:
    def done() -> Any:
        for s in suite["seen"]["status"]:
            if s.scan_id == scan_id and s.state in (2, 3, 4):
                return s
        return None

    assert suite["graph"].spin_until(lambda: done() is not None, timeout), "scan did not end"
    return done()


def test_refusals_before_a_measurement(suite: dict[str, Any]) -> None:
    reply = _call(suite, srv.DesignZLoop, "design_z_loop", srv.DesignZLoop.Request())
    assert not reply.success and "no per-section measurement yet" in reply.message
    reply = _call(suite, srv.RunScan, "run_scan", srv.RunScan.Request(sample="grating"))
    assert not reply.success and "call design_z_loop with apply: true first" in reply.message


def test_design_from_the_measurement_then_scan(suite: dict[str, Any]) -> None:
    graph, z = suite["graph"], suite["z"]
    sweep = _call(suite, srv.RunSweep, "run_sweep", srv.RunSweep.Request(per_section=True))
    assert sweep.success, sweep.message
    assert graph.spin_until(lambda: z.response is not None, 300.0)
    bad = _call(suite, srv.DesignZLoop, "design_z_loop", srv.DesignZLoop.Request(structure="PID"))
    assert not bad.success and "structure 'PID' is not one of I, PI, I+notch, IRC" in bad.message
    reply = _call(
        suite,
        srv.DesignZLoop,
        "design_z_loop",
        srv.DesignZLoop.Request(structure="I+notch", apply=True),
    )
    assert reply.success, reply.message
    assert reply.worst_gain_margin_db >= 6.0 and reply.worst_phase_margin_deg >= 45.0
    assert reply.measured_crossover_hz == pytest.approx(reply.crossover_hz, rel=0.1)
    assert reply.measured_gain_margin_db == pytest.approx(reply.gain_margin_db, abs=1.5)
    assert "notch" in reply.controller

    start = len(suite["seen"]["lines"])
    scan = _call(
        suite,
        srv.RunScan,
        "run_scan",
        srv.RunScan.Request(
            sample="grating:pitch_m=3e-6,step_m=20e-9", pixels=32, lines=5, line_rate_hz=20.0
        ),
    )
    assert scan.success, scan.message
    busy = _call(suite, srv.RunScan, "run_scan", srv.RunScan.Request(sample="grating"))
    final = _final(suite, scan.scan_id)
    assert final.state == msg.ScanStatus.DONE, final.message
    assert not busy.success and "is running" in busy.message
    assert "tracking error rms" in final.message and final.lines_done == 5
    assert graph.spin_until(lambda: len(suite["seen"]["lines"]) >= start + 5, 10.0)
    lines = [m for m in suite["seen"]["lines"] if m.scan_id == scan.scan_id]
    assert [m.line for m in lines] == [0, 1, 2, 3, 4]
    assert all(len(m.height_trace) == 32 and len(m.error_retrace) == 32 for m in lines)
    assert graph.spin_until(lambda: bool(suite["seen"]["image"]), 10.0)
    image = suite["seen"]["image"][-1]
    assert (image.encoding, image.height, image.width, image.step) == ("32FC1", 5, 32, 128)
    pixels = np.frombuffer(bytes(image.data), dtype="<f4").reshape(5, 32)
    assert np.allclose(pixels[4], np.asarray(lines[4].height_trace, dtype=np.float32))
    heights = np.asarray([m.height_trace for m in lines])
    assert np.ptp(heights) == pytest.approx(20e-9, rel=0.3)  # the grating's step shows
    counts = suite["recorder"].recorder.counts
    assert graph.spin_until(lambda: counts[f"/{NS}/scan_line"] >= 5, 10.0)
    suite["recorder"].destroy_node()  # closes the bag
    recorded = scan_from_bag(suite["bag"], scan.scan_id)
    assert recorded.lines_recorded == 5 and recorded.status.state == msg.ScanStatus.DONE
    assert np.array_equal(recorded.height_trace, heights)
    assert np.array_equal(recorded.error_retrace[2], np.asarray(lines[2].error_retrace))


def _long_scan_under_way(suite: dict[str, Any], sample: str) -> Any:
    """A 400-line scan of ``sample`` started, once its first line has come."""
    if suite["z"].loop is None:
        pytest.skip("needs the design of the test before")
    scan = _call(
        suite,
        srv.RunScan,
        "run_scan",
        srv.RunScan.Request(sample=sample, pixels=32, lines=400, line_rate_hz=5.0),
    )
    assert scan.success, scan.message
    assert suite["graph"].spin_until(
        lambda: any(m.scan_id == scan.scan_id for m in suite["seen"]["lines"]), 60.0
    )
    return scan


def _retracted_end(z: Any) -> float:
    """Tip displacement at the low end of the loop's command range (static gain x command)."""
    low, _ = z.loop.command_range_v
    return float((z.gains @ z.bench.frequency_response([100.0])[0]).real[0]) * low


def test_cancel_retracts_and_the_node_goes_on(suite: dict[str, Any]) -> None:
    z = suite["z"]
    scan = _long_scan_under_way(suite, "grating")
    wrong = _call(suite, srv.AbortScan, "abort_scan", srv.AbortScan.Request(scan_id=999))
    assert not wrong.success and "scan 999 is not running" in wrong.message
    reply = _call(suite, srv.AbortScan, "abort_scan", srv.AbortScan.Request())
    assert reply.success, reply.message
    final = _final(suite, scan.scan_id)
    assert final.state == msg.ScanStatus.CANCELLED and 0 < final.lines_done < 400
    assert final.retracted_z_m == pytest.approx(_retracted_end(z), rel=0.05)
    again = _call(suite, srv.AbortScan, "abort_scan", srv.AbortScan.Request())
    assert not again.success and "no scan is running" in again.message


def test_parameters_are_checked(suite: dict[str, Any]) -> None:
    z = suite["z"]
    result = z.set_parameters([api.Parameter("controller.structure", value="PID")])[0]
    assert not result.successful and "structure 'PID' is not one of" in result.reason
    result = z.set_parameters([api.Parameter("design.gain_margin_db", value=50.0)])[0]
    assert not result.successful
    result = z.set_parameters([api.Parameter("design.gain_margin_db", value=8.0)])[0]
    assert result.successful and z.bounds.gain_margin_db == 8.0


def test_a_node_stopped_mid_scan_leaves_the_tube_retracted(suite: dict[str, Any]) -> None:
    """Last in this module: the node is asked to stop (as SIGINT/SIGTERM do) while a scan
    runs; the scan ends CANCELLED with the tube at its retracted end."""
    z = suite["z"]
    scan = _long_scan_under_way(suite, "terraces")
    z.stop()
    final = _final(suite, scan.scan_id)
    assert final.state == msg.ScanStatus.CANCELLED
    assert final.retracted_z_m == pytest.approx(_retracted_end(z), rel=0.05)
    assert not z.scan_thread.is_alive()

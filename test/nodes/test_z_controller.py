"""The z_controller node on a graph with the five nodes: design from the measurement, scans
with lines, images and status, cancel, refusals."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import yaml
from suite_nodes import call_service, five_nodes

from tube_modal_ros.config import default_config
from tube_modal_ros.messages.bags import scan_from_bag
from tube_modal_ros.messages.convert import frequency_response_to_msg
from tube_modal_ros.nodes.bag_recorder import BagRecorderNode
from tube_modal_ros.nodes.z_controller import ZControllerNode
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import action, msg, sensor_msgs, srv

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
    assert "margin" in reply.binding and " kHz" in reply.binding and not reply.export_yaml

    bits = _call(
        suite,
        srv.DesignZLoop,
        "design_z_loop",
        srv.DesignZLoop.Request(structure="IRC", export_sections=True, export_bits=4),
    )
    assert (
        not bits.success and "export_bits must be 0 (float64) or in [8, 64], got 4" in bits.message
    )
    exported = _call(
        suite,
        srv.DesignZLoop,
        "design_z_loop",
        srv.DesignZLoop.Request(structure="IRC", export_sections=True, export_bits=18),
    )
    assert exported.success, exported.message
    data = yaml.safe_load(exported.export_yaml)
    assert data["format"] == "tube_modal_ros/z_controller/1" and data["structure"] == "IRC"
    assert data["quantisation"]["bits"] == 18 and data["sample_rate_hz"] == 1e6
    assert data["margins"]["worst"]["modulus_margin"] >= 0.5
    assert len(data["paths"]["measurement"]["sections"]) == 1  # the damping filter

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

    def whole() -> bool:  # scan_image comes at most once a second, and at the end
        images = suite["seen"]["image"]
        return bool(images) and bool(
            np.isfinite(np.frombuffer(bytes(images[-1].data), dtype="<f4")).all()
        )

    assert graph.spin_until(whole, 10.0)
    image = suite["seen"]["image"][-1]
    assert (image.encoding, image.height, image.width, image.step) == ("32FC1", 5, 32, 128)
    pixels = np.frombuffer(bytes(image.data), dtype="<f4").reshape(5, 32)
    assert np.allclose(pixels[4], np.asarray(lines[4].height_trace, dtype=np.float32))
    heights = np.asarray([m.height_trace for m in lines])
    assert np.ptp(heights) == pytest.approx(20e-9, rel=0.3)  # the grating's step shows
    counts = suite["recorder"].recorder.counts
    assert graph.spin_until(lambda: counts[f"/{NS}/scan_line"] >= 5, 10.0)
    statuses = sum(s.scan_id == scan.scan_id for s in suite["seen"]["status"])
    assert graph.spin_until(lambda: counts[f"/{NS}/scan_status"] >= statuses, 10.0)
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


def _set_gains(suite: dict[str, Any], gains: Any) -> Any:
    reply = _call(suite, srv.SetGains, "set_gains", srv.SetGains.Request(gains=list(gains)))
    assert reply.success, reply.message
    z = suite["z"]
    assert suite["graph"].spin_until(lambda: np.allclose(z.gains, gains), 10.0)
    return reply


def test_a_set_gains_during_the_design_is_not_designed_for(suite: dict[str, Any]) -> None:
    """The race: gains changed while the design runs; the controller is not applied (it was
    designed for other gains) and a scan is refused until a design for the new gains."""
    graph, z, client = suite["graph"], suite["z"], suite["client"]
    if z.design_gains is None:
        pytest.skip("needs the design of the test before")
    designed = z.design_gains.copy()
    designer = client.create_client(srv.DesignZLoop, "design_z_loop")
    assert graph.spin_until(designer.service_is_ready, 10.0)
    future = designer.call_async(srv.DesignZLoop.Request(structure="I+notch", apply=True))
    assert graph.spin_until(lambda: z.state == "designing", 30.0)
    _set_gains(suite, 0.5 * designed)
    reply = graph.spin_until_future_complete(future, 120.0)
    assert reply is not None and not reply.success
    assert "changed during the design" in reply.message and "not applied" in reply.message
    assert np.array_equal(z.design_gains, designed)
    scan = _call(suite, srv.RunScan, "run_scan", srv.RunScan.Request(sample="grating"))
    assert not scan.success and "changed since the controller was designed" in scan.message
    _set_gains(suite, designed)


def test_a_gain_change_under_a_scan_stops_it_with_the_reason(suite: dict[str, Any]) -> None:
    z = suite["z"]
    designed = z.design_gains.copy()
    scan = _long_scan_under_way(suite, "grating")
    _set_gains(suite, 0.5 * designed)
    final = _final(suite, scan.scan_id)
    assert final.state == msg.ScanStatus.FAILED, final.message
    assert "section gains in force changed under the scan" in final.message
    assert final.retracted_z_m == pytest.approx(_retracted_end(z) * 2.0, rel=0.05)
    _set_gains(suite, designed)


def test_a_second_writer_of_gains_or_response_is_refused(suite: dict[str, Any]) -> None:
    """A forged latched section_gains ('retune (on trial)', 3 x the gains) and a forged
    frequency_response (H x 0.5) change neither the z controller nor the optimizer."""
    graph, z, optimizer = suite["graph"], suite["z"], suite["gain_optimizer"]
    gains, source, response = z.gains.copy(), z.gains_source, z.response
    forger = graph.node("forger", NS)
    fake_gains = forger.create_publisher(msg.SectionGains, "section_gains", api.LATCHED)
    fake_response = forger.create_publisher(
        msg.FrequencyResponse, "frequency_response", api.LATCHED
    )
    rejected = z.health.counts.get("rejected_blocks", 0)
    try:
        assert graph.spin_until(lambda: z.count_publishers("section_gains") >= 2, 10.0)
        assert graph.spin_until(lambda: z.count_publishers("frequency_response") >= 2, 10.0)
        fake_gains.publish(msg.SectionGains(gains=list(3 * gains), source="retune (on trial)"))
        forged = frequency_response_to_msg(
            dataclasses.replace(response, h=0.5 * response.h), 99, "forger"
        )
        fake_response.publish(forged)
        assert graph.spin_until(
            lambda: z.health.counts.get("rejected_blocks", 0) >= rejected + 2, 10.0
        )
        assert "section_gains has 2 writers" in z.health.last_error or (
            "frequency_response has 2 writers" in z.health.last_error
        )
        assert np.array_equal(z.gains, gains) and z.gains_source == source
        assert z.response is response
        assert not optimizer.gains_source.endswith("(on trial)")
    finally:
        forger.destroy_node()


def test_the_measured_margins_are_enforced_against_a_lying_sole_writer(
    suite: dict[str, Any],
) -> None:
    """A response that is the only one on its topic but halves the plant: the design's
    controller is twice too strong; measured on the bench it misses the gain margin and is
    not applied."""
    graph, z = suite["graph"], suite["z"]
    liar_ns = "liar"
    lone = graph.add(ZControllerNode(context=graph.context, namespace=liar_ns))
    liar = graph.node("liar", liar_ns)
    try:
        gains_pub = liar.create_publisher(msg.SectionGains, "section_gains", api.LATCHED)
        response_pub = liar.create_publisher(
            msg.FrequencyResponse, "frequency_response", api.LATCHED
        )
        gains_pub.publish(msg.SectionGains(gains=list(z.gains), source="retune"))
        halved = dataclasses.replace(z.response, h=0.5 * z.response.h)
        response_pub.publish(frequency_response_to_msg(halved, 7, "liar"))
        assert graph.spin_until(lambda: lone.response is not None, 20.0)
        reply = call_service(
            graph,
            liar,
            srv.DesignZLoop,
            "design_z_loop",
            srv.DesignZLoop.Request(structure="I+notch", apply=True),
            300.0,
        )
        assert reply is not None and not reply.success, reply
        assert "measured on the bench, gain margin" in reply.message
        assert reply.measured_gain_margin_db < 6.0 <= reply.gain_margin_db
        assert lone.design is None and lone.loop is None
    finally:
        liar.destroy_node()
        lone.destroy_node()


def test_a_scan_is_bounded_before_it_starts(suite: dict[str, Any], tmp_path: Any) -> None:
    z = suite["z"]

    def refused(**fields: Any) -> str:
        reply = _call(suite, srv.RunScan, "run_scan", srv.RunScan.Request(**fields))
        assert not reply.success, fields
        return reply.message

    assert "16777216 pixels, more than the 4194304" in refused(pixels=4096, lines=4096)
    assert "longer than the 3600 s a scan may take" in refused(line_rate_hz=1e-6, lines=10)
    assert "more than 4194304: scan at 0.119 lines/s or faster" in refused(
        line_rate_hz=0.01, lines=10
    )
    outside = refused(sample="/etc/passwd")
    assert "outside scan.sample_root" in outside
    assert refused(sample="/no/such/file.npy") == outside.replace(
        "/etc/passwd", "/no/such/file.npy"
    )
    assert "outside scan.out_root" in refused(out_dir="/tmp/elsewhere-zc")
    blocker = z.out_root / f"zc-file-{tmp_path.name}"
    blocker.write_text("")
    try:
        assert "is a file, not a folder" in refused(out_dir=blocker.name)
    finally:
        blocker.unlink()
    goal = action.Scan.Goal(pixels=4096, lines=4096)
    assert z.on_scan_goal(goal) == api.GoalResponse.REJECT
    assert z.on_scan_goal(action.Scan.Goal(pixels=32, lines=4)) == api.GoalResponse.ACCEPT
    assert z.state == "idle"


def test_a_long_scan_is_aborted_within_2_s_and_says_what_happened(
    suite: dict[str, Any],
) -> None:
    """1024 lines of 1024 px at 0.3 lines/s (57 min of scanning, 1.7 M samples a line)."""
    graph, z, client = suite["graph"], suite["z"], suite["client"]
    aborter = client.create_client(srv.AbortScan, "abort_scan")  # matched before the clock runs
    assert graph.spin_until(aborter.service_is_ready, 10.0)
    start = time.time()
    scan = _call(
        suite,
        srv.RunScan,
        "run_scan",
        srv.RunScan.Request(sample="grating", pixels=1024, lines=1024, line_rate_hz=0.3),
    )
    assert scan.success, scan.message
    assert scan.scan_id >= int(start)  # ids from the start time: no repeat after a restart
    assert graph.spin_until(  # into the lines: the next one is 3.3 M loop samples long
        lambda: any(m.scan_id == scan.scan_id for m in suite["seen"]["lines"]), 120.0
    )
    asked = time.monotonic()
    reply = graph.spin_until_future_complete(aborter.call_async(srv.AbortScan.Request()), 30.0)
    took = time.monotonic() - asked
    assert reply is not None
    assert reply.success, reply.message
    assert took < 2.0, took
    assert f"scan {scan.scan_id} ended CANCELLED" in reply.message
    assert "the tube was retracted to z =" in reply.message
    final = _final(suite, scan.scan_id)
    assert final.state == msg.ScanStatus.CANCELLED and z.state == "idle"


def test_scan_status_carries_the_tracking_figures_so_far(suite: dict[str, Any]) -> None:
    scan = _call(
        suite,
        srv.RunScan,
        "run_scan",
        srv.RunScan.Request(sample="grating", pixels=32, lines=4, line_rate_hz=20.0),
    )
    assert scan.success, scan.message
    final = _final(suite, scan.scan_id)
    running = [
        s
        for s in suite["seen"]["status"]
        if s.scan_id == scan.scan_id and s.state == msg.ScanStatus.RUNNING and s.lines_done
    ]
    assert [s.lines_done for s in running] == [1, 2, 3, 4]
    assert all(0 < s.tracking_rms_m <= s.tracking_max_m for s in running)
    assert running[-1].tracking_rms_m == pytest.approx(final.tracking_rms_m, rel=1e-9)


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

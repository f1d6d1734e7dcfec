"""Bags: a live sweep recorded and analysed offline, stored definitions, faults, SIGTERM."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from tube_modal_ros.errors import BagError
from tube_modal_ros.identification.frf import per_line
from tube_modal_ros.messages.bags import bag_topics, sweep_from_bag
from tube_modal_ros.messages.convert import frequency_response_from_msg, signal_block
from tube_modal_ros.nodes.amplifier import AmplifierNode
from tube_modal_ros.nodes.bag_recorder import BagRecorderNode
from tube_modal_ros.nodes.frf_identifier import FrfIdentifierNode
from tube_modal_ros.nodes.plant_sim import PlantSimNode
from tube_modal_ros.nodes.sensor import SensorNode
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import msg, srv
from tube_modal_ros.runtime.testing import TestGraph, fresh_domain_id, run_cli
from tube_modal_ros.tuning.retune import gains_from_measurement

warnings.simplefilter("ignore", ThinShellWarning)
ROOT = Path(__file__).resolve().parents[2]
PLANT: dict[str, float] = {}  # what the last recorded sweep's plant was


def _record_sweep(
    tmp_path: Path, storage: str, extra: tuple[str, ...] = (), statuses: list | None = None
) -> tuple[Path, object]:
    bag = tmp_path / f"bag_{storage}"
    args = [
        "--ros-args",
        "-p",
        f"bag.path:={bag}",
        "-p",
        f"bag.storage:={storage}",
        "-p",
        "sweep.periods:=60",
        "-p",
        "sweep.transient_periods:=5",
        *(item for parameter in extra for item in ("-p", parameter)),
    ]
    statuses = [] if statuses is None else statuses
    with TestGraph(threads=4, args=args) as graph:
        for cls in (AmplifierNode, PlantSimNode, SensorNode, FrfIdentifierNode):
            node = graph.add(cls(context=graph.context, namespace="tube"))
            if isinstance(node, PlantSimNode):
                PLANT["static_m_per_v"] = float(node.model.static_gain().sum())
        recorder = graph.add(BagRecorderNode(context=graph.context, namespace="tube"))
        client = graph.node("client", "tube")
        live: list = []
        client.create_subscription(
            msg.FrequencyResponse, "frequency_response", live.append, api.LATCHED
        )
        client.create_subscription(msg.SweepStatus, "sweep_status", statuses.append, 50)
        run = client.create_client(srv.RunSweep, "run_sweep")
        assert graph.spin_until(run.service_is_ready, 10)
        reply = graph.spin_until_future_complete(
            run.call_async(srv.RunSweep.Request(per_section=True)), 30
        )
        assert reply.success
        counts = recorder.recorder.counts
        assert graph.spin_until(lambda: bool(live) and any(s.state == 2 for s in statuses), 60)
        assert graph.spin_until(
            lambda: (
                counts["/tube/frequency_response"] >= 1
                and counts["/tube/sweep_status"] >= len(statuses)
            ),
            10,
        )
        recorder.destroy_node()  # closes the bag
    return bag, frequency_response_from_msg(live[-1])


@pytest.mark.slow
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorded_sweep_analysed_offline_equals_live(tmp_path: Path, storage: str) -> None:
    bag, live = _record_sweep(tmp_path, storage)
    sweep = sweep_from_bag(bag)
    offline = per_line(sweep.excitation, sweep.measured, inputs=sweep.inputs)
    both = np.isfinite(live.h)
    assert np.array_equal(both, np.isfinite(offline.h))
    assert np.abs(offline.h[both] - live.h[both]).max() <= 1e-9 * np.abs(live.h[both]).max()
    assert np.allclose(offline.coherence, live.coherence, atol=1e-12)
    g_live = gains_from_measurement(live, (2,)).section_gains
    g_off = gains_from_measurement(offline, (2,)).section_gains
    assert np.abs(g_live - g_off).max() <= 1e-9 * np.abs(g_live).max()
    # analyze reports the static gain and stroke before and after the stroke objective's
    # gains; the plant's static gain is the truth for "before"
    report = run_cli("analyze", str(bag), "--json", "--stroke-span-v", "100", timeout=120)
    assert report.returncode == 0, report.stderr
    figures = json.loads(report.stdout)
    print({k: figures[k] for k in figures if "static" in k or "stroke" in k})
    exact = PLANT["static_m_per_v"]
    assert figures["static_before_nm_per_v"] == pytest.approx(exact * 1e9, rel=0.01)
    assert figures["stroke_before_um"] == pytest.approx(exact * 100 * 1e6, rel=0.01)
    gains = np.asarray(figures["stroke_gains"])
    assert gains.min() >= 0.0 and gains.max() == pytest.approx(1.0)
    assert 0.25 < figures["static_after_nm_per_v"] / figures["static_before_nm_per_v"] < 1.0
    assert figures["stroke_after_um"] == pytest.approx(
        figures["static_after_nm_per_v"] * 100 * 1e-3, rel=1e-9
    )
    assert [m for m, _ in figures["tradeoff"]] == [-6.0, -3.0, 0.0, 1.0, 2.0, 3.0, 6.0]


def test_odd_multisine_sweep_reports_the_slew_limit_live_and_offline(tmp_path: Path) -> None:
    """An odd multisine through the nodes with the amplifier slew-limited at 4 V/us: the
    sweep's status names odd distortion far over the noise and even distortion at it, and
    ``tube-modal analyze`` of the recorded bag finds the same levels and the same response."""
    statuses: list = []
    # 250 Hz lines: an odd multisine on five channels puts each channel on one bin in twelve
    extra = (
        "sweep.excitation:=odd_multisine",
        "slew_rate_v_per_us:=4.0",
        "sweep.resolution_hz:=250.0",
        "sweep.periods:=30",
    )
    bag, live = _record_sweep(tmp_path, "mcap", extra, statuses)
    done = next(s for s in statuses if s.state == msg.SweepStatus.DONE)
    assert done.excitation == "odd_multisine"
    odd, even = (float(v) for v in re.findall(r"(?:odd|even) ([+-]\d+\.\d) dB", done.message))
    print(done.message)
    assert odd > 20.0 and abs(even) < 3.0, done.message
    sweep = sweep_from_bag(bag)
    offline = per_line(sweep.excitation, sweep.measured, inputs=sweep.inputs)
    both = np.isfinite(live.h)
    assert np.array_equal(both, np.isfinite(offline.h))
    assert np.abs(offline.h[both] - live.h[both]).max() <= 1e-9 * np.abs(live.h[both]).max()
    report = run_cli("analyze", str(bag), "--json", timeout=120)
    assert report.returncode == 0, report.stderr
    figures = json.loads(report.stdout)
    assert figures["excitation"] == "odd_multisine"
    assert figures["odd_distortion_db"] == pytest.approx(odd, abs=0.06)
    assert figures["even_distortion_db"] == pytest.approx(even, abs=0.06)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_decodes_with_only_its_stored_definitions(tmp_path: Path, storage: str) -> None:
    bag, _ = _record_sweep(tmp_path, storage)
    with AnyReader([bag]) as reader:  # nothing registered: definitions come from the bag
        kinds = {c.topic: c.msgtype for c in reader.connections}
        assert kinds["/tube/section_command"] == "tube_modal_ros/msg/SignalBlock"
        seen = 0
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            seen += 1
            if connection.topic == "/tube/measured_displacement":
                assert message.channels == 1 and message.unit == "m"
        # 65 periods of 2000 samples in 20000-sample blocks on four signal topics, the
        # statuses and the estimate
        assert seen == sum(info.msgcount for info in reader.topics.values()) > 4 * 7
        qos = [c.ext.offered_qos_profiles for c in reader.connections]
        assert all(qos)


def test_truncated_corrupt_and_incomplete_bags_give_bag_errors(tmp_path: Path) -> None:
    bag, _ = _record_sweep(tmp_path, "mcap")
    broken = tmp_path / "broken"
    shutil.copytree(bag, broken)
    data = next(broken.glob("*.mcap"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 3])
    with pytest.raises(BagError, match=r"broken"):
        sweep_from_bag(broken)
    garbage = tmp_path / "garbage"
    shutil.copytree(bag, garbage)
    next(garbage.glob("*.mcap")).write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(BagError, match="garbage.*cannot be read"):
        sweep_from_bag(garbage)
    with pytest.raises(BagError, match="does not exist"):
        sweep_from_bag(tmp_path / "nowhere")


def test_missing_topic_lists_the_topics_present(tmp_path: Path) -> None:
    from tube_modal_ros.messages.bags import BagRecorder

    path = tmp_path / "partial"
    recorder = BagRecorder(path, {"/tube/section_gains": "tube_modal_ros/msg/SectionGains"})
    recorder.write("/tube/section_gains", msg.SectionGains(gains=[1.0]))
    recorder.close()
    assert bag_topics(path) == {"/tube/section_gains": ("tube_modal_ros/msg/SectionGains", 1)}
    with pytest.raises(
        BagError,
        match=r"no sweep_status topic; topics present: "
        r"\['/tube/section_gains'\]",
    ):
        sweep_from_bag(path)


@pytest.mark.slow
def test_recorder_killed_with_sigterm_keeps_every_reliable_message(tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    domain = fresh_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tube_modal_ros.cli",
            "run",
            "bag_recorder",
            "--namespace",
            "tube",
            "--ros-args",
            "-p",
            f"bag.path:={bag}",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    sent = 0
    with TestGraph(domain_id=domain) as graph:
        node = graph.node("talker", "tube")
        pub = node.create_publisher(msg.SignalBlock, "measured_displacement", api.SIGNAL)
        assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 30)
        for k in range(300):
            pub.publish(signal_block(k * 1000, np.full(1000, float(k)), 1e6, unit="m", sweep_id=7))
            sent += 1
        assert pub.wait_for_acknowledgments(20.0)
        child.send_signal(signal.SIGTERM)
        _, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    topics = bag_topics(bag)
    assert topics["/tube/measured_displacement"][1] == sent


def test_replay_through_frf_identifier_reproduces_the_live_response(tmp_path: Path) -> None:
    from tube_modal_ros.nodes.bag_player import BagPlayerNode

    bag, live = _record_sweep(tmp_path, "mcap")
    args = [
        "--ros-args",
        "-p",
        f"play.bag:={bag}",
        "-p",
        "play.mode:=respond",
        "-p",
        "sweep.periods:=60",
        "-p",
        "sweep.transient_periods:=5",
    ]
    with TestGraph(threads=4, args=args) as graph:
        graph.add(FrfIdentifierNode(context=graph.context, namespace="replay"))
        player = graph.add(BagPlayerNode(context=graph.context, namespace="replay"))
        client = graph.node("client", "replay")
        replayed: list = []
        client.create_subscription(
            msg.FrequencyResponse, "frequency_response", replayed.append, api.LATCHED
        )
        run = client.create_client(srv.RunSweep, "run_sweep")
        assert graph.spin_until(run.service_is_ready, 10)
        reply = graph.spin_until_future_complete(
            run.call_async(srv.RunSweep.Request(per_section=True)), 30
        )
        assert reply.success
        assert graph.spin_until(lambda: bool(replayed), 60)
        assert player.health.counts["answered_blocks"] > 0
    again = frequency_response_from_msg(replayed[-1])
    both = np.isfinite(live.h)
    assert np.abs(again.h[both] - live.h[both]).max() <= 1e-9 * np.abs(live.h[both]).max()


def test_timed_playback_with_remapping_and_time_range(tmp_path: Path) -> None:
    from tube_modal_ros.nodes.bag_player import BagPlayerNode

    bag, _ = _record_sweep(tmp_path, "sqlite3")
    recorded = bag_topics(bag)["/tube/measured_displacement"][1]
    args = [
        "--ros-args",
        "-p",
        f"play.bag:={bag}",
        "-p",
        "play.rate:=0.0",
        "-p",
        "play.remap:=[/tube/measured_displacement:=/copy/measured]",
    ]
    with TestGraph(args=args) as graph:
        player = graph.add(BagPlayerNode(context=graph.context, namespace="tube"))
        listener = graph.node("listener")
        got: list = []
        listener.create_subscription(
            msg.SignalBlock,
            "/copy/measured",
            got.append,
            api.QoSProfile(history=api.HistoryPolicy.KEEP_ALL),
        )
        assert graph.spin_until(lambda: player.done and len(got) == recorded, 30)
    assert [b.first_sample for b in got] == sorted(b.first_sample for b in got)

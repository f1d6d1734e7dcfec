"""Hostile input and faults against the running suite: regression tests grouped by what they
protect (blocks, responses, concurrent calls, requests, configuration, shutdown, bags).

Each test drives the real nodes over real DDS (in one process, or as ``tube-modal run``
processes where a signal or a process exit is the point) and asserts the behaviour: the
input is refused with a reason that names the value, or counted, and the node goes on.
"""

from __future__ import annotations

import functools
import math
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from suite_nodes import call_service, five_nodes

from tube_modal_ros.config import default_config
from tube_modal_ros.errors import BagError, ConfigError, ParameterError
from tube_modal_ros.identification.kinds import SWEPT
from tube_modal_ros.messages.bags import BagRecorder, read_messages, sweep_from_bag
from tube_modal_ros.messages.convert import float64_array, signal_block
from tube_modal_ros.nodes.amplifier import AmplifierNode
from tube_modal_ros.nodes.frf_identifier import _ID_EPOCH_S, FrfIdentifierNode
from tube_modal_ros.nodes.plant_sim import PlantSimNode
from tube_modal_ros.nodes.sensor import SensorNode
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.domains import participants_on
from tube_modal_ros.runtime.interfaces import msg, srv
from tube_modal_ros.runtime.testing import TestGraph, fresh_domain_id, private_domain_id, run_cli
from tube_modal_ros.suite import Suite, SuiteClient

warnings.simplefilter("ignore", ThinShellWarning)
NS = "tube"
ROOT = Path(__file__).resolve().parents[2]
SHORT = 0.03  # s: a short sweep (10 transient periods + 5 averaged at 500 Hz lines)


@pytest.fixture
def suite():
    with TestGraph(threads=6) as graph:
        nodes = five_nodes(graph, NS)
        client = graph.node("hostile", NS)
        yield graph, nodes, client


_call = functools.partial(call_service, timeout=60.0)


def _sweep_done(graph, client, **fields) -> None:
    """A valid sweep after the hostile input still ends DONE."""
    statuses: list = []
    client.create_subscription(msg.SweepStatus, "sweep_status", statuses.append, 50)
    reply = _call(
        graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request(duration_s=SHORT, **fields)
    )
    assert reply.success, reply.message
    assert graph.spin_until(
        lambda: any(
            s.sweep_id == reply.sweep_id and s.state == msg.SweepStatus.DONE for s in statuses
        ),
        60,
    )


def _counts(node) -> dict:
    return dict(node.health.counts)


# Blocks: size, range, time stamps ---------------------------------------------------------
INPUTS = {
    "command": ("amplifier", 1),
    "section_command": ("amplifier", 5),
    "section_voltages": ("plant_sim", 5),
    "displacement": ("sensor", 1),
}


@pytest.mark.parametrize("topic", sorted(INPUTS))
def test_huge_finite_and_far_and_oversized_blocks_are_counted(suite, topic) -> None:
    graph, nodes, client = suite
    name, channels = INPUTS[topic]
    node = nodes[name]
    pub = client.create_publisher(msg.SignalBlock, topic, api.SIGNAL)
    assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 10)
    before = node.health.counts.get("rejected_blocks", 0)
    huge = signal_block(0, np.full((2, channels), 1e308), 1e6)  # its sum overflows
    far = signal_block(0, np.zeros((10, channels)), 1e6)
    far.first_sample = 3 * 10**15  # its time stamp would be past int32 seconds
    big = signal_block(0, np.zeros((1_000_001, channels)), 1e6)  # over max_block_samples
    empty = signal_block(0, np.zeros((0, channels)), 1e6)
    for block in (huge, far, big, empty):
        pub.publish(block)
    # far, big and empty are refused everywhere; the huge one is clipped (amplifier),
    # saturated (sensor) or refused (plant_sim: beyond model.voltage_limit_v).
    assert graph.spin_until(lambda: node.health.counts.get("rejected_blocks", 0) >= before + 3, 20)
    assert node.health.counts.get("callback_errors", 0) == 0
    errors = node.health.last_error
    assert "max_block_samples" in errors or "time stamp" in errors or "no samples" in errors
    _sweep_done(graph, client)


# Frequency responses ----------------------------------------------------------------------
def test_frequency_response_with_wrong_coherence_length_is_refused(suite) -> None:
    graph, nodes, client = suite
    optimizer = nodes["gain_optimizer"]
    pub = client.create_publisher(msg.FrequencyResponse, "frequency_response", api.LATCHED)
    assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 10)
    pub.publish(
        msg.FrequencyResponse(
            sweep_id=5,
            frequency=float64_array([1e3, 2e3]),
            inputs=["section_1"],
            output="tip",
            real=float64_array([1.0, 1.0]),
            imag=float64_array([0.0, 0.0]),
            coherence=float64_array([1.0]),
        )
    )
    assert graph.spin_until(lambda: optimizer.health.counts.get("rejected_blocks", 0) >= 1, 10)
    assert "coherence" in optimizer.health.last_error
    assert optimizer.health.counts.get("callback_errors", 0) == 0


# Concurrent calls -------------------------------------------------------------------------
def test_concurrent_applying_calls_are_answered_and_only_successes_apply(suite) -> None:
    graph, _, client = suite
    applied: list = []
    client.create_subscription(msg.SectionGains, "section_gains", applied.append, api.LATCHED)
    _sweep_done(graph, client, per_section=True)  # a per-section measurement to optimise on
    clients = [client.create_client(srv.OptimizeGains, "optimize_gains") for _ in range(8)]
    retunes = [client.create_client(srv.Retune, "retune") for _ in range(4)]
    assert graph.spin_until(lambda: all(c.service_is_ready() for c in clients + retunes), 10)
    applied.clear()
    start = time.monotonic()
    futures = [
        (c, c.call_async(srv.OptimizeGains.Request(apply=True, positive=True)))
        for c in clients
        for _ in range(20)
    ] + [(c, c.call_async(srv.Retune.Request(positive=True, duration_s=SHORT))) for c in retunes]
    assert graph.spin_until(lambda: all(f.done() for _, f in futures), 15.0)
    elapsed = time.monotonic() - start
    replies = [f.result() for _, f in futures]
    ok = [r for r in replies if r.success]
    refused = [r for r in replies if not r.success]
    print(f"{len(replies)} concurrent calls answered in {elapsed:.2f} s: {len(ok)} succeeded")
    assert ok and all(r.message.startswith("busy") for r in refused), [r.message for r in refused]
    sources = {"optimize_gains", "retune"}
    assert graph.spin_until(
        lambda: len([g for g in applied if g.source in sources]) >= len(ok), 10
    )
    assert len([g for g in applied if g.source in sources]) == len(ok)


# Restarted and forged nodes ---------------------------------------------------------------
def _stale_estimate(client, sweep_id: int):
    """A latched estimate under the id the next sweep will use, from a writer of the test."""
    stale = client.create_publisher(msg.FrequencyResponse, "frequency_response", api.LATCHED)
    stale.publish(
        msg.FrequencyResponse(
            sweep_id=sweep_id,
            frequency=float64_array([1e3]),
            inputs=["command"],
            output="tip",
            real=float64_array([9.0]),
            imag=float64_array([0.0]),
            coherence=float64_array([1.0]),
        )
    )
    return stale


def test_a_restarted_identifier_is_not_confused_with_the_old_one(suite) -> None:
    graph, nodes, client = suite
    old = nodes["frf_identifier"]
    first_id = old.next_id
    graph.executor.remove_node(old)
    old.destroy_node()
    assert graph.spin_until(lambda: client.count_publishers("sweep_status") == 0, 10)
    # Ids count in tenths of a second from the start: a restart comes at least that late.
    assert graph.spin_until(lambda: int((time.time() - _ID_EPOCH_S) * 10) > first_id, 1)
    new = graph.add(FrfIdentifierNode(context=graph.context, namespace=NS))
    nodes["frf_identifier"] = new
    assert new.next_id > first_id
    # A stale estimate under the id the new node will use, from a writer that has left since,
    # must not stand in for its sweep.
    optimizer = nodes["gain_optimizer"]
    stale = _stale_estimate(client, new.next_id)
    assert graph.spin_until(lambda: new.next_id in optimizer.sweeps.responses, 10)
    client.destroy_publisher(stale)
    assert graph.spin_until(lambda: optimizer.count_publishers("frequency_response") == 1, 10)
    reply = _call(
        graph, client, srv.Retune, "retune", srv.Retune.Request(positive=True), timeout=120
    )
    assert reply.success, reply.message
    assert reply.peak_before_db[1] - reply.peak_after_db[1] >= 20


def test_a_forged_estimate_writer_fails_the_retune_naming_it(suite) -> None:
    graph, nodes, client = suite
    optimizer = nodes["gain_optimizer"]
    forged = _stale_estimate(client, nodes["frf_identifier"].next_id)
    try:
        assert graph.spin_until(lambda: optimizer.count_publishers("frequency_response") == 2, 10)
        reply = _call(
            graph, client, srv.Retune, "retune", srv.Retune.Request(positive=True), timeout=120
        )
        assert not reply.success
        assert f"/{NS}/frequency_response has 2 writers" in reply.message, reply.message
        assert f"/{NS}/{client.get_name()}" in reply.message, reply.message
        assert f"/{NS}/frf_identifier" in reply.message, reply.message
    finally:
        client.destroy_publisher(forged)


# Requests: sweeps, retunes, gains ---------------------------------------------------------
@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"duration_s": math.nan}, "duration_s"),
        ({"duration_s": math.inf}, "duration_s"),
        ({"duration_s": 1e9}, "duration_s"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"amplitude_v": 1e6}, "amplitude_v"),
        ({"frequency_max_hz": 1e7}, "frequency_max_hz"),
        ({"excitation": "square"}, "multisine, odd_multisine, chirp"),
        (
            {"frequency_min_hz": 5e4, "frequency_max_hz": 2e4},
            "frequency_min_hz < frequency_max_hz",
        ),
    ],
)
def test_run_sweep_refuses_out_of_range_requests(suite, fields, named) -> None:
    graph, _, client = suite
    reply = _call(graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request(**fields))
    assert not reply.success and named in reply.message, reply.message
    _sweep_done(graph, client)


def test_a_sweep_whose_drive_was_clipped_says_so(suite) -> None:
    graph, nodes, client = suite
    statuses: list = []
    client.create_subscription(msg.SweepStatus, "sweep_status", statuses.append, 50)
    results = {}
    for amplitude in (5.0, 100.0):  # 100 V rms peaks far beyond the [-30, 130] V limits
        reply = _call(
            graph,
            client,
            srv.RunSweep,
            "run_sweep",
            srv.RunSweep.Request(duration_s=SHORT, amplitude_v=amplitude, per_section=True),
        )
        assert reply.success, reply.message
        assert graph.spin_until(
            lambda r=reply: any(
                s.sweep_id == r.sweep_id and s.state == msg.SweepStatus.DONE for s in statuses
            ),
            60,
        )
        results[amplitude] = next(
            s.message
            for s in statuses
            if s.sweep_id == reply.sweep_id and s.state == msg.SweepStatus.DONE
        )
    assert "distorted" not in results[5.0], results[5.0]
    assert "drive distorted" in results[100.0] and "clipped" in results[100.0], results[100.0]
    assert nodes["frf_identifier"].health.counts.get("distorted_sweeps") == 1


def test_every_excitation_named_in_run_sweep_srv_runs() -> None:
    text = (ROOT / "srv" / "RunSweep.srv").read_text()
    line = next(row for row in text.splitlines() if row.startswith("string excitation"))
    listed = line.split("#", 1)[1].split(";", 1)[0].replace(" or ", ",").split(",")
    kinds = [k.strip() for k in listed if k.strip()]
    assert kinds == list(SWEPT)  # the service names every kind of the excitation table
    with TestGraph(threads=4) as graph:
        for cls in (AmplifierNode, PlantSimNode, SensorNode, FrfIdentifierNode):
            graph.add(cls(context=graph.context, namespace=NS))
        client = graph.node("hostile", NS)
        for kind in kinds:
            _sweep_done(graph, client, excitation=kind)


def test_retune_refuses_bad_durations_and_changes_nothing(suite) -> None:
    graph, nodes, client = suite
    before = nodes["amplifier"].device.gains.copy()
    for duration in (-1.0, math.nan):
        reply = _call(graph, client, srv.Retune, "retune", srv.Retune.Request(duration_s=duration))
        assert not reply.success and "duration_s" in reply.message, reply.message
    assert np.array_equal(nodes["amplifier"].device.gains, before)


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"source": 7}, "source must be 0"),
        ({"source": 1, "suppress_modes": [1]}, "mode 1 is the one kept"),
        ({"source": 1, "suppress_modes": [0]}, "numbered from 1"),
        ({"source": 1, "suppress_modes": [99]}, "suppress modes 2 to 30"),
        ({"source": 1, "case_number": 9}, "case_number must be 0 to 4"),
    ],
)
def test_optimize_gains_refuses_bad_requests(suite, fields, named) -> None:
    graph, _, client = suite
    reply = _call(
        graph, client, srv.OptimizeGains, "optimize_gains", srv.OptimizeGains.Request(**fields)
    )
    assert not reply.success and named in reply.message, reply.message


def test_start_up_gains_are_checked_as_set_gains_checks_them() -> None:
    with TestGraph(args=["--ros-args", "-p", "gains:=[100.0,100.0,100.0,100.0,100.0]"]) as graph:
        with pytest.raises(ParameterError, match="past the hard limits"):
            AmplifierNode(context=graph.context, namespace=NS)


def test_a_restarted_amplifier_keeps_its_gains_in_the_gains_file(tmp_path) -> None:
    path = tmp_path / "gains.json"
    args = ["--ros-args", "-p", f"gains_file:={path}"]
    tuned = [1.0, 0.0, 0.8861, 0.0, 0.7519]
    with TestGraph(args=args) as graph:
        amplifier = graph.add(AmplifierNode(context=graph.context, namespace=NS))
        client = graph.node("caller", NS)
        reply = _call(graph, client, srv.SetGains, "set_gains", srv.SetGains.Request(gains=tuned))
        assert reply.success, reply.message
        np.testing.assert_allclose(amplifier.device.gains, tuned)
    with TestGraph(args=args) as graph:
        amplifier = graph.add(AmplifierNode(context=graph.context, namespace=NS))
        np.testing.assert_allclose(amplifier.device.gains, tuned)
        assert list(amplifier.get_parameter("gains").value) == pytest.approx(tuned)
        latched: list = []
        graph.node("reader", NS).create_subscription(
            msg.SectionGains, "section_gains", latched.append, api.LATCHED
        )
        assert graph.spin_until(lambda: latched, 10.0)
        assert latched[-1].source == "restored"
        np.testing.assert_allclose(latched[-1].gains, tuned)
    # A file that is not a gains file, or gains past the limits, stop the start with a reason.
    path.write_text('{"gains": [100.0, 100.0, 100.0, 100.0, 100.0]}')
    with TestGraph(args=args) as graph:
        with pytest.raises(ParameterError, match=r"gains in .*gains.json.*past the hard limits"):
            AmplifierNode(context=graph.context, namespace=NS)
    path.write_text("not json")
    with TestGraph(args=args) as graph:
        with pytest.raises(ParameterError, match=r"is not a gains file.*remove it"):
            AmplifierNode(context=graph.context, namespace=NS)


# Configuration files and parameters -------------------------------------------------------
BAD_CONFIGS = {
    "channel_of_section": (
        "sections:\n        channel_of_section: ['a', 1, 1, 1, 1]",
        "list of finite integers",
    ),
    "damping": ("damping:\n        modal_damping_ratios: ['x']", "list of finite numbers"),
    "ranges": ("sections:\n        z_ranges_mm: ['a', 'b']", "list of finite numbers"),
    "material": ("material: 42", "preset name or a mapping"),
    "length_mm": ("tube:\n        length_mm: 1.0e+300", "must be finite and at most"),
    "typo": ("tube:\n        lenght_mm: 31.0", "did you mean 'scanner.tube.length_mm'"),
    "count": ("sections:\n        count: true", "integer from 1 to 100"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_bad_scanner_configuration_is_refused_alike_by_model_and_nodes(case, tmp_path) -> None:
    body, named = BAD_CONFIGS[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(f"/**:\n  ros__parameters:\n    scanner:\n      {body}\n")
    done = run_cli("model", "--params-file", str(path), timeout=120)
    assert done.returncode == 2 and named in done.stderr and "Traceback" not in done.stderr
    key = {"damping": "modal_damping_ratios", "ranges": "z_ranges_mm", "typo": "lenght_mm"}
    with TestGraph(args=["--ros-args", "--params-file", str(path)]) as graph:
        for cls in (AmplifierNode, PlantSimNode):  # the nodes that read scanner.*
            with pytest.raises((ConfigError, ParameterError)) as refused:
                cls(context=graph.context, namespace=NS)
            assert key.get(case, case) in str(refused.value), refused.value


def test_binary_parameter_file_is_refused_in_one_line(tmp_path) -> None:
    path = tmp_path / "binary.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    for command in (
        ["model", "--params-file", str(path)],
        ["run", "sensor", "--params-file", str(path)],
    ):
        done = run_cli(
            *command, timeout=120, env={**os.environ, "ROS_DOMAIN_ID": str(private_domain_id())}
        )
        assert done.returncode == 2, done.stderr
        assert "not UTF-8 text" in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_node_parameter_typo_is_refused_with_the_closest_name() -> None:
    with TestGraph(args=["--ros-args", "-p", "sensor.bandwith_hz:=5e4"]) as graph:
        with pytest.raises(ParameterError, match="did you mean 'sensor.bandwidth_hz'"):
            SensorNode(context=graph.context, namespace=NS)


# Shutdown during a sweep or a retune ------------------------------------------------------
def test_destroying_the_identifier_mid_sweep_publishes_aborted(suite) -> None:
    graph, nodes, client = suite
    statuses: list = []
    client.create_subscription(msg.SweepStatus, "sweep_status", statuses.append, 50)
    graph.executor.remove_node(nodes["plant_sim"])  # the sweep can never finish
    nodes["plant_sim"].destroy_node()
    reply = _call(graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request())
    assert reply.success
    identifier = nodes["frf_identifier"]
    identifier.stop()
    assert graph.spin_until(
        lambda: any(
            s.sweep_id == reply.sweep_id and s.state == msg.SweepStatus.ABORTED for s in statuses
        ),
        5,
    )


def test_a_sweep_can_be_aborted_and_the_next_one_runs(suite) -> None:
    graph, nodes, client = suite
    statuses: list = []
    client.create_subscription(msg.SweepStatus, "sweep_status", statuses.append, 50)
    nothing = _call(graph, client, srv.AbortSweep, "abort_sweep", srv.AbortSweep.Request())
    assert not nothing.success and "no sweep is running" in nothing.message
    started = _call(graph, client, srv.RunSweep, "run_sweep", srv.RunSweep.Request(duration_s=5.0))
    wrong = _call(
        graph,
        client,
        srv.AbortSweep,
        "abort_sweep",
        srv.AbortSweep.Request(sweep_id=started.sweep_id + 1),
    )
    assert not wrong.success and "is not running" in wrong.message
    done = _call(
        graph,
        client,
        srv.AbortSweep,
        "abort_sweep",
        srv.AbortSweep.Request(sweep_id=started.sweep_id),
    )
    assert done.success, done.message
    assert graph.spin_until(
        lambda: any(
            s.sweep_id == started.sweep_id and s.state == msg.SweepStatus.ABORTED for s in statuses
        ),
        5,
    )
    _sweep_done(graph, client)
    counts = nodes["frf_identifier"].health.counts
    assert counts.get("sweeps_aborted") == 1 and not counts.get("sweeps_failed"), counts


def _children(suite: Suite) -> dict:
    return dict(
        zip(
            ["amplifier", "plant_sim", "sensor", "frf_identifier", "gain_optimizer"],
            suite.children,
            strict=True,
        )
    )


@pytest.mark.slow
@pytest.mark.parametrize("node", ["gain_optimizer", "frf_identifier"])
def test_sigterm_during_a_retune_ends_the_node_within_2_s(node) -> None:
    domain = fresh_domain_id()
    with Suite(default_config("pt130"), domain_id=domain, processes=True) as suite:
        client = SuiteClient(domain_id=domain)
        statuses: list = []
        try:
            client.on_progress = statuses.append
            box: dict = {}
            worker = threading.Thread(
                target=lambda: box.setdefault(
                    "reply",
                    _try(lambda: client.call("retune", srv.Retune.Request(duration_s=5.0), 120)),
                ),
                daemon=True,
            )
            worker.start()
            deadline = time.monotonic() + 60
            while not any(s.state == msg.SweepStatus.RUNNING for s in statuses):
                assert time.monotonic() < deadline, "no sweep started"
                time.sleep(0.05)
            child = _children(suite)[node]
            start = time.monotonic()
            child.send_signal(signal.SIGTERM)
            child.wait(timeout=30)
            took = time.monotonic() - start
            print(f"{node} ended {took:.2f} s after SIGTERM during a retune")
            assert took <= 2.0
            if node == "frf_identifier":
                deadline = time.monotonic() + 5
                while not any(s.state == msg.SweepStatus.ABORTED for s in statuses):
                    assert time.monotonic() < deadline, "no ABORTED status"
                    time.sleep(0.05)
            worker.join(30)
        finally:
            client.close()


def _try(call):
    try:
        return call()
    except Exception as exc:
        return exc


# Bags -------------------------------------------------------------------------------------
def test_play_ends_when_the_bag_ends(tmp_path) -> None:
    bag = tmp_path / "small"
    recorder = BagRecorder(bag, {"/tube/section_gains": "tube_modal_ros/msg/SectionGains"})
    for k in range(3):
        recorder.write("/tube/section_gains", msg.SectionGains(gains=[1.0] * 5, source=f"r{k}"))
    recorder.close()
    done = run_cli(
        "play",
        str(bag),
        "--rate",
        "0",
        timeout=60,
        env={**os.environ, "ROS_DOMAIN_ID": str(private_domain_id())},
    )
    assert done.returncode == 0, done.stderr


def test_corrupt_bag_records_give_a_clear_error(tmp_path) -> None:
    from rosbags.rosbag2 import Writer

    from tube_modal_ros.runtime.interfaces import definitions

    bag = tmp_path / "corrupt"
    with Writer(bag, version=8) as writer:
        status = writer.add_connection(
            "/tube/sweep_status", "tube_modal_ros/msg/SweepStatus", typestore=definitions.typestore
        )
        measured = writer.add_connection(
            "/tube/measured_displacement",
            "tube_modal_ros/msg/SignalBlock",
            typestore=definitions.typestore,
        )
        writer.write(measured, 1, b"\x00\x01\x00\x00\xff\xff\xff\x7f")
        writer.write(status, 2, b"\x00\x01\x00\x00garbage")
    with pytest.raises(BagError, match=r"record 0 of /tube/\w+ \(time stamp \d+ ns\)"):
        read_messages(bag)
    with pytest.raises(BagError, match="cannot be decoded"):
        sweep_from_bag(bag)
    done = run_cli("analyze", str(bag), timeout=120)
    assert done.returncode == 2 and "cannot be decoded" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


# The participant limit --------------------------------------------------------------------
@pytest.mark.slow
def test_participant_limit_is_explained_in_one_line() -> None:
    domain = fresh_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "TUBE_MODAL_MAX_PARTICIPANTS": "0"}
    first = subprocess.Popen(
        [sys.executable, "-m", "tube_modal_ros.cli", "run", "sensor"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while participants_on(domain) < 1 and first.poll() is None:  # the first sensor is up
            assert time.monotonic() < deadline, "the first sensor never joined the domain"
        second = run_cli("run", "sensor", env=env, timeout=60)
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=30)
    assert second.returncode == 2, second.stderr
    assert "TUBE_MODAL_MAX_PARTICIPANTS=0" in second.stderr and "Traceback" not in second.stderr


# A retune checks itself on the verifying sweep --------------------------------------------
@pytest.mark.slow
def test_a_retune_that_fails_its_verification_restores_the_gains() -> None:
    # A mode-1 bound of zero cannot be met by any new drive: the verification must fail.
    with TestGraph(threads=6, args=["--ros-args", "-p", "retune.max_mode1_shift:=0.0"]) as graph:
        nodes = five_nodes(graph, NS)
        client = graph.node("caller", NS)
        before = nodes["amplifier"].device.gains.copy()
        reply = _call(
            graph, client, srv.Retune, "retune", srv.Retune.Request(positive=True), timeout=120
        )
        assert not reply.success
        assert "verification failed: " in reply.message, reply.message
        assert "mode 1 moved" in reply.message and "previous gains are restored" in reply.message
        # The peaks measured are still reported, every band mode's, with their uncertainties.
        count = len(reply.natural_frequency)
        assert count >= 2 and len(reply.peak_after_db) == len(reply.peak_after_std_db) == count
        assert all(0 < s < 1 for s in reply.peak_before_std_db + reply.peak_after_std_db)
        np.testing.assert_array_equal(nodes["amplifier"].device.gains, before)
        assert nodes["gain_optimizer"].health.counts.get("retunes_undone") == 1


def test_a_diagnostic_warning_passes_but_its_record_stays(graph) -> None:  # type: ignore[no-untyped-def]
    """A refused block warns (level 1) for the hold time, then the level is OK again with
    the count and the last error kept in the status."""
    from tube_modal_ros.nodes.sensor import SensorNode
    from tube_modal_ros.runtime.interfaces import diagnostic_msgs

    node = graph.add(SensorNode(context=graph.context, namespace="warn"))
    seen: list = []
    probe = graph.node("probe", "warn")
    probe.create_subscription(diagnostic_msgs.DiagnosticArray, "/diagnostics", seen.append, 10)
    node.health.reject("block 0", ValueError("NaN in channel 1"))

    def status() -> object:
        mine = [s for m in seen for s in m.status if s.name.startswith("/warn/sensor")]
        return mine[-1] if mine else None

    node.health.publish()
    assert graph.spin_until(lambda: status() is not None, 10.0)
    assert status().level in (1, b"\x01")
    node.health.warn_hold_s = 0.0
    seen.clear()
    node.health.publish()
    assert graph.spin_until(lambda: status() is not None, 10.0)
    final = status()
    assert final.level in (0, b"\x00")
    assert "ok; last error" in final.message and "NaN in channel 1" in final.message
    values = {v.key: v.value for v in final.values}
    assert values["rejected_blocks"] == "1"

"""SIGTERM to each node during a sweep, repeatedly: every node exits within 2 s, and the
recorder's bag keeps every measured block up to the last one DDS delivered (mcap, sqlite3).

``TUBE_MODAL_FAULT_REPEATS`` sets the repeats per node (default 6; more for a longer soak).
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml

from tube_modal_ros.config import default_config
from tube_modal_ros.errors import ServiceTimeoutError
from tube_modal_ros.messages.bags import read_messages
from tube_modal_ros.nodes import GRAPH
from tube_modal_ros.runtime.domains import lease_domain
from tube_modal_ros.runtime.interfaces import diagnostic_msgs, msg, srv
from tube_modal_ros.runtime.testing import run_cli
from tube_modal_ros.suite import SuiteClient, run_command

REPEATS = int(os.environ.get("TUBE_MODAL_FAULT_REPEATS", "6"))
NODES = GRAPH
FINE = 5000  # samples per block where a test counts the blocks of one sweep
RECORDER_EXIT_S = 5.0
NS = "tube"


class Graph:
    """The suite's nodes as ``tube-modal run`` processes on one private domain."""

    def __init__(self) -> None:
        self.lease = lease_domain()
        self.domain = self.lease.domain_id
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(self.domain), "OPENBLAS_NUM_THREADS": "1"}
        self.children: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, *extra: str) -> subprocess.Popen[bytes]:
        timing = ("-p", "sweep.timeout_s:=1.0", "-p", "sweep.start_retry_s:=0.2")
        command = run_command(name, default_config("pt130"), NS, *timing, *extra)
        child = subprocess.Popen(
            command, env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        self.children[name] = child
        return child

    def start_suite(
        self, block: int | None = None, frf: tuple[str, ...] = ()
    ) -> tuple[SuiteClient, list]:
        """Start the five nodes (with ``block`` samples per sweep block, if given, and the
        frf_identifier's arguments ``frf``); a client and the list its sweep statuses go to."""
        for name in NODES:
            extra = ("-p", f"sweep.block_samples:={block}") if block else ()
            self.start(name, *(extra + frf if name == "frf_identifier" else ()))
        client = SuiteClient(domain_id=self.domain)
        statuses: list = []
        client.on_progress = statuses.append
        return client, statuses

    def term(self, name: str) -> float:
        """SIGTERM node ``name``; seconds until it exited (status 0)."""
        child = self.children.pop(name)
        start = time.monotonic()
        child.send_signal(signal.SIGTERM)
        _, err = child.communicate(timeout=30)
        took = time.monotonic() - start
        assert child.returncode == 0, err.decode()[-2000:]
        return took

    def close(self) -> None:
        for child in self.children.values():
            child.send_signal(signal.SIGINT)
        for child in self.children.values():
            try:
                child.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                child.kill()
        self.lease.release()


def _running(sweep: int, statuses: list, progress: float) -> bool:
    """Wait until ``sweep`` reached ``progress``; False if it ended first."""
    deadline = time.monotonic() + 60
    while not any(
        s.sweep_id == sweep and s.state == msg.SweepStatus.RUNNING and s.progress >= progress
        for s in list(statuses)
    ):
        if _ended(sweep, statuses):
            return False
        assert time.monotonic() < deadline, f"sweep {sweep} made no progress"
        time.sleep(0.02)
    return True


def _ended(sweep: int, statuses: list) -> bool:
    final = (msg.SweepStatus.DONE, msg.SweepStatus.FAILED, msg.SweepStatus.ABORTED)
    return any(s.sweep_id == sweep and s.state in final for s in list(statuses))


def _wait_ended(sweep: int, statuses: list, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not _ended(sweep, statuses):
        assert time.monotonic() < deadline, f"sweep {sweep} never ended"
        time.sleep(0.02)


def _sweep_under_way(client: SuiteClient, statuses: list, progress: float = 0.05) -> int:
    """Start a 2 s sweep that is seen to progress (a node just restarted may not be
    discovered yet: its first sweep then fails, and another is started)."""
    deadline = time.monotonic() + 90
    while True:
        request = srv.RunSweep.Request(per_section=True, duration_s=2.0)
        reply = client.call("run_sweep", request, 30)
        if reply.success and _running(int(reply.sweep_id), statuses, progress):
            return int(reply.sweep_id)
        assert time.monotonic() < deadline, reply.message
        time.sleep(0.2)


@pytest.mark.parametrize("target", NODES)
def test_sigterm_during_a_sweep_ends_each_node_within_2_s(target) -> None:
    graph = Graph()
    client, statuses = graph.start_suite()
    times = []
    try:
        for _ in range(REPEATS):
            if target not in graph.children:
                graph.start(target)
            if target == "gain_optimizer":
                assert client.clients["retune"].wait_for_service(timeout_sec=60)
                seen = len(statuses)
                threading.Thread(
                    target=lambda: _quiet(
                        lambda: client.call("retune", srv.Retune.Request(duration_s=2.0), 60)
                    ),
                    daemon=True,
                ).start()
                deadline = time.monotonic() + 60
                while not any(s.state == msg.SweepStatus.RUNNING for s in statuses[seen:]):
                    assert time.monotonic() < deadline
                    time.sleep(0.02)
                sweep = next(
                    s.sweep_id for s in statuses[seen:] if s.state == msg.SweepStatus.RUNNING
                )
            else:
                sweep = _sweep_under_way(client, statuses)
            times.append(graph.term(target))
            _wait_ended(sweep, statuses)
        print(f"{target}: exit after SIGTERM mid-sweep, {REPEATS} times: max {max(times):.2f} s")
        assert max(times) <= 2.0, times
    finally:
        client.close()
        graph.close()


def _quiet(call) -> None:
    try:
        call()
    except Exception:  # the optimizer was terminated under the call: expected
        pass


class RecorderReports:
    """The recorder's health reports (once a second from a constructed node): after its
    first one, a new recorder process is past start-up, its readers and signal handlers in
    place."""

    def __init__(self, client: SuiteClient) -> None:
        self.seen = threading.Event()
        client.node.create_subscription(
            diagnostic_msgs.DiagnosticArray, "/diagnostics", self._on_diagnostics, 10
        )

    def _on_diagnostics(self, array: object) -> None:
        if any("bag_recorder" in s.hardware_id for s in array.status):  # type: ignore[attr-defined]
            self.seen.set()

    def start(self, graph: Graph, *extra: str) -> subprocess.Popen[bytes]:
        """Start a recorder and wait for its first report."""
        self.seen.clear()
        child = graph.start("bag_recorder", *extra)
        assert self.seen.wait(60), "the recorder never reported"
        time.sleep(0.3)  # the sensor's writer matches the recorder's reader as we did
        return child


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigterm_to_the_recorder_keeps_every_delivered_block(storage, tmp_path: Path) -> None:
    graph = Graph()
    client, statuses = graph.start_suite(block=FINE)
    reports = RecorderReports(client)
    times = []
    try:
        for k in range(REPEATS):
            bag = tmp_path / f"{storage}_{k}"
            reports.start(graph, "-p", f"bag.path:={bag}", "-p", f"bag.storage:={storage}")
            sweep = _sweep_under_way(client, statuses, progress=0.3)
            times.append(graph.term("bag_recorder"))
            # A sweep whose first blocks came back late is restarted from sample 0
            # (sweep.start_retry_s): both copies of those blocks are in the bag.
            blocks = sorted(
                {
                    m.first_sample
                    for topic, _, _, m in read_messages(bag)
                    if topic.endswith("/measured_displacement") and m.sweep_id == sweep
                }
            )
            # Blocks before the recorder's readers were matched never reached it; from the
            # first one it got to the cut, none may be missing.
            assert len(blocks) >= 10, blocks
            steps = {b - a for a, b in itertools.pairwise(blocks)}
            assert steps <= {FINE}, f"gap in the recorded blocks: {sorted(steps)}"
            _wait_ended(sweep, statuses)
        print(f"bag_recorder ({storage}): {REPEATS} cuts, max exit {max(times):.2f} s, no gap")
        # The recorder first writes everything sent before the signal (its backlog): it gets
        # longer than the 2 s of the other nodes on a machine that is busy elsewhere.
        assert max(times) <= RECORDER_EXIT_S, times
    finally:
        client.close()
        graph.close()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkill_leaves_a_bag_that_reindex_recovers(storage, tmp_path: Path) -> None:
    graph = Graph()
    client, statuses = graph.start_suite(block=FINE)
    bag = tmp_path / "killed"
    try:
        recorder = RecorderReports(client).start(
            graph, "-p", f"bag.path:={bag}", "-p", f"bag.storage:={storage}"
        )
        sweep = _sweep_under_way(client, statuses, progress=0.5)
        time.sleep(0.6)  # past the recorder's next commit (sqlite3) and chunk (mcap)
        recorder.kill()
        recorder.wait(timeout=10)
        graph.children.pop("bag_recorder")
    finally:
        client.close()
        graph.close()
    assert not (bag / "metadata.yaml").exists()
    done = run_cli("reindex", str(bag), "--json", timeout=120)
    assert done.returncode == 0, done.stderr
    blocks = sorted(  # distinct blocks: a restarted sweep sends its first blocks twice
        {
            m.first_sample
            for topic, _, _, m in read_messages(bag)
            if topic.endswith("/measured_displacement") and m.sweep_id == sweep
        }
    )
    print(f"reindex ({storage}): {len(blocks)} measured blocks recovered after SIGKILL")
    assert len(blocks) >= 10
    assert {b - a for a, b in itertools.pairwise(blocks)} <= {FINE}
    assert (tmp_path / "killed.unindexed").is_dir()
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    files = info["relative_file_paths"]
    assert files == [f"killed.{'mcap' if storage == 'mcap' else 'db3'}"], files
    assert all((bag / name).is_file() for name in files)
    assert not list(tmp_path.glob("*reindexing*"))


def test_a_stalled_recorder_gets_every_block_of_the_sweep(tmp_path: Path) -> None:
    """SIGSTOP of the recorder for 1 s mid-sweep: the writers wait for it (keep-all signal
    streams), so the sweep ends DONE and the bag holds every one of its blocks."""
    graph = Graph()
    patient = ("-p", "sweep.timeout_s:=30.0", "-p", f"sweep.block_samples:={FINE}")
    for name in NODES:
        graph.start(name, *(patient if name == "frf_identifier" else ()))
    client = SuiteClient(domain_id=graph.domain)
    statuses: list = []
    client.on_progress = statuses.append
    bag = tmp_path / "stalled"
    try:
        recorder = RecorderReports(client).start(graph, "-p", f"bag.path:={bag}")
        sweep = _sweep_under_way(client, statuses, progress=0.1)
        recorder.send_signal(signal.SIGSTOP)
        time.sleep(1.0)
        recorder.send_signal(signal.SIGCONT)
        _wait_ended(sweep, statuses, timeout=120)
        final = [s for s in statuses if s.sweep_id == sweep][-1]
        assert final.state == msg.SweepStatus.DONE, final.message
        time.sleep(0.5)  # the recorder takes the sweep's last blocks
        graph.term("bag_recorder")
    finally:
        client.close()
        graph.close()
    blocks = [
        m.first_sample
        for topic, _, _, m in read_messages(bag)
        if topic.endswith("/measured_displacement") and m.sweep_id == sweep
    ]
    total = int(final.total_samples)
    # a sweep restarted at its start sends its first blocks twice: count distinct ones
    assert sorted(set(blocks)) == list(range(0, total, FINE)), "blocks missing from the bag"


def test_a_sweep_times_out_on_the_bench_not_on_its_own_stall() -> None:
    """SIGSTOP of the frf_identifier for 3 s mid-sweep, with ``sweep.timeout_s`` 1 s (a busy
    PC descheduling it): that is not the bench's idle time, and the sweep ends DONE (a
    stalled sensor failing it, and rclpy's executor, in test/ros2/test_stalls.py)."""
    graph = Graph()
    client, statuses = graph.start_suite(block=FINE)
    try:
        sweep = _sweep_under_way(client, statuses, progress=0.1)
        child = graph.children["frf_identifier"]
        child.send_signal(signal.SIGSTOP)
        time.sleep(3.0)
        child.send_signal(signal.SIGCONT)
        _wait_ended(sweep, statuses, timeout=60)
        final = [s for s in statuses if s.sweep_id == sweep][-1]
    finally:
        client.close()
        graph.close()
    assert final.state == msg.SweepStatus.DONE, final.message


class Reports:
    """A node's latest ``/diagnostics`` values."""

    def __init__(self, client: SuiteClient, node: str) -> None:
        self.node = node
        self.values: dict[str, str] = {}
        client.node.create_subscription(
            diagnostic_msgs.DiagnosticArray, "/diagnostics", self._on_diagnostics, 10
        )

    def _on_diagnostics(self, array: object) -> None:
        for status in array.status:  # type: ignore[attr-defined]
            if status.hardware_id.endswith(f"/{self.node}"):
                self.values = {pair.key: pair.value for pair in status.values}

    def after(self, seconds: float) -> dict[str, str]:
        """The values of a report sent at least ``seconds`` from now."""
        time.sleep(seconds)
        self.values = {}
        _until(lambda: bool(self.values), 10, f"the {self.node} never reported")
        return self.values


def test_a_late_answer_to_a_sweeps_start_is_resent_and_its_copies_set_aside() -> None:
    """The sensor stopped for 2 s as a sweep starts, ten times the retry time: the identifier
    sends the first blocks again (a reader may not have been matched yet), the stream starts
    again down the chain, and the answers that come twice are set aside as copies
    (``resent_answers``), not refused. The sweep ends DONE, no block is refused anywhere."""
    graph = Graph()
    client, statuses = graph.start_suite(block=FINE, frf=("-p", "sweep.timeout_s:=10.0"))
    frf, amplifier = Reports(client, "frf_identifier"), Reports(client, "amplifier")
    try:
        _wait_ended(_sweep_under_way(client, statuses), statuses, timeout=60)
        before = frf.after(0.0)
        sensor = graph.children["sensor"]
        sensor.send_signal(signal.SIGSTOP)
        reply = client.call("run_sweep", srv.RunSweep.Request(per_section=True), 30)
        assert reply.success, reply.message
        time.sleep(2.0)
        sensor.send_signal(signal.SIGCONT)
        _wait_ended(int(reply.sweep_id), statuses, timeout=60)
        final = [s for s in statuses if s.sweep_id == reply.sweep_id][-1]
        after, amplified = frf.after(1.0), amplifier.after(0.0)
    finally:
        client.close()
        graph.close()
    assert final.state == msg.SweepStatus.DONE, final.message
    assert after.get("rejected_blocks", "0") == before.get("rejected_blocks", "0"), after
    assert "rejected_blocks" not in amplified, amplified
    restarts = int(after["sweep_restarts"]) - int(before.get("sweep_restarts", "0"))
    assert restarts >= 3, after  # the copies were sent
    copies = int(after["resent_answers"]) - int(before.get("resent_answers", "0"))
    assert copies >= restarts, after  # and their answers set aside


KILL_POINTS = ("drive sweep", "per-section sweep", "gains on trial", "verifying sweep")


def _until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


@pytest.mark.parametrize("point", KILL_POINTS)
def test_sigkill_of_the_optimizer_during_a_retune_leaves_confirmed_gains(point: str) -> None:
    """Killed at each step of a retune, the optimizer never leaves unverified gains in force:
    the amplifier's trial of them runs out and it returns to the confirmed ones."""
    graph = Graph()
    trial = ("-p", "retune.trial_s:=2.0")
    for name in NODES:
        graph.start(name, *(trial if name == "gain_optimizer" else ()))
    client = SuiteClient(domain_id=graph.domain)
    try:
        _until(lambda: bool(client.gains), 60, "no section_gains")
        confirmed = list(client.gains[-1].gains)
        assert client.clients["retune"].wait_for_service(timeout_sec=60)
        client.clients["retune"].call_async(srv.Retune.Request(suppress_modes=[2], positive=True))
        sweeps = {"drive sweep": 1, "per-section sweep": 2, "verifying sweep": 3}
        if point in sweeps:
            _until(lambda: len(client.statuses) >= sweeps[point], 120, f"no {point}")
        else:
            _until(
                lambda: any(g.source.endswith("(on trial)") for g in client.gains),
                120,
                "the retune never put gains on trial",
            )
        graph.children.pop("gain_optimizer").kill()
        _until(
            lambda: not client.gains[-1].source.endswith("(on trial)"),
            30,
            f"gains still on trial: {client.gains[-1].source}",
        )
        latest = client.gains[-1]
        assert list(latest.gains) == confirmed, (latest.source, list(latest.gains))
        tried = any(g.source.endswith("(on trial)") for g in client.gains)
        assert tried == (point in ("gains on trial", "verifying sweep")), point
        if tried:
            assert latest.source.startswith("restored"), latest.source
            reports: list = []
            client.node.create_subscription(
                diagnostic_msgs.DiagnosticArray,
                "/diagnostics",
                lambda a: reports.extend(s for s in a.status if "gain_optimizer" in s.hardware_id),
                10,
            )
            graph.start("gain_optimizer", *trial)  # a new optimizer retunes from there
            _until(lambda: bool(reports), 60, "the new optimizer never reported")
            reply = None
            for _ in range(3):  # a request sent before its server matched is not delivered
                try:
                    reply = client.call(
                        "retune", srv.Retune.Request(suppress_modes=[2], positive=True), 120
                    )
                    break
                except ServiceTimeoutError:
                    continue
            assert reply is not None and reply.success, reply
            _until(lambda: client.gains[-1].source == "retune", 10, client.gains[-1].source)
    finally:
        client.close()
        graph.close()


def test_set_gains_refuses_an_outsized_source_and_a_bad_trial() -> None:
    graph = Graph()
    graph.start("amplifier")
    client = SuiteClient(domain_id=graph.domain)
    try:
        ones = [1.0] * 5
        reply = client.call("set_gains", srv.SetGains.Request(gains=ones, source="x" * 100000), 30)
        assert not reply.success
        assert "at most 200 characters, got 100000" in reply.message
        for bad in (float("nan"), -1.0, 1e9):
            reply = client.call("set_gains", srv.SetGains.Request(gains=ones, trial_s=bad), 30)
            assert not reply.success and "trial_s must be within [0, 120] s" in reply.message
        half = [0.5] * 5
        reply = client.call("set_gains", srv.SetGains.Request(gains=half, trial_s=0.5), 30)
        assert reply.success, reply.message
        _until(lambda: client.gains[-1].source.startswith("restored"), 20, "trial never ended")
        assert list(client.gains[-1].gains) == ones
        trial = client.call("set_gains", srv.SetGains.Request(gains=half, trial_s=0.5), 30)
        assert trial.success and len(trial.trial_token) == 32, trial
        reply = client.call("set_gains", srv.SetGains.Request(gains=half, source="me"), 30)
        assert not reply.success and "only the caller that started the trial" in reply.message
        token = trial.trial_token
        reply = client.call(
            "set_gains", srv.SetGains.Request(gains=half, source="me", trial_token=token), 30
        )
        assert reply.success and reply.trial_token == "", reply
        time.sleep(1.0)
        assert client.gains[-1].source == "me" and list(client.gains[-1].gains) == half
    finally:
        client.close()
        graph.close()


def _reports(client: SuiteClient, node: str) -> list:
    """Every /diagnostics status of ``node`` that ``client`` receives from now on."""
    seen: list = []
    client.node.create_subscription(
        diagnostic_msgs.DiagnosticArray,
        "/diagnostics",
        lambda a: seen.extend(s for s in a.status if s.hardware_id.endswith(f"/{node}")),
        10,
    )
    return seen


def test_a_second_measured_displacement_writer_fails_the_retune_naming_it() -> None:
    graph = Graph()
    client, _ = graph.start_suite()
    try:
        watch = client.node.create_subscription(
            msg.SignalBlock, "measured_displacement", lambda _m: None, 10
        )
        _until(lambda: watch.get_publisher_count() >= 1, 60, "no sensor")
        graph.children["forger"] = subprocess.Popen(
            run_command("sensor", default_config("pt130"), NS, "-r", "__node:=forger"),
            env=graph.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        _until(lambda: watch.get_publisher_count() >= 2, 60, "the forger never appeared")
        reply = client.call("retune", srv.Retune.Request(suppress_modes=[2], positive=True), 300)
        assert not reply.success, reply.message
        assert "/tube/measured_displacement has 2 writers" in reply.message, reply.message
        assert "/tube/forger" in reply.message and "/tube/sensor" in reply.message, reply.message
    finally:
        client.close()
        graph.close()


def test_two_nodes_of_one_name_are_reported() -> None:
    graph = Graph()
    client = SuiteClient(domain_id=graph.domain)
    reports = _reports(client, "amplifier")
    try:
        first = graph.start("amplifier")
        graph.start("amplifier")  # the twin takes the name's entry in graph.children
        graph.children["first amplifier"] = first

        def duplicated() -> bool:
            return any(
                v.key == "duplicate_name" and v.value == "True" and s.level == 1
                for s in list(reports)
                for v in s.values
            )

        _until(duplicated, 60, "no node reported the duplicate name")
    finally:
        client.close()
        graph.close()


def test_a_recorder_stalled_past_its_lease_is_reported_by_the_writers(tmp_path: Path) -> None:
    """SIGSTOP of the recorder for 20 s mid-sweep, longer than its participant's lease (10 s):
    the writers wait for it until DDS declares it gone, then go on without it. The sweep ends
    DONE, and the loss is not silent: the sensor's /diagnostics counts the reader it lost on
    measured_displacement (with a warning that names the topic and the block), and the bag
    is refused for that sweep, naming the blocks it misses."""
    from tube_modal_ros.errors import BagError
    from tube_modal_ros.messages.bags import sweep_from_bag

    graph = Graph()
    patient = ("-p", "sweep.timeout_s:=60.0", "-p", f"sweep.block_samples:={FINE}")
    for name in NODES:
        graph.start(name, *(patient if name == "frf_identifier" else ()))
    client = SuiteClient(domain_id=graph.domain)
    statuses: list = []
    client.on_progress = statuses.append
    sensor: list = []
    client.node.create_subscription(
        diagnostic_msgs.DiagnosticArray,
        "/diagnostics",
        lambda a: sensor.extend(s for s in a.status if s.hardware_id.endswith("/sensor")),
        10,
    )
    bag = tmp_path / "stalled"
    try:
        recorder = RecorderReports(client).start(graph, "-p", f"bag.path:={bag}")
        sweep = _sweep_under_way(client, statuses, progress=0.1)
        recorder.send_signal(signal.SIGSTOP)
        stopped = time.monotonic()
        try:
            _wait_ended(sweep, statuses, timeout=60)
        finally:
            time.sleep(max(0.0, 20.0 - (time.monotonic() - stopped)))
            recorder.send_signal(signal.SIGCONT)
        final = [s for s in statuses if s.sweep_id == sweep][-1]
        assert final.state == msg.SweepStatus.DONE, final.message

        def lost() -> dict:
            for status in reversed(sensor):
                values = {v.key: v.value for v in status.values}
                if "readers_lost.measured_displacement" in values:
                    return values
            return {}

        _until(lambda: bool(lost()), 10, "the sensor never reported the reader it lost")
        values = lost()
        assert int(values["readers_lost.measured_displacement"]) >= 1
        assert "went away before block" in values["last_error"], values["last_error"]
        assert "measured_displacement" in values["last_error"]
        time.sleep(1.0)
        graph.term("bag_recorder")
    finally:
        client.close()
        graph.close()
    with pytest.raises(BagError, match=f"no complete sweep with id {sweep}|missing"):
        sweep_from_bag(bag, sweep)

"""The suite on a Red Pitaya rack: the amplifier and the sensor nodes drive the virtual rack
of three boards (the bench) through ``pyvisa`` over TCP on loopback, in frames; ``plant_sim``
does not run. A board that goes away mid-sweep fails the sweep naming it, with the outputs
of the others off; a sweep whose period the boards cannot play is refused naming the
parameter to set. (The demo through the rack, on two noise seeds: ``test/test_demo.py``.)"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip("pyvisa")
pytest.importorskip("pyvisa_py")

from tube_modal_ros.config import default_config
from tube_modal_ros.instruments.redpitaya_scpi import RackServer, serve_rack
from tube_modal_ros.messages.convert import frequency_response_from_msg
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime.domains import lease_domain
from tube_modal_ros.runtime.interfaces import msg, srv
from tube_modal_ros.runtime.testing import run_cli, sweep_status
from tube_modal_ros.suite import Suite, SuiteClient

warnings.simplefilter("ignore", ThinShellWarning)
pytestmark = pytest.mark.slow


def _params(
    tmp_path: Path, *, seed: int = 0, resolution_hz: float = 488.28125, block: int = 20000
) -> Path:
    """pt130 with the sensor's noise of ``seed``, sweeps of ``resolution_hz`` lines in blocks
    of ``block`` samples."""
    base = yaml.safe_load(Path(default_config("pt130")).read_text())
    nodes = {
        "sensor": {"sensor": {"seed": seed}},
        "frf_identifier": {
            "sweep": {
                "resolution_hz": resolution_hz,
                "amplitude_v": 3.0,
                "timeout_s": 30.0,
                "block_samples": block,
            }
        },
    }
    for name, values in nodes.items():
        entry = base.setdefault(f"/**/{name}", {"ros__parameters": {}})["ros__parameters"]
        for key, value in values.items():
            entry.setdefault(key, {}).update(value)
    path = tmp_path / f"seed{seed}.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


@pytest.fixture
def rack() -> Iterator[RackServer]:
    served = serve_rack(str(default_config("pt130")), boards=3)
    try:
        yield served
    finally:
        served.close()


class _Running:
    """A suite on the rack in this process, with a client."""

    def __init__(self, params: Path, rack: RackServer) -> None:
        self.lease = lease_domain()
        address = ",".join(rack.addresses)
        self.suite = Suite(
            params, domain_id=self.lease.domain_id, instrument="redpitaya",
            instrument_address=address,
        ).start()  # fmt: skip
        self.client = SuiteClient(domain_id=self.lease.domain_id)
        self.statuses: list[Any] = []
        self.client.on_progress = self.statuses.append

    def start(self, duration_s: float = 2.0) -> int:
        reply = self.client.call(
            "run_sweep", srv.RunSweep.Request(per_section=True, duration_s=duration_s), 60.0
        )
        assert reply.success, reply.message
        return int(reply.sweep_id)

    def close(self) -> None:
        self.client.close()
        self.suite.close()
        self.lease.release()

    def wait(self, sweep: int, progress: float = 2.0, timeout: float = 120.0) -> Any:
        """The sweep's status once it reached ``progress`` or ended."""
        return sweep_status(self.statuses, sweep, progress=progress, timeout=timeout)


def test_a_board_that_goes_away_fails_the_sweep_naming_it(
    rack: RackServer, tmp_path: Path
) -> None:
    running = _Running(_params(tmp_path), rack)
    try:
        sweep = running.start()
        status = running.wait(sweep, progress=0.1)
        assert status.state == msg.SweepStatus.RUNNING, status.message
        rack.remove(1)
        ended = running.wait(sweep)
        assert ended.state == msg.SweepStatus.FAILED, ended.message
        assert f"board 1 ({rack.addresses[1]})" in ended.message, ended.message
        time.sleep(0.5)
        for board in (0, 2):  # the boards still there: every output off
            assert not any(g.on for g in rack.rack.boards[board].generators), board
    finally:
        running.close()


def test_a_sweep_the_boards_cannot_play_is_refused_naming_the_setting(
    rack: RackServer, tmp_path: Path
) -> None:
    running = _Running(_params(tmp_path, resolution_hz=500.0), rack)  # 2000 samples
    try:
        sweep = running.start()
        ended = running.wait(sweep)
        assert ended.state == msg.SweepStatus.FAILED, ended.message
        assert "a period of 2000 samples" in ended.message, ended.message
        assert "sweep.resolution_hz to 488.281 Hz" in ended.message, ended.message
        assert not any(g.on for b in rack.rack.boards for g in b.generators)
    finally:
        running.close()


@pytest.mark.parametrize(
    ("settings", "named"),
    [
        ((2, "instrument.boards:=3"), "names 2 boards, instrument.boards is 3"),
        ((2, "instrument.boards:=2"), "5 sections need 3 boards, got 2"),
        ((3, "instrument.decimation:=64"), "samples at 1.95312e+06 S/s"),
        ((3, "instrument.decimation:=12"), "decimation 12"),
    ],
)
def test_a_setting_the_rack_lacks_is_refused_before_start(
    rack: RackServer, settings: tuple[int, str], named: str
) -> None:
    """The sensor on the rack's boards, with settings that do not fit: one line."""
    boards, setting = settings
    address = ",".join(rack.addresses[:boards])
    extra = ["-p", setting]
    done = run_cli(
        "run", "sensor", "--ros-args", "-p", "instrument.kind:=redpitaya",
        "-p", f"instrument.address:={address}", *extra, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("[ERROR]")]
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert named in lines[0], lines[0]
    assert not any(g.on for b in rack.rack.boards for g in b.generators)


def test_blocks_shorter_than_a_period_are_measured_once_the_period_is_whole(
    rack: RackServer, tmp_path: Path
) -> None:
    """Blocks of 1000 samples, periods of 2048: the amplifier loads the period once it has
    come, the sensor measures the first blocks then, in order; the sweep is the bench's."""
    running = _Running(_params(tmp_path, block=1000), rack)
    try:
        sweep = running.start(duration_s=0.1)
        ended = running.wait(sweep)
        assert ended.state == msg.SweepStatus.DONE, ended.message
        deadline = time.monotonic() + 30
        while sweep not in running.client.responses:
            assert time.monotonic() < deadline, "no frequency_response"
            time.sleep(0.05)
        response = frequency_response_from_msg(running.client.responses[sweep])
        exact = rack.rack._bench(1e6).frequency_response(response.frequency_hz)[0]
        good = response.excited[0] & (response.coherence[0] >= 0.99)
        error = np.abs(response.h[0][good] / exact[good] - 1)
        assert good.sum() > 100 and np.median(error) < 0.01, (good.sum(), np.median(error))
        assert rack.rack.violations == []
    finally:
        running.close()


@pytest.mark.parametrize("order", ["blocks first", "a pause in the first period"])
def test_every_block_of_a_sweep_goes_out_in_order(
    rack: RackServer, tmp_path: Path, order: str
) -> None:
    """Three blocks of a sweep and its sweep_status, in either order (two topics). Blocks
    first: the amplifier keeps them until the status says the period, then loads the boards
    and writes all three, none refused as a block outside a stream. Blocks of 1000 samples
    with a pause of 1 s inside the first period of 2048: the block waiting for the rest of
    its period is the stream's last activity (the idle check, ``instrument.idle_s`` 5 s, once
    ended the stream there, measuring from before it)."""
    from tube_modal_ros.messages.convert import signal_block
    from tube_modal_ros.runtime import api

    running = _Running(_params(tmp_path), rack)
    node = running.client.node
    try:
        got: list[Any] = []
        node.create_subscription(msg.SignalBlock, "section_voltages", got.append, api.SIGNAL)
        drive = node.create_publisher(msg.SignalBlock, "section_command", api.SIGNAL)
        status = node.create_publisher(msg.SweepStatus, "sweep_status", 50)
        deadline = time.monotonic() + 30
        while drive.get_subscription_count() == 0 or status.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the amplifier never matched"
            time.sleep(0.05)
        sweep, cycle = 4242, 2048
        block = 20000 if order == "blocks first" else 1000
        n = np.arange(3 * block)
        period = 0.5 * np.sin(2 * np.pi * np.outer(n % cycle, np.arange(1, 6)) / cycle)
        running_status = msg.SweepStatus(
            sweep_id=sweep, state=msg.SweepStatus.RUNNING, excitation="multisine",
            channels=5, cycle_samples=cycle, total_samples=3 * block,
        )  # fmt: skip
        if order != "blocks first":
            status.publish(running_status)
            time.sleep(0.5)
        for first in range(0, 3 * block, block):
            drive.publish(signal_block(first, period[first : first + block], 1e6, sweep_id=sweep))
            if first == 0:
                time.sleep(1.0)  # blocks first: they wait for the status; else a pause
        if order == "blocks first":
            status.publish(running_status)
        deadline = time.monotonic() + 30
        while len({g.first_sample for g in got if g.sweep_id == sweep}) < 3:
            assert time.monotonic() < deadline, [g.first_sample for g in got]
            time.sleep(0.05)
        assert [g.first_sample for g in got if g.sweep_id == sweep] == [0, block, 2 * block]
    finally:
        running.close()

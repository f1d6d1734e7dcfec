"""The suite on an NI-DAQmx device: the amplifier and the sensor nodes drive the virtual NI
device (the bench) through the real ``nidaqmx`` client over gRPC on loopback, ``plant_sim``
does not run. A sweep through it is the simulated suite's sweep; every fault ends the sweep
FAILED naming NI's error, with the outputs read back from the device at 0 V; a setting the
device lacks stops the node before it starts, in one line."""

from __future__ import annotations

import os
import signal
import subprocess
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip("nidaqmx")
pytest.importorskip("grpc")

from tube_modal_ros.config import default_config
from tube_modal_ros.instruments.nidaqmx_server import serve
from tube_modal_ros.instruments.virtual_nidaqmx import VirtualDaq
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.runtime.domains import lease_domain
from tube_modal_ros.runtime.interfaces import msg, srv
from tube_modal_ros.runtime.testing import run_cli, sweep_status
from tube_modal_ros.suite import Suite, SuiteClient, run_command

warnings.simplefilter("ignore", ThinShellWarning)
pytestmark = pytest.mark.slow
NS = "tube"


class Device:
    """The virtual NI device of a parameter file, served on loopback."""

    def __init__(self, params: str | Path, clock: str = "virtual", watchdog: bool = True) -> None:
        self.daq = VirtualDaq.for_parameters(str(params), clock=clock, watchdog=watchdog)
        self.server, port, self.calls = serve(self.daq)
        self.address = f"127.0.0.1:{port}"

    def kill(self) -> None:
        """The device server gone, at once."""
        self.server.stop(0).wait()


@pytest.fixture
def device() -> Iterator[Device]:
    served = Device(default_config("pt130"))
    try:
        yield served
    finally:
        served.kill()


def _sweep(params: str | Path, **suite: Any) -> Any:
    """One per-section sweep of a suite started in this process: its response."""
    lease = lease_domain()
    try:
        with Suite(params, domain_id=lease.domain_id, **suite):
            client = SuiteClient(domain_id=lease.domain_id)
            try:
                return client.sweep(per_section=True)[1]
            finally:
                client.close()
    finally:
        lease.release()


def _patient_params(tmp_path: Path) -> Path:
    """pt130 with the timeouts of a busy machine (the nodes share this process with the
    device): what a sweep measures does not depend on them."""
    base = yaml.safe_load(Path(default_config("pt130")).read_text())
    nodes = {
        "amplifier": {"instrument": {"watchdog_s": 10.0, "idle_s": 30.0}},
        "sensor": {"instrument": {"idle_s": 30.0}},
        "frf_identifier": {"sweep": {"timeout_s": 60.0, "start_retry_s": 5.0}},
    }
    for name, values in nodes.items():
        base.setdefault(f"/**/{name}", {"ros__parameters": {}})["ros__parameters"].update(values)
    path = tmp_path / "patient.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


def test_a_sweep_through_the_device_is_the_simulated_sweep(device: Device, tmp_path: Path) -> None:
    params = _patient_params(tmp_path)
    real = _sweep(params, instrument="nidaqmx", instrument_address=device.address)
    simulated = _sweep(params)
    # The device's analogue side is the bench plant_sim, amplifier and sensor simulate: the
    # same response through the DAQ, line by line.
    assert np.array_equal(real.frequency_hz, simulated.frequency_hz)
    scale = np.nanmax(np.abs(simulated.h))
    np.testing.assert_allclose(real.h, simulated.h, rtol=0, atol=1e-9 * scale, equal_nan=True)
    np.testing.assert_allclose(real.coherence, simulated.coherence, atol=1e-9, equal_nan=True)
    # The bench's exact response, as the demo checks it.
    bench = device.daq.bench
    exact = bench.frequency_response(real.frequency_hz)[0]
    good = real.excited[0] & (real.coherence[0] >= 0.99)
    ratio = real.h[0][good] / exact[good]
    assert good.sum() >= 200
    assert np.abs(np.abs(ratio) - 1).max() <= 0.01
    assert np.degrees(np.abs(np.angle(ratio))).max() <= 1.0
    # Blocks through the stream writer and reader; the stream ended at 0 V.
    assert device.calls.count("WriteAnalogF64") >= 25
    assert device.calls.count("ReadAnalogF64") >= 25
    assert "WriteAnalogF64" in device.calls and "StopTask" in device.calls
    assert np.array_equal(device.daq.outputs_v(), np.zeros(5))


class Graph:
    """amplifier, sensor and frf_identifier as ``tube-modal run`` processes on a device."""

    def __init__(self, params: Path, address: str, *device_args: str) -> None:
        self.lease = lease_domain()
        self.env = {
            **os.environ,
            "ROS_DOMAIN_ID": str(self.lease.domain_id),
            "OPENBLAS_NUM_THREADS": "1",
        }
        self.children: dict[str, subprocess.Popen[bytes]] = {}
        for name in ("amplifier", "sensor", "frf_identifier"):
            device = ("-p", "instrument.kind:=nidaqmx", "-p", f"instrument.address:={address}")
            extra = (*device, *device_args) if name != "frf_identifier" else ()
            command = run_command(name, params, NS, *extra)
            self.children[name] = subprocess.Popen(
                command, env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
            )
        self.client = SuiteClient(domain_id=self.lease.domain_id)
        self.statuses: list[Any] = []
        self.client.on_progress = self.statuses.append

    def start_sweep(self, duration_s: float) -> int:
        """A sweep started (asked again while a device is still coming up after a fault:
        the sweep is refused until it is active)."""
        deadline = time.monotonic() + 30
        while True:
            request = srv.RunSweep.Request(per_section=True, duration_s=duration_s)
            reply = self.client.call("run_sweep", request, 60)
            if reply.success or "not active" not in reply.message:
                break
            assert time.monotonic() < deadline, reply.message
            time.sleep(0.1)
        assert reply.success, reply.message
        return int(reply.sweep_id)

    def wait(self, sweep: int, *, progress: float = 2.0, timeout: float = 60.0) -> Any:
        """The sweep's status once it reached ``progress`` or ended."""
        return sweep_status(self.statuses, sweep, progress=progress, timeout=timeout)

    def close(self) -> None:
        self.client.close()
        for child in self.children.values():
            if child.poll() is None:
                child.send_signal(signal.SIGCONT)
                child.send_signal(signal.SIGINT)
        for child in self.children.values():
            try:
                child.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                child.kill()
        self.lease.release()


def _slow_params(tmp_path: Path, input_buffer: int) -> Path:
    """pt130 at 50 kS/s in blocks of 12 500 samples, 16 in flight: 4 s of output ahead of
    the input, and an input buffer of ``input_buffer`` samples; only a stall of seconds, not
    a busy machine, runs either dry."""
    base = yaml.safe_load(Path(default_config("pt130")).read_text())
    base["/**"]["ros__parameters"].update({"sample_rate_hz": 5e4})
    nodes = {
        "amplifier": {
            "bandwidth_hz": 10e3,
            "phase_reference_hz": 10e3,
            # a watchdog and an idle time that outlast the stalls: the underrun is what is seen
            "instrument": {"prefill_samples": 200_000, "watchdog_s": 20.0, "idle_s": 30.0},
        },
        "sensor": {
            "sensor": {"bandwidth_hz": 10e3},
            "instrument": {"buffer_samples": input_buffer, "idle_s": 30.0},
        },
        "frf_identifier": {
            "sweep": {
                "frequency_max_hz": 20e3,
                "block_samples": 12_500,
                "in_flight": 16,
                "timeout_s": 30.0,
                "start_retry_s": 10.0,  # the first answer waits for the prefill
                "max_duration_s": 120.0,
            }
        },
    }
    for name, values in nodes.items():
        base.setdefault(f"/**/{name}", {"ros__parameters": {}})["ros__parameters"].update(values)
    path = tmp_path / "slow.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


@pytest.mark.parametrize(
    ("stalled", "stall_s", "input_buffer", "code"),
    # The amplifier stopped longer than the 4 s of output ahead (the input buffer outlasts
    # it); the sensor stopped longer than its 2 s buffer (the 4 s of output ahead outlast
    # it), a buffer that a busy CI machine's hiccups of a second do not run over.
    [("amplifier", 6.0, 1 << 21, "-200290"), ("sensor", 3.0, 100_000, "-200279")],
    ids=["output_underrun", "input_overrun"],
)
def test_a_stalled_node_ends_the_sweep_with_nis_error_and_the_outputs_at_0_v(
    tmp_path: Path, stalled: str, stall_s: float, input_buffer: int, code: str
) -> None:
    params = _slow_params(tmp_path, input_buffer)
    served = Device(params, clock="wall")
    graph = Graph(params, served.address)
    try:
        sweep = graph.start_sweep(20.0)
        running = graph.wait(sweep, progress=0.05)
        assert running.state == msg.SweepStatus.RUNNING, running.message
        child = graph.children[stalled]
        child.send_signal(signal.SIGSTOP)  # the host too slow: seconds of nothing
        time.sleep(stall_s)
        child.send_signal(signal.SIGCONT)
        ended = graph.wait(sweep, timeout=30.0)
        assert ended.state == msg.SweepStatus.FAILED, ended.message
        assert f"/{NS}/{stalled}" in ended.message and code in ended.message, ended.message
        assert "sample" in ended.message
        deadline = time.monotonic() + 10
        while np.abs(served.daq.outputs_v()).max() > 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert np.array_equal(served.daq.outputs_v(), np.zeros(5))
        # The next sweep runs again, and ends DONE.
        again = graph.start_sweep(0.3)
        done = graph.wait(again, timeout=60)
        assert done.state == msg.SweepStatus.DONE, done.message
    finally:
        graph.close()
        served.kill()


def test_a_source_paused_past_idle_s_ends_the_sweep_failed_at_0_v(device: Device) -> None:
    """The sweep's source stops for 2 s (instrument.idle_s 1 s here): the amplifier ends the
    stream with its outputs ramped to 0 V, and the blocks that come after are a fault of
    that sweep, not a stream picked up again."""
    graph = Graph(Path(default_config("pt130")), device.address, "-p", "instrument.idle_s:=1.0")
    try:
        sweep = graph.start_sweep(5.0)
        assert graph.wait(sweep, progress=0.1).state == msg.SweepStatus.RUNNING
        source = graph.children["frf_identifier"]
        assert np.abs(device.daq.outputs_v()).max() > 0  # the sweep drives the tube
        source.send_signal(signal.SIGSTOP)
        try:
            # Ramped down while the source is stopped: idle_s after its last block, plus the
            # amplifier's tick and the ramp (polled: a busy machine delays both).
            deadline = time.monotonic() + 15.0
            while np.abs(device.daq.outputs_v()).max() > 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert np.array_equal(device.daq.outputs_v(), np.zeros(5))
        finally:
            source.send_signal(signal.SIGCONT)
        ended = graph.wait(sweep, timeout=30.0)
        assert ended.state == msg.SweepStatus.FAILED, ended.message
        assert "/tube/amplifier" in ended.message, ended.message
        assert "after its stream was ended for 1 s without a block" in ended.message
    finally:
        graph.close()


def test_the_device_killed_mid_sweep_ends_the_sweep_failed(device: Device) -> None:
    graph = Graph(Path(default_config("pt130")), device.address)
    try:
        sweep = graph.start_sweep(5.0)
        running = graph.wait(sweep, progress=0.1)
        assert running.state == msg.SweepStatus.RUNNING, running.message
        device.kill()
        ended = graph.wait(sweep, timeout=30.0)
        assert ended.state == msg.SweepStatus.FAILED, ended.message
        assert "/tube/amplifier" in ended.message or "/tube/sensor" in ended.message
        assert "the device is lost" in ended.message, ended.message
    finally:
        graph.close()


def test_sigterm_mid_sweep_ramps_the_outputs_to_0_v(device: Device) -> None:
    graph = Graph(Path(default_config("pt130")), device.address)
    try:
        sweep = graph.start_sweep(5.0)
        assert graph.wait(sweep, progress=0.2).state == msg.SweepStatus.RUNNING
        assert np.abs(device.daq.outputs_v()).max() > 0.1  # driven now
        amplifier = graph.children["amplifier"]
        amplifier.send_signal(signal.SIGTERM)
        amplifier.communicate(timeout=30)
        assert amplifier.returncode == 0
        assert np.array_equal(device.daq.outputs_v(), np.zeros(5))
        assert device.daq.stopped_at_v is not None
        assert np.array_equal(device.daq.stopped_at_v, np.zeros(5))
        assert "ClearTask" in device.calls
    finally:
        graph.close()


def test_sigkill_mid_sweep_leaves_0_v_once_the_watchdog_expires(device: Device) -> None:
    graph = Graph(Path(default_config("pt130")), device.address)
    try:
        sweep = graph.start_sweep(5.0)
        assert graph.wait(sweep, progress=0.2).state == msg.SweepStatus.RUNNING
        assert np.abs(device.daq.outputs_v()).max() > 0.1  # driven now
        assert "CfgWatchdogAOExpirStates" in device.calls and "ControlWatchdogTask" in device.calls
        amplifier = graph.children["amplifier"]
        amplifier.kill()  # nothing of the node runs any more: only the device can act
        amplifier.communicate(timeout=30)
        time.sleep(1.5)  # past instrument.watchdog_s (1 s)
        assert np.array_equal(device.daq.outputs_v(), np.zeros(5))  # read back
        assert device.daq.watchdog_expired
    finally:
        graph.close()


def test_a_device_without_a_watchdog_is_named_at_start(tmp_path: Path) -> None:
    served = Device(default_config("pt130"), watchdog=False)
    try:
        command = run_command(
            "amplifier",
            default_config("pt130"),
            NS,
            "-p",
            "instrument.kind:=nidaqmx",
            "-p",
            f"instrument.address:={served.address}",
        )
        child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            deadline = time.monotonic() + 60
            while "CreateWatchdogTimerTaskEx" not in served.calls:  # asked, and refused
                assert time.monotonic() < deadline and child.poll() is None
                time.sleep(0.1)
            time.sleep(0.5)
        finally:
            child.send_signal(signal.SIGINT)
            _, err = child.communicate(timeout=30)
        said = err.decode()
        assert "has no watchdog timer" in said and "leaves the last value" in said, said
    finally:
        served.kill()


@pytest.mark.parametrize(
    ("setting", "named"),
    [
        ("instrument.channels:=ao0:5", "ao0:5"),
        ("sample_rate_hz:=5000000.0", "2e+06"),
        ("instrument.range_v:=20.0", "+-10 V"),
    ],
    ids=["sixth_channel", "rate_past_the_clock", "range_past_10_v"],
)
def test_a_setting_the_device_lacks_is_refused_before_start(
    device: Device, setting: str, named: str
) -> None:
    done = run_cli(
        "run",
        "amplifier",
        "--ros-args",
        "-p",
        "instrument.kind:=nidaqmx",
        "-p",
        f"instrument.address:={device.address}",
        "-p",
        setting,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("[ERROR]")]
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[-1] == done.stderr.strip().splitlines()[-1], done.stderr
    assert named in lines[0], lines[0]
    assert "StartTask" not in device.calls  # nothing started
    assert not device.daq.tasks  # and nothing left behind


def test_without_a_driver_and_without_an_address_one_line_says_what_to_do() -> None:
    done = run_cli("run", "sensor", "--ros-args", "-p", "instrument.kind:=nidaqmx", timeout=60)
    assert done.returncode == 2, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("[ERROR]")]
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[-1] == done.stderr.strip().splitlines()[-1], done.stderr
    assert "install" in lines[0] and "instrument.address" in lines[0], lines[0]

"""The suite on an NI-DAQmx device under a real ROS 2: ``ros2 launch tube_modal_ros
suite.launch.py instrument:=nidaqmx instrument_address:=...`` on Humble brings up the
amplifier and the sensor under rclpy on the virtual NI device (the bench, served by this test
over NI's gRPC protocol on loopback), without plant_sim; a sweep runs through it."""

from __future__ import annotations

import re
import shlex
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
from ros2_session import ROOT, Ros2Session

pytest.importorskip("nidaqmx")
pytest.importorskip("grpc")

from tube_modal_ros.config import default_config
from tube_modal_ros.instruments.nidaqmx_server import serve
from tube_modal_ros.instruments.virtual_nidaqmx import VirtualDaq
from tube_modal_ros.physics.scanner import ThinShellWarning
from tube_modal_ros.suite import run_command

warnings.simplefilter("ignore", ThinShellWarning)


def _readme_lines() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("## On an NI-DAQmx device, or Red Pitaya boards", 1)[1]
    block = block.split("```bash\n", 1)[1]
    return [line for line in block.split("```", 1)[0].splitlines() if line.strip()]


def test_the_readme_instrument_lines_run_on_humble(ros2: Ros2Session) -> None:
    """The README's lines verbatim, but for the address the emulator prints: the virtual NI
    device, the suite launched on it without plant_sim, a sweep through it, the amplifier
    deactivated with ``ros2 lifecycle``."""
    if ros2.distro != "humble":
        pytest.skip("the launch on an instrument is tried once, on Humble")
    lines = _readme_lines()
    emulate, launch, lifecycle = (
        next(x for x in lines if x.startswith(w))
        for w in ("tube-modal emulate nidaqmx", "ros2 launch ", "ros2 lifecycle ")
    )
    device = subprocess.Popen(
        [sys.executable, "-m", "tube_modal_ros.cli", *shlex.split(emulate)[1:]],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert device.stdout is not None
        first = device.stdout.readline().strip()
        found = re.fullmatch(r"nidaqmx gRPC device server on (127\.0\.0\.1:\d+)", first)
        assert found is not None, first
        launched = ros2.spawn("exec " + launch.replace("HOST:PORT", found[1]))
        expected = ["/tube/amplifier", "/tube/sensor", "/tube/frf_identifier"]
        pattern = "".join(f"(?=[\\s\\S]*^{re.escape(n)}$)" for n in expected)
        listed = ros2.until("ros2 node list --no-daemon", pattern, 90)
        assert "/tube/plant_sim" not in listed, listed  # the tube is real
        kind = ros2.run("ros2 param get --no-daemon /tube/amplifier instrument.kind").stdout
        assert "nidaqmx" in kind, kind
        done = ros2.run(
            "ros2 service call /tube/run_sweep tube_modal_ros/srv/RunSweep "
            '"{duration_s: 0.2, per_section: true}"',
            timeout=120,
        )
        assert "success=True" in done.stdout, done.stdout
        sweep = re.search(r"sweep_id=(\d+)", done.stdout)
        assert sweep is not None, done.stdout
        ros2.until(
            "ros2 topic echo --once --no-daemon --qos-durability transient_local "
            "--qos-reliability reliable /tube/frequency_response --field sweep_id",
            rf"^{sweep[1]}$",
            120,
        )
        said = _said(ros2.run(lifecycle).stdout)
        assert "Transitioning successful" in said, said
        got = _said(ros2.run("ros2 lifecycle get --no-daemon /tube/amplifier").stdout)
        assert got.strip() == "inactive [2]", got
        out = Ros2Session.stop(launched, timeout=30)
        assert launched.returncode == 0, out[-3000:]
    finally:
        device.send_signal(signal.SIGINT)
        device.communicate(timeout=30)
    assert device.returncode == 0


def _said(text: str) -> str:
    """What a tool printed, without Cyclone's note about the loopback interface and without
    ``ros2 service call``'s wait for a service that discovery has not shown it yet."""
    notes = ("multicast-capable", "waiting for service to become available")
    return "\n".join(line for line in text.splitlines() if not any(n in line for n in notes))


def _spawn(ros2: Ros2Session, runtime: str, node: str, namespace: str, *extra: str) -> None:
    """``node`` under rclpy (``ros2 run``) or on the DDS runtime (``tube-modal run``)."""
    if runtime == "rclpy":
        args = ["ros2", "run", "tube_modal_ros", node, "--ros-args", "-r", f"__ns:=/{namespace}"]
        ros2.spawn(shlex.join([*args, *extra]))
    else:
        command = run_command(node, default_config("pt130"), namespace, *extra)
        ros2.spawn(shlex.join(command), runtime="dds")


@pytest.mark.parametrize("runtime", ["rclpy", "dds"])
def test_ros2_lifecycle_deactivate_leaves_the_outputs_at_0_v_and_activate_resumes(
    ros2: Ros2Session, runtime: str
) -> None:
    if ros2.distro != "humble":
        pytest.skip("the managed nodes are driven with ros2 lifecycle once, on Humble")
    daq = VirtualDaq.for_parameters(str(default_config("pt130")))
    server, port, _ = serve(daq)
    device = ("-p", "instrument.kind:=nidaqmx", "-p", f"instrument.address:=127.0.0.1:{port}")
    try:
        for node in ("amplifier", "sensor"):
            _spawn(ros2, runtime, node, "tube", *device)
        _spawn(ros2, runtime, "frf_identifier", "tube", "-p", "sweep.timeout_s:=1.0")
        managed = ros2.until(
            "ros2 lifecycle nodes --no-daemon",
            r"(?=[\s\S]*^/tube/amplifier$)(?=[\s\S]*^/tube/sensor$)",
            90,
        )
        assert "/tube/frf_identifier" not in managed, managed
        got = _said(ros2.run("ros2 lifecycle get --no-daemon /tube/amplifier").stdout)
        assert got.strip() == "active [3]", got
        started = ros2.run(
            "ros2 service call /tube/run_sweep tube_modal_ros/srv/RunSweep "
            '"{duration_s: 20.0, per_section: true}"',
            timeout=60,
        )
        assert "success=True" in started.stdout, started.stdout
        deadline = time.monotonic() + 30
        while np.abs(daq.outputs_v()).max() < 0.1:  # the sweep drives the outputs
            assert time.monotonic() < deadline, "the outputs were never driven"
            time.sleep(0.05)
        done = ros2.run("ros2 lifecycle set --no-daemon /tube/amplifier deactivate").stdout
        assert "Transitioning successful" in done, done
        assert np.array_equal(daq.outputs_v(), np.zeros(5))  # read back from the device
        got = _said(ros2.run("ros2 lifecycle get --no-daemon /tube/amplifier").stdout)
        assert got.strip() == "inactive [2]", got
        refused = ros2.until(  # once the interrupted sweep has timed out
            "ros2 service call /tube/run_sweep tube_modal_ros/srv/RunSweep "
            '"{duration_s: 0.1, per_section: true}"',
            "the amplifier is inactive, not active",
            60,
        )
        assert "success=False" in refused, refused
        done = ros2.run("ros2 lifecycle set --no-daemon /tube/amplifier activate").stdout
        assert "Transitioning successful" in done, done
        again = ros2.until(
            "ros2 service call /tube/run_sweep tube_modal_ros/srv/RunSweep "
            '"{duration_s: 0.1, per_section: true}"',
            "success=True",
            60,
        )
        sweep = re.search(r"sweep_id=(\d+)", again)
        assert sweep is not None, again
        ros2.until(
            "ros2 topic echo --once --no-daemon --qos-durability transient_local "
            "--qos-reliability reliable /tube/frequency_response --field sweep_id",
            rf"^{sweep[1]}$",
            120,
        )
    finally:
        server.stop(0)


def test_the_dds_runtimes_lifecycle_is_rclpys(ros2: Ros2Session) -> None:
    """The same node unconfigured under rclpy and on the DDS runtime: ``ros2 lifecycle`` and
    the lifecycle services answer alike (the DDS runtime's state machine against
    rcl_lifecycle's)."""
    if ros2.distro != "humble":
        pytest.skip("compared once, on Humble")
    wait = ("-p", "instrument.kind:=nidaqmx", "-p", "instrument.autostart:=false")
    _spawn(ros2, "rclpy", "sensor", "r", *wait)
    _spawn(ros2, "dds", "sensor", "d", *wait)
    ros2.until(
        "ros2 lifecycle nodes --no-daemon", r"(?=[\s\S]*^/r/sensor$)(?=[\s\S]*^/d/sensor$)", 90
    )
    commands = (
        "ros2 lifecycle get --no-daemon {ns}/sensor",
        "ros2 lifecycle list --no-daemon {ns}/sensor",
        "ros2 lifecycle list --no-daemon --all {ns}/sensor",
        "ros2 service call {ns}/sensor/get_available_states lifecycle_msgs/srv/GetAvailableStates",
        "ros2 service call {ns}/sensor/get_transition_graph "
        "lifecycle_msgs/srv/GetAvailableTransitions",
    )
    for command in commands:
        rclpy_says = _said(ros2.run(command.format(ns="/r")).stdout)
        dds_says = _said(ros2.run(command.format(ns="/d")).stdout)
        assert dds_says.replace("/d/", "/r/") == rclpy_says, (command, rclpy_says, dds_says)
    # A configure without a device fails alike, and leaves both unconfigured.
    for ns in ("/r", "/d"):
        done = ros2.run(f"ros2 lifecycle set --no-daemon {ns}/sensor configure").stdout
        assert "Transitioning failed" in done or "failed" in done.lower(), done
        got = _said(ros2.run(f"ros2 lifecycle get --no-daemon {ns}/sensor").stdout)
        assert got.strip() == "unconfigured [1]", got

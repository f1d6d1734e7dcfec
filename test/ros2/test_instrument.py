"""The suite on an NI-DAQmx device under a real ROS 2: ``ros2 launch tube_modal_ros
suite.launch.py instrument:=nidaqmx instrument_address:=...`` on Humble brings up the
amplifier and the sensor under rclpy on the virtual NI device (the bench, served by this test
over NI's gRPC protocol on loopback), without plant_sim; a sweep runs through it."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from ros2_session import Ros2Session

pytest.importorskip("nidaqmx")
pytest.importorskip("grpc")

from tube_modal_ros.config import default_config
from tube_modal_ros.instruments.nidaqmx_server import serve
from tube_modal_ros.instruments.virtual_nidaqmx import VirtualDaq
from tube_modal_ros.physics.scanner import ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)


def test_ros2_launch_on_the_virtual_nidaqmx_device_sweeps_through_it(ros2: Ros2Session) -> None:
    if ros2.distro != "humble":
        pytest.skip("the launch on an instrument is tried once, on Humble")
    daq = VirtualDaq.for_parameters(str(default_config("pt130")))
    server, port, calls = serve(daq)
    try:
        launch = ros2.spawn(
            "exec ros2 launch tube_modal_ros suite.launch.py instrument:=nidaqmx "
            f"instrument_address:=127.0.0.1:{port}"
        )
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
        assert calls.count("WriteAnalogF64") >= 10 and calls.count("ReadAnalogF64") >= 10
        out = Ros2Session.stop(launch, timeout=30)
        assert launch.returncode == 0, out[-3000:]
        assert np.array_equal(daq.outputs_v(), np.zeros(5))
        assert "ClearTask" in calls  # the nodes released the device on the way out
    finally:
        server.stop(0)

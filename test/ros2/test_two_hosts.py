"""The suite split over two hosts: two network namespaces joined by a veth pair.

``tools/two_hosts.sh up`` makes ``PREFIX-instrument`` (10.210.0.1) and ``PREFIX-analysis``
(10.210.0.2), each with only ``lo`` and ``tube0``; the amplifier, plant_sim and sensor run
on the first, frf_identifier, gain_optimizer, z_controller and bag_recorder on the second,
every process told the interface ``tube0`` (``tube-modal run --interface``, or the file of
``tube-modal dds-config`` as ``CYCLONEDDS_URI`` for rclpy and the ``ros2`` tools). From the
instrument host the real ``ros2`` tools retune (service), sweep and retune (actions), design
the z loop and scan (action); the bag on the analysis host holds every block of the sweep.
``two_hosts.sh down`` removes the namespaces and their processes, also when the test fails.
Without root (no ``ip netns``) the tests skip with that reason.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from ros2_session import ROOT, Ros2Session, tree

from tube_modal_ros.messages.bags import read_messages

pytestmark = [pytest.mark.slow, pytest.mark.ros2]

SCRIPT = ROOT / "tools" / "two_hosts.sh"
INSTRUMENT = ("amplifier", "plant_sim", "sensor")
ANALYSIS = ("frf_identifier", "gain_optimizer", "z_controller", "bag_recorder")
BLOCK = 20000  # sweep.block_samples of the parameter file


class TwoHosts:
    """Processes on the two namespaces of ``two_hosts.sh up PREFIX``."""

    def __init__(self, prefix: str, env: dict[str, str], config: Path) -> None:
        self.prefix = prefix
        self.env = env
        self.config = config
        self.children: dict[str, subprocess.Popen[str]] = {}
        self.sweep_id = 0  # the sweep of the action, whose blocks the bag must hold

    def namespace(self, host: str) -> str:
        return f"{self.prefix}-{host}"

    def argv(self, host: str, command: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.namespace(host), *command]

    def spawn(self, name: str, host: str, command: list[str]) -> None:
        self.children[name] = subprocess.Popen(
            self.argv(host, command),
            cwd=ROOT,
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )

    def run(self, host: str, command: str, timeout: float = 120.0) -> str:
        done = subprocess.run(
            self.argv(host, ["bash", "-c", command]),
            cwd=ROOT,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
        return done.stdout + done.stderr

    def until(self, host: str, command: str, pattern: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        out = ""
        while time.monotonic() < deadline:
            out = self.run(host, command, timeout=max(10.0, deadline - time.monotonic()))
            if re.search(pattern, out, re.MULTILINE):
                return out
            self.check_alive()
            time.sleep(1.0)
        raise AssertionError(f"{command!r} never matched {pattern!r}; last output:\n{out}")

    def check_alive(self) -> None:
        for name, child in self.children.items():
            if child.poll() is not None:
                out = child.stdout.read() if child.stdout else ""
                raise AssertionError(f"{name} exited with {child.returncode}:\n{out[-3000:]}")

    def stop(self, name: str, timeout: float = 20.0) -> str:
        return Ros2Session.stop(self.children.pop(name), timeout)

    def close(self) -> None:
        for name in list(self.children):
            self.stop(name, timeout=10)


def _two_hosts(command: str, prefix: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", str(SCRIPT), command, prefix], capture_output=True, text=True, check=False
    )


def _need_namespaces() -> None:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("two hosts need network namespaces: root and iproute2's ip")


def _namespaces() -> str:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True)
    return listed.stdout


@pytest.fixture
def prefix() -> Iterator[str]:
    """Two fresh hosts (``two_hosts.sh up``), removed at the end whatever happened."""
    _need_namespaces()
    name = f"tm{os.getpid() % 100000}"
    made = _two_hosts("up", name)
    if made.returncode != 0:
        _two_hosts("down", name)
        pytest.skip(f"cannot make network namespaces here: {made.stderr.strip()}")
    try:
        yield name
    finally:
        removed = _two_hosts("down", name)
        assert name not in _namespaces(), removed.stderr


@pytest.mark.parametrize("runtime", ["dds", "rclpy"])
def test_the_suite_split_over_two_hosts(prefix: str, runtime: str, tmp_path: Path) -> None:
    humble = tree("humble")
    env = {
        k: v
        for k, v in humble.env.items()
        if k not in ("ROS_LOCALHOST_ONLY", "ROS_AUTOMATIC_DISCOVERY_RANGE", "CYCLONEDDS_URI")
    }
    env.update(ROS_DOMAIN_ID="0", OPENBLAS_NUM_THREADS="1", TUBE_MODAL_RUNTIME=runtime)
    config = tmp_path / "dds.xml"
    hosts = TwoHosts(prefix, env, config)
    for host in ("instrument", "analysis"):
        addresses = hosts.run(host, "ip -o addr show | awk '{print $2, $4}'")
        assert set(addresses.split("\n")) - {""} <= {"lo 127.0.0.1/8", "lo ::1/128"} | {
            f"tube0 10.210.0.{1 if host == 'instrument' else 2}/24",
        } | {line for line in addresses.split("\n") if line.startswith("tube0 fe80:")}, addresses
    cli = [sys.executable, "-m", "tube_modal_ros.cli"]
    written = hosts.run("instrument", f"{' '.join(cli)} dds-config --interface tube0 -o {config}")
    assert f"export CYCLONEDDS_URI=file://{config}" in written, written
    env["CYCLONEDDS_URI"] = f"file://{config}"  # the ros2 tools, and rclpy nodes
    bag = tmp_path / "bag"
    try:  # the fixture removes the namespaces after this
        for host, names in (("instrument", INSTRUMENT), ("analysis", ANALYSIS)):
            for name in names:
                extra = ["-p", f"bag.path:={bag}"] if name == "bag_recorder" else []
                if runtime == "rclpy":
                    command = ["ros2", "run", "tube_modal_ros", name, "--ros-args"]
                    command += ["--params-file", "config/pt130.yaml", "-r", "__ns:=/tube"]
                else:
                    command = [*cli, "run", name, "--interface", "tube0"]
                    command += ["--ros-args", *extra] if extra else []
                    extra = []
                hosts.spawn(name, host, [*command, *extra])
        everyone = "".join(f"(?=[\\s\\S]*^/tube/{n}$)" for n in INSTRUMENT + ANALYSIS)
        hosts.until("instrument", "ros2 node list --no-daemon", everyone, 120)
        _calls_across(hosts)
        hosts.check_alive()
        hosts.stop("bag_recorder")
        hosts.close()
    finally:
        hosts.close()
    _every_block_in_the_bag(bag, hosts.sweep_id)


def _calls_across(hosts: TwoHosts) -> None:
    """From the instrument host: retune (service), sweep and retune (actions), design the z
    loop, scan (action), with the real ros2 tools."""
    retune = hosts.run(
        "instrument",
        "ros2 service call /tube/retune tube_modal_ros/srv/Retune "
        "'{suppress_modes: [2], positive: true}'",
        timeout=600,
    )
    assert "success=True" in retune, retune[-3000:]
    before = float(re.findall(r"peak_before_db=\[([-\d.e+]+), ([-\d.e+]+)", retune)[0][1])
    after = float(re.findall(r"peak_after_db=\[([-\d.e+]+), ([-\d.e+]+)", retune)[0][1])
    print(f"retune across the hosts (service): mode 2 {before:+.1f} -> {after:+.1f} dB")
    assert before - after >= 20
    sweep = hosts.run(
        "instrument",
        "ros2 action send_goal /tube/sweep tube_modal_ros/action/Sweep "
        "'{per_section: true}' --feedback",
        timeout=300,
    )
    assert "Goal finished with status: SUCCEEDED" in sweep, sweep[-3000:]
    found = re.search(r"sweep_id: (\d+)", sweep)
    assert found is not None, sweep[-3000:]
    hosts.sweep_id = int(found[1])
    uniform = hosts.run(
        "instrument",
        "ros2 service call /tube/set_gains tube_modal_ros/srv/SetGains "
        "'{gains: [1.0, 1.0, 1.0, 1.0, 1.0]}'",
    )
    assert "success=True" in uniform, uniform
    retune = hosts.run(
        "instrument",
        "ros2 action send_goal /tube/retune tube_modal_ros/action/Retune "
        "'{suppress_modes: [2], positive: true}' --feedback",
        timeout=600,
    )
    assert "Goal finished with status: SUCCEEDED" in retune, retune[-3000:]
    assert "stage: verify" in retune, retune[-3000:]
    design = hosts.run(
        "instrument",
        "ros2 service call /tube/design_z_loop tube_modal_ros/srv/DesignZLoop "
        "'{structure: I+notch, apply: true}'",
        timeout=300,
    )
    assert "success=True" in design, design[-3000:]
    scan = hosts.run(
        "instrument",
        "ros2 action send_goal /tube/scan tube_modal_ros/action/Scan "
        "'{sample: grating, pixels: 32, lines: 6, line_rate_hz: 20.0}' --feedback",
        timeout=300,
    )
    assert "Goal finished with status: SUCCEEDED" in scan, scan[-3000:]
    assert "lines_done: 6" in scan, scan[-3000:]


def _every_block_in_the_bag(bag: Path, sweep_id: int) -> None:
    """Every block of the sweep, on the streams that crossed from the instrument host."""
    messages = read_messages(bag)
    statuses = [
        m
        for topic, _, _, m in messages
        if topic == "/tube/sweep_status" and m.sweep_id == sweep_id
    ]
    assert statuses, "the sweep's status is not in the bag"
    total = int(statuses[-1].total_samples)
    assert total > 0
    for stream in ("measured_displacement", "section_voltages"):
        blocks = sorted(
            {
                m.first_sample
                for topic, _, _, m in messages
                if topic == f"/tube/{stream}" and m.sweep_id == sweep_id
            }
        )
        assert blocks == list(range(0, total, BLOCK)), (stream, len(blocks), total // BLOCK)
    print(f"bag on the analysis host: sweep {sweep_id}, {total // BLOCK} blocks of each stream")


def test_the_readme_two_hosts_line(tmp_path: Path) -> None:
    """The README's ``bash tools/two_hosts.sh demo``, verbatim: hosts ``tube-instrument``
    and ``tube-analysis``, the DDS runtime split across, a sweep and a retune from the
    instrument host, the bag's analysis; the namespaces are gone afterwards."""
    _need_namespaces()
    from test_security import readme_lines

    line = next(x for x in readme_lines() if x.startswith("bash tools/two_hosts.sh"))
    env = {**os.environ, "TUBE_MODAL_TWO_HOSTS_OUT": str(tmp_path / "out")}
    done = subprocess.run(
        ["bash", "-c", line],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    out = done.stdout + done.stderr
    logs = "".join(
        f"\n--- {log.name}:\n{log.read_text(errors='replace')[-1500:]}"
        for log in sorted((tmp_path / "out").glob("*.log"))
    )
    assert done.returncode == 0, out[-3000:] + logs
    assert "hosts tube-instrument (10.210.0.1) and tube-analysis (10.210.0.2)" in out, out
    assert re.search(r"mode 2 2\d\.\d -> -\d+\.\d dB", out), out[-3000:]
    assert re.search(r"^lines: \d{3}$", out, re.MULTILINE), out[-3000:]
    assert "tube-instrument" not in _namespaces()

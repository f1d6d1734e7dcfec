"""SROS2 for the suite on Humble, under rclpy with ``ROS_SECURITY_STRATEGY=Enforce``.

The README's lines, verbatim: ``tube-modal security init keystore`` signs the package's
policy for an enclave per node and the operator's; the launched suite runs in its enclaves,
and the operator retunes it and sweeps it. Then what others can do: a participant without
security sees none of the suite's topics and finds no service; one with a certificate of
another keystore, the operator's name in it, is not let in; one with a valid certificate of
the suite but another node's permissions (z_controller's, bag_recorder's) cannot create a
``set_gains`` client or a ``measured_displacement`` writer; the gains in force never
change. A second writer of ``measured_displacement`` that the policy does let in (the
sensor's enclave) is still refused by the suite's own check of who writes it.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from ros2_session import ROOT, Ros2Session, tree

from tube_modal_ros.runtime.domains import lease_domain

pytestmark = [pytest.mark.slow, pytest.mark.ros2]

NODES = ("amplifier", "plant_sim", "sensor", "frf_identifier", "gain_optimizer")
OPERATOR = "ROS_SECURITY_ENCLAVE_OVERRIDE=/tube_modal_ros/operator"
UNSECURED = "env -u ROS_SECURITY_ENABLE -u ROS_SECURITY_STRATEGY -u ROS_SECURITY_KEYSTORE"


def readme_lines() -> list[str]:
    """The README's block of the section on two hosts and SROS2."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## Across hosts, secured", 1)[1].split("```bash\n", 1)[1]
    return [line for line in block.split("```", 1)[0].splitlines() if line.strip()]


@pytest.fixture
def humble() -> Iterator[Ros2Session]:
    """A session on Humble (the tree with sros2 and Cyclone's security plugins)."""
    lease = lease_domain()
    session = Ros2Session(tree("humble"), lease.domain_id)
    try:
        yield session
    finally:
        session.close()
        lease.release()


def _in(folder: Path, line: str) -> str:
    return f"cd {shlex.quote(str(folder))} && {line}"


def _gains(session: Ros2Session, env: str) -> list[float]:
    out = session.until(
        f"{env} ros2 topic echo --once --no-daemon --qos-durability transient_local "
        "--qos-reliability reliable /tube/section_gains --field gains",
        r"array\('d', \[",
        60,
    )
    found = re.search(r"array\('d', \[([^\]]*)\]\)", out)
    assert found is not None, out
    return [float(x) for x in found[1].split(",")]


def test_the_secured_suite_and_what_others_can_do(humble: Ros2Session, tmp_path: Path) -> None:
    lines = [line.split("  #", 1)[0].strip() for line in readme_lines()]
    init, export, launch, retune = (
        next(line for line in lines if line.startswith(start))
        for start in ("tube-modal security init", "export ROS_SECURITY", "ros2 launch", OPERATOR)
    )
    made = humble.run(_in(tmp_path, init), timeout=300)
    assert made.returncode == 0, made.stdout[-3000:]
    assert "8 enclaves (/tube_modal_ros/amplifier," in made.stdout, made.stdout
    assert f"domain {humble.domain_id}" in made.stdout, made.stdout
    keystore = tmp_path / "keystore"
    for node in NODES:
        assert (keystore / "enclaves" / "tube_modal_ros" / node / "permissions.p7s").is_file()
    secured = f"cd {shlex.quote(str(tmp_path))} && {export} &&"
    humble.spawn(f"{secured} exec {launch.removesuffix('&').strip()}")
    pattern = "".join(f"(?=[\\s\\S]*^/tube/{n}$)" for n in NODES)
    humble.until(f"{secured} {OPERATOR} ros2 node list --no-daemon", pattern, 120)
    done = humble.run(f"{secured} {retune}", timeout=600)
    assert "success=True" in done.stdout, done.stdout[-3000:]
    peaks = re.search(r"mode 2 ([\d.]+) -> (-?[\d.]+) dB", done.stdout)
    assert peaks is not None and float(peaks[1]) - float(peaks[2]) >= 20, done.stdout[-2000:]
    print(f"secured retune by the operator: mode 2 {peaks[1]} -> {peaks[2]} dB")
    sweep = humble.run(
        f"{secured} {OPERATOR} ros2 action send_goal /tube/sweep tube_modal_ros/action/Sweep "
        "'{per_section: true}'",
        timeout=300,
    )
    assert "Goal finished with status: SUCCEEDED" in sweep.stdout, sweep.stdout[-3000:]
    tuned = _gains(humble, f"{secured} {OPERATOR}")
    assert len(tuned) == 5 and tuned != [1.0] * 5, tuned

    # no security: nothing of the suite is seen, no service is found
    seen = humble.run(f"{UNSECURED} ros2 topic list --no-daemon", timeout=60).stdout
    assert "/tube/" not in seen, seen
    stranger = _intruder(humble, UNSECURED)
    assert stranger["set_gains"] == "no service", stranger
    assert not any(t.startswith("/tube/") for t in stranger["topics"]), stranger
    # a certificate of another keystore, in the operator's name
    other = tmp_path / "other"
    forged = humble.run(
        f"ros2 security create_keystore {other} && "
        f"ros2 security create_enclave {other} /tube_modal_ros/operator",
        timeout=120,
    )
    assert forged.returncode == 0, forged.stdout[-2000:]
    outsider = _intruder(humble, f"{secured} ROS_SECURITY_KEYSTORE={other} {OPERATOR}")
    assert outsider["set_gains"] == "no service", outsider
    assert not any(t.startswith("/tube/") for t in outsider["topics"]), outsider
    # the suite's certificates, other nodes' permissions
    for enclave in ("z_controller", "bag_recorder"):
        env = f"{secured} ROS_SECURITY_ENCLAVE_OVERRIDE=/tube_modal_ros/{enclave}"
        insider = _intruder(humble, env)
        assert insider["set_gains_client"].startswith("refused"), insider
        assert insider["publisher"].startswith("refused"), insider
    assert _gains(humble, f"{secured} {OPERATOR}") == tuned

    # a second writer the policy lets in: the suite's own check still refuses the sweep
    humble.spawn(
        f"{secured} ROS_SECURITY_ENCLAVE_OVERRIDE=/tube_modal_ros/sensor exec ros2 topic pub "
        "-r 2 /tube/measured_displacement tube_modal_ros/msg/SignalBlock '{}'"
    )
    refused = humble.until(
        f"{secured} {OPERATOR} ros2 service call /tube/run_sweep tube_modal_ros/srv/RunSweep "
        "'{per_section: true}'",
        r"measured_displacement has 2 writers",
        90,
    )
    assert "success=False" in refused, refused[-2000:]


def _intruder(session: Ros2Session, env: str) -> dict:
    done = session.run(f"{env} python {ROOT / 'test' / 'ros2' / 'intruder.py'} tube", 120)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert lines, done.stdout[-3000:]
    outcome: dict = json.loads(lines[-1])
    return outcome


def test_the_shipped_policy_is_what_sros2_signs(humble: Ros2Session, tmp_path: Path) -> None:
    """sros2 validates the package's policy against its schema and signs it for another
    namespace; each node's permissions name only its own topics and services there."""
    done = humble.run(
        f"tube-modal security init {tmp_path / 'ks'} --namespace lab1 --domain-id 7", 300
    )
    assert done.returncode == 0, done.stdout[-3000:]
    enclaves = tmp_path / "ks" / "enclaves" / "tube_modal_ros"
    amplifier = (enclaves / "amplifier" / "permissions.xml").read_text()
    assert "<id>7</id>" in amplifier and "rt/lab1/section_voltages" in amplifier
    assert "rq/lab1/set_gainsRequest" in amplifier  # it serves set_gains
    sensor = (enclaves / "sensor" / "permissions.xml").read_text()
    publish = sensor.split("<publish>", 1)[1].split("</publish>", 1)[0]
    assert "rt/lab1/measured_displacement" in publish and "section_voltages" not in publish
    for node in ("plant_sim", "frf_identifier", "z_controller", "bag_recorder"):
        text = (enclaves / node / "permissions.xml").read_text()
        assert "rq/lab1/set_gainsRequest" not in text, node
        writes = "".join(part.split("</publish>", 1)[0] for part in text.split("<publish>")[1:])
        assert "measured_displacement" not in writes, node
    optimizer = (enclaves / "gain_optimizer" / "permissions.xml").read_text()
    assert "rq/lab1/set_gainsRequest" in optimizer
    for node in (*NODES, "z_controller", "bag_recorder"):
        text = (enclaves / node / "permissions.xml").read_text()
        for call in ("run_scan", "design_z_loop", "retune"):
            requests = re.findall(rf"rq/lab1/{call}(?:/_action/send_goal)?Request", text)
            serves = {"z_controller": ("run_scan", "design_z_loop"), "gain_optimizer": ("retune",)}
            if call not in serves.get(node, ()):
                assert not requests, (node, call)
    bad = subprocess.run(
        ["bash", "-c", f"tube-modal security init {tmp_path / 'x'} --domain-id 300"],
        env=humble.environment(),
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2 and "domain id 300" in bad.stderr, bad.stderr

"""The suite under a real ROS 2: ``ros2 run``, ``ros2 node/param/service/topic``, both runtimes.

Each test runs real processes: nodes under rclpy (``ros2 run``) and under the Cyclone DDS
runtime (``tube-modal run``), and the ``ros2`` command line of the tree, on a private domain
with the README's discovery setting.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from ros2_session import ROOT, Ros2Session

from tube_modal_ros.nodes import GRAPH

NODES = GRAPH
CONFIGS = (None, "pt130", "pt130_thick_disk", "pt130_two_groups")
CHANNELS = {None: 5, "pt130": 5, "pt130_thick_disk": 5, "pt130_two_groups": 2}


def _ros2_run(node: str, config: str | None, namespace: str, *extra: str) -> str:
    args = ["ros2", "run", "tube_modal_ros", node, "--ros-args"]
    if config is not None:
        args += ["--params-file", f"config/{config}.yaml"]
    return shlex.join([*args, "-r", f"__ns:=/{namespace}", *extra])


def _dds_run(node: str, namespace: str, config: str = "pt130") -> str:
    return shlex.join(
        [
            sys.executable,
            "-m",
            "tube_modal_ros.cli",
            "run",
            node,
            "--params-file",
            f"config/{config}.yaml",
            "--namespace",
            namespace,
        ]
    )


def _bag(path: Path) -> Path:
    """A small bag: two SectionGains messages on /tube/section_gains, 10 minutes apart (the
    player, which ends when the bag ends, plays it for that long)."""
    from tube_modal_ros.messages.bags import BagRecorder
    from tube_modal_ros.runtime.interfaces import msg

    recorder = BagRecorder(path, {"/tube/section_gains": "tube_modal_ros/msg/SectionGains"})
    for k in range(2):
        message = msg.SectionGains(gains=[1.0] * 5, source=f"test {k}")
        recorder.write("/tube/section_gains", message, timestamp_ns=k * 600 * 10**9)
    recorder.close()
    return path


def _nodes(session: Ros2Session, expected: list[str], timeout: float = 90.0) -> str:
    pattern = "".join(f"(?=[\\s\\S]*^{re.escape(n)}$)" for n in expected)
    return session.until("ros2 node list --no-daemon", pattern, timeout)


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c or "no-config")
def test_every_node_starts_under_ros2_run(ros2: Ros2Session, config: str | None, tmp_path) -> None:
    bag = _bag(tmp_path / "small_bag")
    extra = {
        "bag_recorder": ("-p", f"bag.path:={tmp_path / 'recorded'}"),
        "bag_player": ("-p", f"play.bag:={bag}"),
    }
    for node in (*NODES, "bag_recorder", "bag_player"):
        ros2.spawn(_ros2_run(node, config, "tube", *extra.get(node, ())))
    _nodes(ros2, [f"/tube/{n}" for n in (*NODES, "bag_recorder", "bag_player")])
    reply = ros2.until(
        "ros2 param get --no-daemon /tube/amplifier gains", r"Double values? (is|are):"
    )
    assert len(re.findall(r"1\.0", reply)) >= CHANNELS[config]
    ros2.check_alive()


def test_ros2_launch_starts_the_suite_and_stops_it(ros2: Ros2Session, tmp_path) -> None:
    """``ros2 launch tube_modal_ros suite.launch.py``: the five nodes and, with record:=true,
    the recorder, on the installed pt130 configuration; a sweep runs; Ctrl-C ends them all."""
    bag = tmp_path / "launched"
    launch = ros2.spawn(f"exec ros2 launch tube_modal_ros suite.launch.py record:=true bag:={bag}")
    _nodes(ros2, [f"/tube/{n}" for n in (*NODES, "bag_recorder")])
    method = ros2.until(
        "ros2 param get --no-daemon /tube/plant_sim model.method", "String value is: axisymmetric"
    )
    assert "axisymmetric" in method  # the installed share/tube_modal_ros/config/pt130.yaml
    done = ros2.run(
        "ros2 service call /tube/run_sweep tube_modal_ros/srv/RunSweep "
        '"{duration_s: 0.05, per_section: true}"',
        timeout=120,
    )
    assert "success=True" in done.stdout, done.stdout
    sweep = re.search(r"sweep_id=(\d+)", done.stdout)
    assert sweep is not None, done.stdout
    ros2.until(  # the estimate of that sweep, latched
        "ros2 topic echo --once --no-daemon --qos-durability transient_local "
        "--qos-reliability reliable /tube/frequency_response --field sweep_id",
        rf"^{sweep[1]}$",
        120,
    )
    sec, frame_id = _latched_stamp(ros2, "/tube/frequency_response")
    assert sec > 1_700_000_000 and "frf_identifier" in frame_id, (sec, frame_id)
    for line in _readme_actions():  # the README's action lines, verbatim
        goal = ros2.run(line, timeout=600)
        print(goal.stdout[-1200:])
        assert "Goal finished with status: SUCCEEDED" in goal.stdout, goal.stdout[-3000:]
        assert "Feedback:" in goal.stdout, goal.stdout[-3000:]
    out = Ros2Session.stop(launch, timeout=30)
    assert launch.returncode == 0, out[-3000:]
    for name in (*NODES, "bag_recorder"):
        assert re.search(rf"\[{name}-\d+\]: process has finished cleanly", out), (
            name,
            out[-3000:],
        )
    assert (bag / "metadata.yaml").is_file()


def test_colcon_builds_the_package_as_a_workspace_would(ros2: Ros2Session, tmp_path) -> None:
    """``colcon build`` (colcon-common-extensions from PyPI, in the test environment) of the
    checkout against the tree, beside the plain CMake build every session does; the
    installed package is found by ``ros2 pkg``, its interfaces by ``ros2 interface``."""
    if ros2.distro != "jazzy":
        pytest.skip("the colcon build is tried once, against Jazzy (Humble: plain CMake)")
    built = ros2.run(
        f"cd {tmp_path} && colcon build --base-paths {ROOT} --build-base build "
        "--install-base install --cmake-args -DBUILD_TESTING=OFF "
        "-DPython3_EXECUTABLE=/usr/bin/python3",
        timeout=900,
    )
    assert built.returncode == 0, built.stdout[-3000:]
    assert "1 package finished" in built.stdout, built.stdout[-3000:]
    install = tmp_path / "install"
    sourced = f"source {install / 'setup.bash'} && "
    prefix = ros2.run(sourced + "ros2 pkg prefix tube_modal_ros").stdout
    assert str(install / "tube_modal_ros") in prefix, prefix
    executables = ros2.run(sourced + "ros2 pkg executables tube_modal_ros").stdout
    for node in (*NODES, "z_controller", "bag_recorder"):
        assert f"tube_modal_ros {node}" in executables, executables
    shown = ros2.run(sourced + "ros2 interface show tube_modal_ros/action/Retune").stdout
    assert "suppress_modes" in shown and "stage" in shown, shown
    launch = install / "tube_modal_ros" / "share" / "tube_modal_ros" / "launch"
    assert (launch / "suite.launch.py").is_file()


def _export(line: str, distro: str) -> str:
    """The README's discovery line for ``distro`` (Jazzy's is in the line's comment)."""
    command, _, comment = line.partition("#")
    if distro != "humble" and comment.strip().startswith("Jazzy:"):
        command = comment.split("Jazzy:", 1)[1]
    return command.strip()


def _readme_block() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("Under ROS 2 (Humble or newer", 1)[1].split("```bash\n", 1)[1]
    return [line for line in block.split("```", 1)[0].splitlines() if line.strip()]


def _readme_actions() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("Sweeps, retunes and scans are also actions", 1)[1].split("```bash\n", 1)[1]
    lines = [line for line in block.split("```", 1)[0].splitlines() if line.strip()]
    assert len(lines) == 2 and all(line.startswith("ros2 action send_goal ") for line in lines)
    return lines


def _floats(text: str, field: str) -> list[float]:
    found = re.search(field + r"=\[([^\]]*)\]", text)
    assert found is not None, text
    return [float(v) for v in found[1].split(",")]


def test_readme_ros2_lines_run_verbatim(ros2: Ros2Session) -> None:
    lines = _readme_block()
    exports = [line for line in lines if line.startswith("export ")]
    runs = [line for line in lines if line.startswith("ros2 run ")]
    echoes = [line for line in lines if line.startswith("ros2 topic echo ")]
    calls = [line for line in lines if line.startswith("ros2 service call ")]
    assert len(runs) == 1 and "plant_sim" in runs[0] and len(calls) == 2 and len(echoes) == 1
    prefix = "".join(_export(line, ros2.distro) + "; " for line in exports)
    for node in NODES:  # the README's line, and the same line for the other four nodes
        ros2.spawn(prefix + runs[0].replace("plant_sim", node))
    _nodes(ros2, [f"/tube/{n}" for n in NODES])
    echo = ros2.spawn(prefix + echoes[0])
    retune = ros2.run(prefix + calls[0], timeout=600)
    assert retune.returncode == 0, retune.stdout
    assert "success=True" in retune.stdout, retune.stdout
    before = [
        float(v) for v in re.search(r"peak_before_db=\[([^\]]*)\]", retune.stdout)[1].split(",")
    ]
    after = [
        float(v) for v in re.search(r"peak_after_db=\[([^\]]*)\]", retune.stdout)[1].split(",")
    ]
    print(f"ros2 service call retune: mode 2 {before[1]:.1f} -> {after[1]:.1f} dB")
    assert before[1] - after[1] >= 20
    gains = ros2.run(prefix + calls[1])
    assert gains.returncode == 0 and "success=True" in gains.stdout, gains.stdout
    statuses = Ros2Session.stop(echo)
    assert re.search(r"^sweep_id: [1-9]", statuses, re.MULTILINE), statuses[-2000:]
    assert re.search(r"^state: 2$", statuses, re.MULTILINE), statuses[-2000:]  # DONE
    ros2.check_alive()


def _generated_hashes(ros2: Ros2Session) -> dict[str, str]:
    """Type hashes that the tree's rosidl generator wrote into the built package's JSON."""
    found: dict[str, str] = {}
    for path in sorted((ros2.tree.install / "share" / "tube_modal_ros").glob("*/*.json")):
        for entry in json.loads(path.read_text())["type_hashes"]:
            found[entry["type_name"]] = entry["hash_string"]
    return found


def _set_gains(session: Ros2Session, namespace: str, gain: float) -> str:
    values = ", ".join([str(gain)] * 5)
    done = session.run(
        f"ros2 service call /{namespace}/set_gains tube_modal_ros/srv/SetGains "
        f"'{{gains: [{values}]}}'"
    )
    assert done.returncode == 0, done.stdout
    return done.stdout


def _start(ros2: Ros2Session, runtime: str, node: str, namespace: str) -> None:
    if runtime == "dds":
        ros2.spawn(_dds_run(node, namespace), runtime="dds")
    else:
        ros2.spawn(_ros2_run(node, "pt130", namespace))


@pytest.mark.parametrize("runtime", ["dds", "rclpy"])
def test_suite_nodes_are_ros_nodes_with_parameters(ros2: Ros2Session, runtime: str) -> None:
    # Humble's ROS_LOCALHOST_ONLY leaves room for 10 participants per domain on a host.
    ns = {"dds": "dds", "rclpy": "rcl"}[runtime]
    for node in NODES:
        _start(ros2, runtime, node, ns)
    listing = _nodes(ros2, [f"/{ns}/{n}" for n in NODES])
    print(listing)
    info = ros2.until(f"ros2 node info --no-daemon /{ns}/amplifier", r"set_parameters_atomically")
    assert f"/{ns}/section_voltages: tube_modal_ros/msg/SignalBlock" in info
    assert f"/{ns}/set_gains: tube_modal_ros/srv/SetGains" in info
    topic = ros2.run(f"ros2 topic info -v --no-daemon /{ns}/section_voltages").stdout
    assert "Node name: amplifier" in topic and "Node name: plant_sim" in topic, topic
    for topic, frame in (("section_gains", "amplifier"), ("modes", "plant_sim")):
        sec, frame_id = _latched_stamp(ros2, f"/{ns}/{topic}")
        assert sec > 1_700_000_000 and frame in frame_id, (topic, sec, frame_id)
    gains = ros2.run(f"ros2 topic info -v --no-daemon /{ns}/section_gains").stdout
    if ros2.distro != "humble":  # the hash the tree's rosidl generator gives SectionGains
        generated = _generated_hashes(ros2)["tube_modal_ros/msg/SectionGains"]
        assert f"Topic type hash: {generated}" in gains, gains
    got = ros2.run(f"ros2 param get --no-daemon /{ns}/amplifier command_range_v").stdout
    assert "Double value is: 10.0" in got, got
    listed = ros2.run(f"ros2 param list --no-daemon /{ns}/amplifier").stdout
    assert "command_range_v" in listed and "limit_high_v" in listed, listed
    described = ros2.run(f"ros2 param describe --no-daemon /{ns}/amplifier limit_high_v")
    assert "Read only: true" in described.stdout or "read-only" in described.stdout.lower()
    # Gains of 2 keep a 10 V command inside [-30, 130] V: accepted.
    assert "success=True" in _set_gains(ros2, ns, 2.0)
    refused = ros2.run(f"ros2 param set --no-daemon /{ns}/amplifier command_range_v 20.0")
    assert "Setting parameter failed" in refused.stdout, refused.stdout
    assert "success=True" in _set_gains(ros2, ns, 1.0)
    done = ros2.run(f"ros2 param set --no-daemon /{ns}/amplifier command_range_v 20.0")
    assert "Set parameter successful" in done.stdout, done.stdout
    got = ros2.run(f"ros2 param get --no-daemon /{ns}/amplifier command_range_v").stdout
    assert "Double value is: 20.0" in got, got
    # The new range takes effect: the same gains of 2 now reach -40 V and are refused.
    assert "success=False" in _set_gains(ros2, ns, 2.0)
    read_only = ros2.run(f"ros2 param set --no-daemon /{ns}/amplifier limit_high_v 500.0")
    assert "Setting parameter failed" in read_only.stdout, read_only.stdout
    ros2.check_alive()


def test_dds_runtime_warns_of_incompatible_qos_and_expires_rosout(ros2: Ros2Session) -> None:
    """A ``ros2 topic echo`` asking for transient-local ``sweep_status`` (the node writes it
    volatile) gets the warning rclpy gives, in ROS 2's console format; the node's ``/rosout``
    writer keeps its log 10 s, as rcl's."""
    node = ros2.spawn(_dds_run("frf_identifier", "q"), runtime="dds")
    _nodes(ros2, ["/q/frf_identifier"])
    ros2.run(
        "timeout -s INT -k 5 8 ros2 topic echo --no-daemon --qos-durability transient_local "
        "--qos-reliability reliable /q/sweep_status tube_modal_ros/msg/SweepStatus",
        timeout=30,
    )
    info = ros2.run("ros2 topic info -v --no-daemon /rosout").stdout
    out = Ros2Session.stop(node)
    warning = re.search(
        r"^\[WARN\] \[\d+\.\d{9}\] \[q\.frf_identifier\]: New subscription discovered on topic "
        r"'/q/sweep_status', requesting incompatible QoS\. No messages will be sent to it\. "
        r"Last incompatible policy: DURABILITY$",
        out,
        re.MULTILINE,
    )
    assert warning, out[-3000:]
    assert "Failed to parse type hash" not in info, info  # every endpoint has its hash
    ours = info.split("Node name: frf_identifier", 1)
    assert len(ours) == 2, info
    assert re.search(r"Lifespan: 10000000000 nanoseconds", ours[1].split("Node name:", 1)[0]), info


def test_a_crowded_humble_domain_refuses_the_participant_it_could_not_serve(
    ros2: Ros2Session,
) -> None:
    """Humble's rmw_cyclonedds sends localhost discovery to participant indices 0-8 only.
    DDS-runtime nodes started one after another until one is refused: the refusal is one
    line, and every node that did start is reachable by the ros2 tools (with one index
    freed for them), where before a node at index 9 or above was listed but never called."""
    if ros2.distro != "humble":
        pytest.skip("the participant index limit is Humble's (Jazzy takes up to 32)")
    import time

    started, refused, refused_k = [], None, -1
    for k in range(11):
        child = ros2.spawn(_dds_run("sensor", f"c{k}"), runtime="dds")
        deadline = time.monotonic() + 4.0  # a refusal comes as the domain is joined
        while child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        if child.poll() is not None:
            refused, refused_k = Ros2Session.stop(child), k
            ros2.children = [(a, c) for a, c in ros2.children if c is not child]
            break
        started.append((k, child))
    assert refused is not None, "eleven nodes started on a Humble localhost domain"
    assert "at most 9 per domain" in refused and "Traceback" not in refused, refused[-2000:]
    assert len(started) >= 6, (len(started), refused[-2000:])
    for k, c in [(k, c) for k, c in started if c.poll() is not None]:  # a late refusal
        late = Ros2Session.stop(c)
        assert "at most 9 per domain" in late and "Traceback" not in late, (k, late[-2000:])
        ros2.children = [(a, d) for a, d in ros2.children if d is not c]
    started = [(k, c) for k, c in started if c.poll() is None]
    _, child = started.pop()
    Ros2Session.stop(child)  # an index for the ros2 command
    ros2.children = [(a, c) for a, c in ros2.children if c is not child]
    for k, _ in started:
        got = ros2.until(f"ros2 param get --no-daemon /c{k}/sensor sensor.seed", "Integer value")
        assert "Integer value is" in got, (k, got)
    print(f"{len(started) + 1} DDS-runtime nodes fit; node c{refused_k} was refused in one line")
    ros2.check_alive()


def test_use_sim_time_stamps_follow_ros2_topic_pub_of_clock(ros2: Ros2Session) -> None:
    """A DDS-runtime amplifier with ``use_sim_time:=true`` stamps its section gains with
    the time ``ros2 topic pub`` gives on /clock."""
    ros2.spawn(_dds_run("amplifier", "sim") + " --ros-args -p use_sim_time:=true", "dds")
    _nodes(ros2, ["/sim/amplifier"])
    ros2.spawn("exec ros2 topic pub -r 20 /clock rosgraph_msgs/msg/Clock '{clock: {sec: 1234}}'")
    ros2.until("ros2 topic info --no-daemon /clock", r"Subscription count: [1-9]")
    import time

    time.sleep(1.0)
    assert "success=True" in _set_gains(ros2, "sim", 0.9)
    sec, frame_id = _latched_stamp(ros2, "/sim/section_gains")
    assert sec == 1234 and "amplifier" in frame_id, (sec, frame_id)
    ros2.check_alive()


def test_bad_signal_block_from_ros2_topic_pub_is_refused(ros2: Ros2Session) -> None:
    _start(ros2, "dds", "plant_sim", "dds")
    _start(ros2, "rclpy", "plant_sim", "rcl")
    _nodes(ros2, ["/dds/plant_sim", "/rcl/plant_sim"])
    diagnostics = ros2.spawn("ros2 topic echo /diagnostics diagnostic_msgs/msg/DiagnosticArray")
    for ns in ("dds", "rcl"):
        ros2.until(f"ros2 topic info --no-daemon /{ns}/section_voltages", r"Subscription count: 1")
        done = ros2.run(
            f"ros2 topic pub --once -w 1 /{ns}/section_voltages tube_modal_ros/msg/SignalBlock "
            "'{channels: 5, sample_rate: 1000000.0, data: [1.0, 2.0]}'"
        )
        assert done.returncode == 0, done.stdout
    for ns in ("dds", "rcl"):  # still serving after the bad block
        got = ros2.until(
            f"ros2 param get --no-daemon /{ns}/plant_sim model.modes", "Integer value is: 30"
        )
        assert got
    import time

    time.sleep(2.5)  # two more /diagnostics periods
    text = Ros2Session.stop(diagnostics)
    for ns in ("dds", "rcl"):
        status = re.search(
            rf"hardware_id: /{ns}/plant_sim[\s\S]*?key: rejected_blocks\s+value: '(\d+)'", text
        )
        assert status is not None and int(status[1]) >= 1, text[-3000:]
        assert re.search(rf"hardware_id: /{ns}/plant_sim", text)
    assert "is not a multiple of channels" in text
    ros2.check_alive()


MIXED = {
    # frf_identifier serves the sweep action, gain_optimizer the retune action: each on
    # each runtime across the two graphs
    "dds_sweep": {
        "amplifier": "rclpy",
        "plant_sim": "dds",
        "sensor": "rclpy",
        "frf_identifier": "dds",
        "gain_optimizer": "rclpy",
    },
    "dds_retune": {
        "amplifier": "dds",
        "plant_sim": "rclpy",
        "sensor": "dds",
        "frf_identifier": "rclpy",
        "gain_optimizer": "dds",
    },
}


def _latched_stamp(ros2: Ros2Session, topic: str) -> tuple[int, str]:
    """``header.stamp.sec`` and ``header.frame_id`` of a latched topic, by ``ros2 topic
    echo --once``."""
    echoed = ros2.until(
        "ros2 topic echo --once --no-daemon --qos-durability transient_local "
        f"--qos-reliability reliable {topic} --field header",
        r"^  sec: \d+",
        120,
    )
    sec = re.search(r"^  sec: (\d+)", echoed, re.MULTILINE)
    frame = re.search(r"^frame_id: (\S+)", echoed, re.MULTILINE)
    assert sec is not None and frame is not None, echoed
    return int(sec[1]), frame[1].strip("'")


def _gains_in_force(ros2: Ros2Session, ns: str) -> list[float]:
    echoed = ros2.until(
        f"ros2 topic echo --once --no-daemon --qos-durability transient_local "
        f"--qos-reliability reliable /{ns}/section_gains --field gains",
        r"array\('d', \[",
    )
    found = re.search(r"array\('d', \[([^\]]*)\]\)", echoed)
    assert found is not None, echoed
    return [float(x) for x in found[1].split(",")]


@pytest.mark.parametrize("graph", sorted(MIXED))
def test_mixed_graph_sweeps_and_retunes_by_service_and_action(
    ros2: Ros2Session, graph: str
) -> None:
    """A graph of both runtimes: ``ros2 service call`` retunes it; ``ros2 action send_goal
    --feedback`` sweeps and retunes it (feedback lines, a result); an rclpy ActionClient
    cancels a retune while it verifies the new gains, and the gains in force before it
    are in force again."""
    ns = {"dds_sweep": "mix", "dds_retune": "xim"}[graph]
    for node, runtime in MIXED[graph].items():
        _start(ros2, runtime, node, ns)
    _nodes(ros2, [f"/{ns}/{n}" for n in NODES])
    if graph == "dds_sweep":
        retune = ros2.run(
            f"ros2 service call /{ns}/retune tube_modal_ros/srv/Retune "
            "'{suppress_modes: [2], positive: true}'",
            timeout=600,
        )
        assert "success=True" in retune.stdout, retune.stdout
        before = _floats(retune.stdout, "peak_before_db")
        after = _floats(retune.stdout, "peak_after_db")
        print(f"mixed graph retune: mode 2 {before[1]:.1f} -> {after[1]:.1f} dB")
        assert before[1] - after[1] >= 20
    listed = ros2.until("ros2 action list -t", rf"/{ns}/retune")
    assert f"/{ns}/sweep [tube_modal_ros/action/Sweep]" in listed, listed
    assert f"/{ns}/retune [tube_modal_ros/action/Retune]" in listed, listed
    sweep = ros2.run(
        f"ros2 action send_goal /{ns}/sweep tube_modal_ros/action/Sweep "
        "'{per_section: true}' --feedback",
        timeout=300,
    )
    print(sweep.stdout[-1500:])
    assert "Goal finished with status: SUCCEEDED" in sweep.stdout, sweep.stdout[-3000:]
    assert sweep.stdout.count("Feedback:") >= 2, sweep.stdout[-3000:]
    assert re.search(r"Result:\s+success: true", sweep.stdout), sweep.stdout[-3000:]
    assert re.search(r"lines: [1-9]\d+", sweep.stdout), sweep.stdout[-3000:]
    assert "success=True" in _set_gains(ros2, ns, 1.0)  # uniform drive again
    retune = ros2.run(
        f"ros2 action send_goal /{ns}/retune tube_modal_ros/action/Retune "
        "'{suppress_modes: [2], positive: true}' --feedback",
        timeout=600,
    )
    print(retune.stdout[-2500:])
    assert "Goal finished with status: SUCCEEDED" in retune.stdout, retune.stdout[-3000:]
    for stage in ("sweep_before", "sweep_sections", "verify", "check"):
        assert f"stage: {stage}" in retune.stdout, (stage, retune.stdout[-3000:])
    assert re.search(r"Result:\s+success: true", retune.stdout), retune.stdout[-3000:]
    # The rclpy ActionClient: cancel while the new gains are on trial and being verified.
    assert "success=True" in _set_gains(ros2, ns, 0.9)
    assert _gains_in_force(ros2, ns) == [0.9] * 5
    client = ros2.run(
        f"python {ROOT / 'test' / 'ros2' / 'action_client.py'} {ns} retune verify", timeout=600
    )
    outcome = json.loads(client.stdout.strip().splitlines()[-1])
    print("cancelled retune:", outcome)
    assert outcome["cancel_sent"], outcome
    assert outcome["status"] == "CANCELED", outcome
    assert not outcome["success"]
    assert "cancelled during sweep" in outcome["message"], outcome
    assert "the previous gains are restored" in outcome["message"], outcome
    assert _gains_in_force(ros2, ns) == [0.9] * 5
    ros2.check_alive()


def test_graph_tests_pass_under_rclpy(ros2: Ros2Session) -> None:
    """The launch-free graph tests (sweep, retune, bad input, faults) on rclpy in-process."""
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "test/nodes/test_graph.py",
        ],
        cwd=ROOT,
        env=ros2.environment("rclpy", TUBE_MODAL_TEST_DOMAIN_ID=str(ros2.domain_id)),
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    print(done.stdout[-1500:])
    assert done.returncode == 0, done.stdout[-5000:] + done.stderr[-3000:]
    tests = len(re.findall(r"^def test_", (ROOT / "test/nodes/test_graph.py").read_text(), re.M))
    assert re.search(rf"\b{tests} passed\b", done.stdout), done.stdout[-2000:]


@pytest.mark.parametrize("runtime", ["dds", "rclpy"])
def test_parameters_as_users_write_them(ros2: Ros2Session, runtime: str, tmp_path) -> None:
    """Integers for doubles and empty lists, from ``-p``; the node logs to /rosout; a given
    scanner list is typed and read-only, and ``ros2 param dump`` loads back unchanged."""
    overrides = (
        "-p",
        "sample_rate_hz:=1000000",
        "-p",
        "sensor.bandwidth_hz:=50000",
        "-p",
        "scanner.sections.channel_of_section:=[]",
    )
    if runtime == "dds":
        command = _dds_run("sensor", "p") + " --ros-args " + shlex.join(overrides)
    else:
        command = _ros2_run("sensor", "pt130", "p", *overrides)
    rosout = ros2.spawn("ros2 topic echo /rosout rcl_interfaces/msg/Log")
    ros2.spawn(command, runtime=runtime)
    _nodes(ros2, ["/p/sensor"])
    got = ros2.run("ros2 param get --no-daemon /p/sensor sample_rate_hz").stdout
    assert "Double value is: 1000000.0" in got, got
    got = ros2.run("ros2 param get --no-daemon /p/sensor sensor.bandwidth_hz").stdout
    assert "Double value is: 50000.0" in got, got
    done = ros2.run("ros2 param set --no-daemon /p/sensor sensor.seed 7").stdout
    assert "Set parameter successful" in done, done
    refused = ros2.run("ros2 param set --no-daemon /p/sensor sensor.bandwidth_hz 9e9").stdout
    assert "Setting parameter failed" in refused, refused
    import time

    time.sleep(1.0)
    log = Ros2Session.stop(rosout)
    assert re.search(r"name: p\.sensor\s*\nmsg: parameter sensor\.seed set to 7", log), log[-3000:]
    # An empty scanner list (derived from the rest) is not declared; a given one is typed
    # and read-only; a dump loads back without changing anything.
    given = ("-p", "scanner.sections.channel_of_section:=[1, 2, 3, 4, 5]")
    if runtime == "dds":
        ros2.spawn(_dds_run("amplifier", "p") + " --ros-args " + shlex.join(given), "dds")
    else:
        ros2.spawn(_ros2_run("amplifier", "pt130", "p", *given))
    _nodes(ros2, ["/p/sensor", "/p/amplifier"])
    listed = ros2.run("ros2 param list --no-daemon /p/amplifier").stdout
    assert "channel_of_section" in listed and "z_ranges_mm" not in listed, listed
    described = ros2.run(
        "ros2 param describe --no-daemon /p/amplifier scanner.sections.channel_of_section"
    ).stdout
    assert "Type: integer array" in described and "Read only: true" in described, described
    dump = tmp_path / "amplifier.yaml"
    first = ros2.run(f"ros2 param dump --no-daemon /p/amplifier > {dump}")
    assert first.returncode == 0, first.stdout
    before = dump.read_text()
    loaded = ros2.run(f"ros2 param load --no-daemon /p/amplifier {dump}").stdout
    if ros2.distro == "humble":
        # Humble's ros2 param load cannot read back an empty string (gains_file: ''), from
        # an rclpy node as from a DDS-runtime one: its own error, the same for both
        assert "The 'string_value' field must be of type 'str'" in loaded, loaded
        ros2.check_alive()
        return
    assert "Set parameter command_range_v successful" in loaded, loaded
    assert "None" not in loaded, loaded
    again = ros2.run("ros2 param dump --no-daemon /p/amplifier").stdout
    assert again.strip().splitlines()[-len(before.strip().splitlines()) :] == (
        before.strip().splitlines()
    ), (before, again)
    ros2.check_alive()


def test_type_hashes_match_the_rosidl_generator(ros2: Ros2Session) -> None:
    """Every hash the DDS runtime writes equals the one of the tree's rosidl generator."""
    if ros2.distro == "humble":
        pytest.skip("Humble has no type hashes")
    from tube_modal_ros.runtime.interfaces import type_descriptions

    generated = _generated_hashes(ros2)
    share = ros2.tree.prefix / "share"
    standard = [
        "std_msgs/msg/Header",
        "diagnostic_msgs/msg/DiagnosticArray",
        "rcl_interfaces/msg/Log",
        "rcl_interfaces/msg/ParameterEvent",
        "rmw_dds_common/msg/ParticipantEntitiesInfo",
        "type_description_interfaces/srv/GetTypeDescription",
        "action_msgs/msg/GoalStatusArray",
        "action_msgs/srv/CancelGoal",
        "lifecycle_msgs/msg/TransitionEvent",
        "lifecycle_msgs/srv/GetAvailableTransitions",
        *(
            f"lifecycle_msgs/srv/{name}"
            for name in ("ChangeState", "GetState", "GetAvailableStates")
        ),
        *(
            f"rcl_interfaces/srv/{name}"
            for name in (
                "DescribeParameters",
                "GetParameterTypes",
                "GetParameters",
                "ListParameters",
                "SetParameters",
                "SetParametersAtomically",
            )
        ),
    ]
    for name in standard:
        for entry in json.loads((share / f"{name}.json").read_text())["type_hashes"]:
            generated[entry["type_name"]] = entry["hash_string"]
    mine = {name: type_descriptions.type_hash(name) for name in generated}
    assert "tube_modal_ros/action/Retune_SendGoal_Request" in generated  # the actions' too
    assert len(generated) > 60
    assert mine == generated


def test_get_type_description_answers_as_rclpy(ros2: Ros2Session) -> None:
    if ros2.distro == "humble":
        pytest.skip("Humble nodes have no ~/get_type_description")
    _start(ros2, "dds", "amplifier", "dds")
    _start(ros2, "rclpy", "amplifier", "rcl")
    _nodes(ros2, ["/dds/amplifier", "/rcl/amplifier"])
    wanted = _generated_hashes(ros2)["tube_modal_ros/srv/SetGains"]
    answers = {}
    for ns in ("dds", "rcl"):
        done = ros2.run(
            f"ros2 service call /{ns}/amplifier/get_type_description "
            "type_description_interfaces/srv/GetTypeDescription "
            f"'{{type_name: tube_modal_ros/srv/SetGains, type_hash: {wanted}, "
            "include_type_sources: false}'"
        )
        assert "successful=True" in done.stdout, done.stdout
        answers[ns] = done.stdout.split("response:", 1)[1].strip()
    assert answers["dds"] == answers["rcl"]
    unknown = ros2.run(
        "ros2 service call /dds/amplifier/get_type_description "
        "type_description_interfaces/srv/GetTypeDescription "
        f"'{{type_name: std_msgs/msg/Empty, type_hash: RIHS01_{'0' * 64}}}'"
    ).stdout
    assert "Type not currently in use by this node" in unknown, unknown
    got = ros2.run("ros2 param get --no-daemon /dds/amplifier start_type_description_service")
    assert "Boolean value is: True" in got.stdout, got.stdout


def test_z_controller_designs_and_scans_under_ros2(ros2: Ros2Session, tmp_path: Path) -> None:
    """``ros2 launch tube_modal_ros suite.launch.py zloop:=true``: the z_controller (rclpy)
    with the suite, its bench from the launch's parameter file; refusals first, then a
    per-section sweep, ``design_z_loop`` and ``run_scan`` through the real ``ros2 service
    call``, the scan's end on ``scan_status``, and Ctrl-C ends it cleanly.

    The launch (a participant of its own), six nodes, an echo and a tool are the nine
    participants Humble's localhost-only mode has room for: the test gives every process
    more, as docs/runtimes.md tells users with larger graphs to."""
    if ros2.distro == "humble":
        uri = tmp_path / "cyclonedds.xml"
        uri.write_text(
            "<CycloneDDS><Domain><Discovery><MaxAutoParticipantIndex>20"
            "</MaxAutoParticipantIndex></Discovery></Domain></CycloneDDS>\n"
        )
        ros2.env.update(CYCLONEDDS_URI=f"file://{uri}", TUBE_MODAL_MAX_PARTICIPANTS="20")
    launch = ros2.spawn("exec ros2 launch tube_modal_ros suite.launch.py zloop:=true")
    _nodes(ros2, [f"/tube/{n}" for n in (*NODES, "z_controller")])
    design = (
        "ros2 service call /tube/design_z_loop tube_modal_ros/srv/DesignZLoop "
        '"{structure: I+notch, apply: true}"'
    )
    scan = (
        "ros2 service call /tube/run_scan tube_modal_ros/srv/RunScan "
        '"{sample: grating, pixels: 32, lines: 40, line_rate_hz: 20.0}"'
    )
    refused = ros2.run(scan, timeout=60)
    assert "call design_z_loop with apply: true first" in refused.stdout, refused.stdout
    ros2.until(
        "ros2 param get --no-daemon /tube/z_controller design.gain_margin_db",
        r"Double value is: 6\.0",
    )
    sweep = ros2.run(
        'ros2 service call /tube/run_sweep tube_modal_ros/srv/RunSweep "{per_section: true}"',
        timeout=120,
    )
    assert "success=True" in sweep.stdout, sweep.stdout
    sweep_id = re.search(r"sweep_id=(\d+)", sweep.stdout)
    assert sweep_id is not None
    ros2.until(
        "ros2 topic echo --once --no-daemon --qos-durability transient_local "
        "--qos-reliability reliable /tube/frequency_response --field sweep_id",
        rf"^{sweep_id[1]}$",
        180,
    )
    designed = ros2.until(design, r"success=True", 300)
    assert "measured_crossover_hz=" in designed and "notch" in designed
    status = ros2.spawn("exec ros2 topic echo --no-daemon /tube/scan_status --field message")
    ros2.until("ros2 topic info --no-daemon /tube/scan_status", r"Subscription count: [1-9]", 180)
    started = ros2.run(scan, timeout=60)
    assert "success=True" in started.stdout, started.stdout
    ros2.until(  # the scan has ended once there is nothing to abort
        "ros2 service call /tube/abort_scan tube_modal_ros/srv/AbortScan",
        "no scan is running",
        180,
    )
    text = Ros2Session.stop(status, timeout=10)
    assert "tracking error rms" in text, text[-2000:]
    # the same as an action: a line of feedback per line, the figures as the result
    scanned = ros2.run(
        "ros2 action send_goal /tube/scan tube_modal_ros/action/Scan "
        '"{sample: grating, pixels: 32, lines: 6, line_rate_hz: 20.0}" --feedback',
        timeout=180,
    )
    assert "Goal finished with status: SUCCEEDED" in scanned.stdout, scanned.stdout[-3000:]
    assert re.search(r"lines_done: 6", scanned.stdout), scanned.stdout[-3000:]
    assert "tracking error rms" in scanned.stdout, scanned.stdout[-3000:]
    # an rclpy ActionClient cancels a long scan: the tube is retracted and held
    client = ros2.run(
        f"python {ROOT / 'test' / 'ros2' / 'action_client.py'} tube scan 2", timeout=300
    )
    outcome = json.loads(client.stdout.strip().splitlines()[-1])
    print("cancelled scan:", outcome)
    assert outcome["status"] == "CANCELED", outcome
    assert 2 <= outcome["lines_done"] < 200, outcome
    assert "retracted" in outcome["message"], outcome
    assert outcome["retracted_z_m"] < 0, outcome
    ros2.check_alive()
    out = Ros2Session.stop(launch, timeout=30)
    assert launch.returncode == 0, out[-3000:]
    assert re.search(r"\[z_controller-\d+\]: process has finished cleanly", out), out[-3000:]

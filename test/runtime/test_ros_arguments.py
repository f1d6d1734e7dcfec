"""rcl's standard arguments under the DDS runtime: taken as rclpy takes them, honoured where
the runtime can, refused in one line where it cannot (never a traceback)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from tube_modal_ros.errors import ConfigError
from tube_modal_ros.runtime.parameters import parse_ros_arguments
from tube_modal_ros.runtime.testing import TestGraph, fresh_domain_id


def test_logging_and_security_arguments_are_parsed_as_rcl_takes_them(tmp_path) -> None:
    config = tmp_path / "log.config"
    config.write_text("")
    parsed, rest = parse_ros_arguments(
        [
            "x",
            "--ros-args",
            "--log-level",
            "DEBUG",
            "--log-level",
            "tube.sensor:=warn",
            "--disable-rosout-logs",
            "--disable-stdout-logs",
            "--enable-external-lib-logs",
            "--log-config-file",
            str(config),
            "--enclave",
            "/",
            "-p",
            "a:=1",
        ]
    )
    assert rest == ["x"]
    assert parsed.log_level("tube.sensor") == "warn" and parsed.log_level("tube.plant") == "debug"
    assert not parsed.rosout_logs and not parsed.stdout_logs and parsed.external_lib_logs
    assert parsed.log_config_file == config and parsed.enclave == "/"
    assert parsed.overrides == {"a": 1}
    with pytest.raises(ConfigError, match="--log-level 'loud': the level must be one of debug"):
        parse_ros_arguments(["--ros-args", "--log-level", "loud"])
    with pytest.raises(ConfigError, match="option --enclave needs a value"):
        parse_ros_arguments(["--ros-args", "--enclave"])


def _run(*ros_args: str, node: str = "sensor", **extra: str) -> subprocess.CompletedProcess[str]:
    """A node (sensor) under the DDS runtime, stopped after it started (or failed to)."""
    env = {
        **os.environ,
        **extra,
        "TUBE_MODAL_RUNTIME": "dds",
        "ROS_DOMAIN_ID": str(fresh_domain_id()),
        "PYTHONUNBUFFERED": "1",
    }
    code = (
        "import sys, threading, os, signal\n"
        f"from tube_modal_ros.nodes.{node} import main\n"
        "stop = threading.Timer(4.0, lambda: os.kill(os.getpid(), signal.SIGINT))\n"
        "stop.daemon = True\n"
        "stop.start()\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code, "--ros-args", *ros_args],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.mark.slow
def test_a_node_takes_log_level_debug_and_quiet_console() -> None:
    debug = _run("--log-level", "debug", "-p", "sensor.seed:=3")
    assert debug.returncode == 0, debug.stderr
    quiet = _run("--disable-stdout-logs", "--disable-rosout-logs")
    assert quiet.returncode == 0, quiet.stderr
    assert "[INFO]" not in quiet.stderr and "[INFO]" not in quiet.stdout
    # rcutils' console line (frf_identifier warns of the thin shell as it starts)
    line = r"\[WARN\] \[\d{10}\.\d{9}\] \[frf_identifier\]: wall thickness"
    plain = _run(node="frf_identifier")
    assert re.search("^" + line, plain.stderr, re.MULTILINE), plain.stderr
    custom = _run(
        node="frf_identifier",
        RCUTILS_CONSOLE_OUTPUT_FORMAT="{severity} {name} {line_number}: {message}",
        RCUTILS_LOGGING_USE_STDOUT="1",
    )
    assert re.search(r"^WARN frf_identifier \d+: wall", custom.stdout, re.M), custom.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    ("ros_args", "said"),
    [
        (("--enclave", "/secure"), "--enclave /secure: the DDS runtime has no security enclaves"),
        (("--log-config-file", "/nonexistent.conf"), "does not exist"),
        (("--log-level", "chatty"), "the level must be one of"),
    ],
)
def test_what_the_runtime_cannot_honour_is_refused_in_one_line(ros_args, said) -> None:
    done = _run(*ros_args)
    assert done.returncode == 2, done.stderr
    assert said in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_use_sim_time_follows_clock_as_rclpys_time_source_does() -> None:
    """use_sim_time, declared on every node as rclpy's TimeSource declares it: true makes
    the node clock the time of the last /clock message (0 before one), false system time
    again; a value that is not a bool is refused with the reason."""
    import time

    from tube_modal_ros.runtime import api
    from tube_modal_ros.runtime.interfaces import dds_interfaces

    clock_type = dds_interfaces.message("rosgraph_msgs/msg/Clock")
    stamp = dds_interfaces.message("builtin_interfaces/msg/Time")
    with TestGraph(args=["--ros-args", "-p", "use_sim_time:=true"]) as graph:
        node = graph.node("clocked", "t")
        source = graph.node("player", "t")
        assert node.get_parameter("use_sim_time").value is True
        assert node.get_clock().now().nanoseconds == 0  # no /clock yet
        publisher = source.create_publisher(
            clock_type,
            "/clock",
            api.QoSProfile(depth=1, reliability=api.ReliabilityPolicy.BEST_EFFORT),
        )
        assert graph.spin_until(lambda: publisher.get_subscription_count() >= 1, 10)
        deadline = time.monotonic() + 10
        while node.get_clock().now().nanoseconds != 42_000_000_500 and time.monotonic() < deadline:
            publisher.publish(clock_type(clock=stamp(sec=42, nanosec=500)))
            graph.spin_until(lambda: False, 0.05)
        assert node.get_clock().now().nanoseconds == 42_000_000_500
        assert node.get_clock().now().to_msg().sec == 42
        (off,) = node.set_parameters([api.Parameter("use_sim_time", value=False)])
        assert off.successful
        assert abs(node.get_clock().now().nanoseconds - time.time_ns()) < 5e9
        (bad,) = node.set_parameters([api.Parameter("use_sim_time", value="yes")])
        assert not bad.successful and "use_sim_time" in bad.reason

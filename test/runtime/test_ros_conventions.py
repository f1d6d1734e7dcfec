"""ROS 2 conventions of the DDS runtime that have a known answer without ROS 2 installed.

The wire behaviour against the real rmw_cyclonedds_cpp and ros2cli is checked in
``test/ros2``; here: the text forms rmw_cyclonedds_cpp uses, the Cyclone configuration it
derives from the environment, rcl's remapping rules, and the rclpy logger call style.
"""

from __future__ import annotations

import logging
import uuid

import pytest

from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.dds.context import LOOPBACK_CONFIG, discovery_config
from tube_modal_ros.runtime.dds.graph import csid_to_string, discovery_types, gid_bytes
from tube_modal_ros.runtime.dds.logging import RcutilsLogger
from tube_modal_ros.runtime.dds.parameter_service import (
    ParameterType,
    from_parameter_value,
    to_parameter_value,
)
from tube_modal_ros.runtime.distro import gid_size, ros_distro
from tube_modal_ros.runtime.interfaces import dds_interfaces
from tube_modal_ros.runtime.parameters import parse_ros_arguments


def test_client_id_text_is_that_of_rmw_cyclonedds() -> None:
    # csid_to_string: std::hex, setw(2) on the first byte only, '.' between bytes.
    data = bytes([0x01, 0x10, 0xAB, 0x00, *range(12)])
    assert csid_to_string(data) == " 1.10.ab.0.0.1.2.3.4.5.6.7.8.9.a.b"
    assert csid_to_string(bytes([0xFE] + [0] * 15)).startswith("fe.0.")


def test_gid_layout_per_distribution(monkeypatch: pytest.MonkeyPatch) -> None:
    guid = uuid.UUID("0110655c-41f5-9f33-c9fd-637d000001c1")
    assert gid_bytes(guid, 24) == list(guid.bytes) + [0] * 8
    assert gid_bytes(guid, 16) == list(guid.bytes)
    monkeypatch.delenv("TUBE_MODAL_ROS_DISTRO", raising=False)
    monkeypatch.delenv("ROS_DISTRO", raising=False)
    assert ros_distro() == "humble" and gid_size() == 24
    monkeypatch.setenv("ROS_DISTRO", "jazzy")
    assert ros_distro() == "jazzy" and gid_size() == 16
    monkeypatch.setenv("TUBE_MODAL_ROS_DISTRO", "humble")
    assert ros_distro() == "humble"
    gid, _, info = discovery_types(16)
    sample = info(gid=gid(data=list(range(16))))
    # Gid (16) + empty sequence: 16 + 4 bytes of XCDR1 after the 4-byte encapsulation.
    assert len(sample.serialize(use_version_2=False)) == 4 + 16 + 4


@pytest.mark.parametrize(
    ("distro", "env", "expect"),
    [
        ("humble", {}, "loopback"),
        ("humble", {"ROS_LOCALHOST_ONLY": "1"}, "loopback"),
        ("humble", {"ROS_LOCALHOST_ONLY": "0"}, ""),
        ("humble", {"CYCLONEDDS_URI": "file:///x.xml"}, "file:///x.xml"),
        ("jazzy", {}, "loopback"),
        ("jazzy", {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, "loopback"),
        ("jazzy", {"ROS_LOCALHOST_ONLY": "1"}, "loopback"),
        (
            "jazzy",
            {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.2;h2"},
            "<CycloneDDS><Domain><General><AllowMulticast>false</AllowMulticast></General>"
            "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
            "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex><Peers>"
            '<Peer address="localhost"/><Peer address="10.0.0.2"/><Peer address="h2"/>'
            "</Peers></Discovery></Domain></CycloneDDS>,",
        ),
        (
            "jazzy",
            {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT", "ROS_STATIC_PEERS": "h2"},
            "",
        ),
        (
            "jazzy",
            {"CYCLONEDDS_URI": "file:///x.xml"},
            "<CycloneDDS><Domain><Discovery><ParticipantIndex>auto</ParticipantIndex>"
            "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex></Discovery></Domain>"
            "</CycloneDDS>,file:///x.xml",
        ),
    ],
)
def test_discovery_configuration_as_rmw_cyclonedds(
    distro: str, env: dict[str, str], expect: str
) -> None:
    got = discovery_config(env, distro)
    if expect == "loopback":
        # Humble's rmw_cyclonedds sends discovery to indices 0-8 only under localhost-only
        humble_localhost = distro == "humble" and env.get("ROS_LOCALHOST_ONLY") == "1"
        limit = 8 if humble_localhost else 32
        assert got.startswith(LOOPBACK_CONFIG.format(max_participants=limit, whc_high="8MB"))
        assert "<AllowMulticast>false</AllowMulticast>" in got
    else:
        assert got == expect


def test_discovery_off_uses_a_private_tag() -> None:
    got = discovery_config({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}, "jazzy")
    assert "<ParticipantIndex>none</ParticipantIndex><Tag>ros_discovery_off_" in got


def test_remapping_follows_rcl(graph) -> None:
    args, _ = parse_ros_arguments(
        [
            "--ros-args",
            "-r",
            "command:=cmd2",
            "-r",
            "/tube/section_command:=/other/sc",
            "-r",
            "sensor:displacement:=raw",
            "-r",
            "amplifier:__ns:=/amp",
        ]
    )
    assert args.remap_rules("amplifier") == [
        ("command", "cmd2"),
        ("/tube/section_command", "/other/sc"),
    ]
    assert args.node_identity("amplifier", "/tube") == ("amplifier", "/amp")
    assert args.node_identity("sensor", "/tube") == ("sensor", "/tube")
    context = api.Context()
    context.init(
        ["--ros-args", "-r", "command:=cmd2", "-r", "/tube/section_command:=/other/sc"],
        domain_id=graph.domain_id,
    )
    try:
        node = api.Node("amplifier", namespace="/tube", context=context)
        assert node.resolve_topic_name("command") == "/tube/cmd2"  # relative from and to
        assert node.resolve_topic_name("/tube/command") == "/tube/cmd2"
        assert node.resolve_topic_name("section_command") == "/other/sc"
        assert node.resolve_topic_name("~/state") == "/tube/amplifier/state"
    finally:
        context.shutdown()


def test_logger_takes_one_message_as_rclpy(caplog: pytest.LogCaptureFixture) -> None:
    sent: list[tuple[int, str, str]] = []
    logger = RcutilsLogger(
        "tube.amplifier", lambda lv, name, text, fn, ln: sent.append((lv, name, text))
    )
    with caplog.at_level(logging.INFO):
        for _ in range(3):
            logger.warning("clipped", once=True)
        logger.info("started")
        logger.debug("hidden")
    assert sent == [(30, "tube.amplifier", "clipped"), (20, "tube.amplifier", "started")]
    assert [r.getMessage() for r in caplog.records] == ["clipped", "started"]
    with pytest.raises(TypeError):
        logger.info("%s", "no format arguments")  # type: ignore[call-arg]
    assert logger.warn == logger.warning  # rclpy's alias


def test_parameter_values_round_trip() -> None:
    value_type = dds_interfaces.message("rcl_interfaces/msg/ParameterValue")
    for value, kind in [
        (True, ParameterType.BOOL),
        (3, ParameterType.INTEGER),
        (2.5, ParameterType.DOUBLE),
        ("fe", ParameterType.STRING),
        ([1, 2], ParameterType.INTEGER_ARRAY),
        ([1.0, 0.5], ParameterType.DOUBLE_ARRAY),
        (["a", "b"], ParameterType.STRING_ARRAY),
        ([True, False], ParameterType.BOOL_ARRAY),
    ]:
        message = to_parameter_value(value, value_type)
        assert message.type == kind
        wire = type(message).deserialize(message.serialize(use_version_2=False))
        assert from_parameter_value(wire) == value

"""Contexts: domain selection, loopback configuration, life cycle."""

from __future__ import annotations

import pytest

from tube_modal_ros.errors import ConfigError, InterfaceError
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.dds.context import LOOPBACK_CONFIG


def test_ros_domain_id_is_honoured(monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    context = api.Context()
    context.init([])
    assert context.domain_id == 42
    node = api.Node("probe", context=context)
    assert node.context.participant.get_domain_id() == 42
    context.shutdown()


@pytest.mark.parametrize("text", ["abc", "233", "-1"])
def test_bad_domain_ids_are_refused(monkeypatch, text: str) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", text)
    with pytest.raises(ConfigError, match=repr(text) if text == "abc" else "allowed range"):
        api.Context().init([])


def test_loopback_configuration_keeps_traffic_local() -> None:
    assert 'NetworkInterface address="127.0.0.1"' in LOOPBACK_CONFIG
    assert "<AllowMulticast>false</AllowMulticast>" in LOOPBACK_CONFIG
    assert '<Peer address="localhost"/>' in LOOPBACK_CONFIG


def test_shutdown_destroys_nodes_and_refuses_new_ones(graph) -> None:
    node = graph.node("short_lived")
    graph.context.shutdown()
    assert not graph.context.ok()
    with pytest.raises(InterfaceError, match="was destroyed"):
        node.create_publisher(api.ParameterDescriptor, "x", 10)
    with pytest.raises(InterfaceError, match="not initialised"):
        api.Node("late", context=graph.context)
    graph.spin_until(lambda: False, 0.05)  # spinning a shut-down context returns at once


def test_invalid_names_are_refused(graph) -> None:
    with pytest.raises(InterfaceError, match="invalid node name"):
        api.Node("9lives", context=graph.context)
    node = graph.node("named")
    with pytest.raises(InterfaceError, match="invalid topic or service name"):
        node.resolve_topic_name("bad-topic")
    assert node.resolve_topic_name("~/status") == "/named/status"


def test_on_a_humble_localhost_domain_only_the_indices_humble_calls_are_taken() -> None:
    """Humble's rmw_cyclonedds sends discovery to the ports of participant indices 0-8 only:
    a DDS-runtime participant at 9 or above would show in ``ros2 node list`` and never
    answer, so there the runtime takes 0-8 and refuses a tenth process in one line."""
    from tube_modal_ros.runtime.dds.context import discovery_config

    humble = discovery_config({"ROS_LOCALHOST_ONLY": "1"}, "humble")
    assert "<MaxAutoParticipantIndex>8</MaxAutoParticipantIndex>" in humble
    for env, distro in (({}, "humble"), ({"ROS_LOCALHOST_ONLY": "1"}, "jazzy")):
        assert "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>" in discovery_config(
            env, distro
        )
    raised = discovery_config(
        {"ROS_LOCALHOST_ONLY": "1", "TUBE_MODAL_MAX_PARTICIPANTS": "20"}, "humble"
    )
    assert "<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>" in raised

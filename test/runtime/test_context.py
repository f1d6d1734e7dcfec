"""Contexts: domain selection, loopback configuration, life cycle."""

from __future__ import annotations

import pytest

from tube_modal_ros.errors import ConfigError, InterfaceError
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.dds.context import LOOPBACK_CONFIG
from tube_modal_ros.runtime.testing import private_domain_id


@pytest.fixture
def private_domain(monkeypatch) -> int:
    """``ROS_DOMAIN_ID`` set to this process's leased test domain: a participant of these
    tests never joins domain 0 or one another test's suite runs on."""
    domain_id = private_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    return domain_id


def test_ros_domain_id_is_honoured(private_domain: int) -> None:
    context = api.Context()
    context.init([])
    assert context.domain_id == private_domain
    node = api.Node("probe", context=context)
    assert node.context.participant.get_domain_id() == private_domain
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


def test_an_enforced_security_environment_stops_the_dds_runtime_in_one_line(tmp_path) -> None:
    """ROS_SECURITY_ENABLE=true with Enforce: a node on the DDS runtime (no DDS Security in
    the PyPI wheel) refuses to start, in one line, instead of joining unsecured."""
    import os

    from tube_modal_ros.runtime.testing import run_cli

    env = {
        **os.environ,
        "TUBE_MODAL_RUNTIME": "dds",
        "ROS_SECURITY_ENABLE": "true",
        "ROS_SECURITY_STRATEGY": "Enforce",
        "ROS_SECURITY_KEYSTORE": str(tmp_path / "keystore"),
    }
    done = run_cli("run", "sensor", timeout=60, env=env)
    assert done.returncode == 2, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("[ERROR]")]
    assert len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
    assert "ROS_SECURITY_STRATEGY=Enforce" in errors[0] and "no DDS Security" in errors[0]


@pytest.mark.parametrize("strategy", ["Permissive", ""])
def test_a_permissive_security_environment_warns_once_and_runs(
    monkeypatch, capsys, private_domain: int, strategy: str
) -> None:
    """Permissive (rcl's default when the strategy is not Enforce): one warning, then the
    node runs unsecured, as rcl runs without a keystore."""
    from tube_modal_ros.runtime.dds import context as dds_context

    monkeypatch.setenv("ROS_SECURITY_ENABLE", "true")
    monkeypatch.setenv("ROS_SECURITY_STRATEGY", strategy)
    monkeypatch.setattr(dds_context, "_SECURITY_WARNED", dds_context.threading.Event())
    for _ in range(2):
        context = dds_context.Context()
        context.init([])
        api.Node("probe", context=context)
        context.shutdown()
    said = capsys.readouterr().err
    assert said.count("ROS_SECURITY_ENABLE=true, strategy Permissive") == 1, said
    assert "runs unsecured" in said


@pytest.mark.parametrize("value", ["TRUE", "1", "false", ""])
def test_security_is_on_only_for_true_as_rcl_reads_it(value: str) -> None:
    from tube_modal_ros.runtime.dds.context import check_security

    check_security({"ROS_SECURITY_ENABLE": value, "ROS_SECURITY_STRATEGY": "Enforce"})
    with pytest.raises(InterfaceError, match="Enforce"):
        check_security({"ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce"})


def test_an_interface_gives_its_configuration_and_a_missing_one_is_named(tmp_path) -> None:
    """``TUBE_MODAL_DDS_INTERFACE``: that interface only, multicast on; by name or by one
    of its addresses. One this host has not stops the start, naming it and the interfaces
    there are; loopback is never the silent fall back."""
    import socket

    from tube_modal_ros.runtime.dds.context import discovery_config
    from tube_modal_ros.runtime.dds.network import resolve_interface

    config = discovery_config({"TUBE_MODAL_DDS_INTERFACE": "lo"}, "humble")
    assert '<NetworkInterface name="lo" multicast="true"/>' in config
    assert "<AllowMulticast>true</AllowMulticast>" in config and "127.0.0.1" not in config
    assert resolve_interface("127.0.0.1") == ("address", "127.0.0.1")
    names = [name for _, name in socket.if_nameindex()]
    for bad in ("tube9", "10.254.254.254"):
        with pytest.raises(ConfigError) as caught:
            discovery_config({"TUBE_MODAL_DDS_INTERFACE": bad}, "jazzy")
        assert repr(bad) in str(caught.value) and "not on this host" in str(caught.value)
        assert all(name in str(caught.value) for name in names)
    with pytest.raises(ConfigError, match="contradicts ROS_LOCALHOST_ONLY=1"):
        discovery_config({"TUBE_MODAL_DDS_INTERFACE": "lo", "ROS_LOCALHOST_ONLY": "1"}, "humble")
    # the file of tube-modal dds-config for the same interface, or nothing else
    written = tmp_path / "dds.xml"
    written.write_text(config)
    both = {"TUBE_MODAL_DDS_INTERFACE": "lo", "CYCLONEDDS_URI": f"file://{written}"}
    assert discovery_config(both, "humble") == config
    other = {**both, "CYCLONEDDS_URI": "<CycloneDDS/>"}
    with pytest.raises(ConfigError, match="both configure the network"):
        discovery_config(other, "humble")


def test_run_with_a_missing_interface_refuses_in_one_line() -> None:
    from tube_modal_ros.runtime.testing import run_cli

    done = run_cli("run", "sensor", "--interface", "tube9", timeout=60)
    assert done.returncode == 2, done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(errors) == 1 and "network interface 'tube9' is not on this host" in errors[0]

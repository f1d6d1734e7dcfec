"""Parameters: declaration with type and range, ROS 2 YAML files, command-line overrides."""

from __future__ import annotations

from pathlib import Path

import pytest

from tube_modal_ros.errors import ConfigError, ParameterError
from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.parameters import parse_ros_arguments
from tube_modal_ros.runtime.testing import TestGraph

YAML = """
/**:
  ros__parameters:
    sample_rate_hz: 500000.0
    shared: everyone
plant_sim:
  ros__parameters:
    sample_rate_hz: 1000000
    model:
      method: fe
      modes: 30
/tube/amplifier:
  ros__parameters:
    limit_high_v: 120.0
"""


def _rate() -> api.ParameterDescriptor:
    return api.ParameterDescriptor(
        description="sample rate in Hz",
        floating_point_range=[api.FloatingPointRange(from_value=1e3, to_value=1e7)],
    )


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(YAML)
    return path


def test_wildcard_and_node_keys_with_nested_names(params_file: Path) -> None:
    with TestGraph(args=["--ros-args", "--params-file", str(params_file)]) as graph:
        plant = graph.node("plant_sim")
        other = graph.node("sensor")
        assert plant.declare_parameter("sample_rate_hz", 1e6, _rate()).value == 1e6
        assert isinstance(plant.get_parameter("sample_rate_hz").value, float)
        assert plant.declare_parameter("model.method", "ritz").value == "fe"
        assert plant.declare_parameter("model.modes", 10).value == 30
        assert plant.declare_parameter("shared", "").value == "everyone"
        assert other.declare_parameter("sample_rate_hz", 1e6, _rate()).value == 5e5


def test_fully_qualified_key_matches_only_its_namespace(params_file: Path) -> None:
    args = ["--ros-args", "--params-file", str(params_file)]
    with TestGraph(args=args) as graph:
        inside = graph.node("amplifier", "tube")
        outside = graph.node("amplifier", "other")
        assert inside.declare_parameter("limit_high_v", 130.0).value == 120.0
        assert outside.declare_parameter("limit_high_v", 130.0).value == 130.0
        # A relative key names a node of the root namespace, as in rcl.
        assert graph.node("plant_sim", "tube").declare_parameter("model.modes", 10).value == 10


def test_out_of_range_override_is_rejected_with_name_value_and_range(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("plant_sim:\n  ros__parameters:\n    sample_rate_hz: 5.0e8\n")
    with TestGraph(args=["--ros-args", "--params-file", str(path)]) as graph:
        node = graph.node("plant_sim")
        with pytest.raises(
            ParameterError,
            match=r"'sample_rate_hz': value 500000000.0 is "
            r"outside the allowed range \[1000.0, 10000000.0\]",
        ):
            node.declare_parameter("sample_rate_hz", 1e6, _rate())


def test_set_parameters_checks_type_range_and_read_only(graph) -> None:
    node = graph.node("amplifier")
    node.declare_parameter("sample_rate_hz", 1e6, _rate())
    node.declare_parameter("limit_high_v", 130.0, api.ParameterDescriptor(read_only=True))
    results = node.set_parameters(
        [
            api.Parameter("sample_rate_hz", value=2e6),
            api.Parameter("sample_rate_hz", value=1e9),
            api.Parameter("sample_rate_hz", value="fast"),
            api.Parameter("limit_high_v", value=500.0),
            api.Parameter("missing", value=1),
        ]
    )
    assert [r.successful for r in results] == [True, False, False, False, False]
    assert "outside the allowed range" in results[1].reason
    assert "expected a double" in results[2].reason
    assert "read-only" in results[3].reason
    assert node.get_parameter("sample_rate_hz").value == 2e6
    assert node.get_parameter("limit_high_v").value == 130.0


def test_command_line_overrides_and_remaps() -> None:
    args = [
        "--ros-args",
        "-p",
        "modes:=12",
        "-p",
        "method:=ritz",
        "-r",
        "__ns:=/bench",
        "-r",
        "__node:=plant",
    ]
    with TestGraph(args=args) as graph:
        node = graph.node("plant_sim")
        assert node.get_fully_qualified_name() == "/bench/plant"
        assert node.declare_parameter("modes", 5).value == 12
        assert node.declare_parameter("method", "fe").value == "ritz"


def test_integer_range_and_type_mismatch(graph) -> None:
    node = graph.node("plant_sim")
    modes = api.ParameterDescriptor(integer_range=[api.IntegerRange(from_value=1, to_value=200)])
    with pytest.raises(ParameterError, match="value 0 is outside the allowed range"):
        node.declare_parameter("modes", 0, modes)
    node.declare_parameter("count", 3)
    (result,) = node.set_parameters([api.Parameter("count", value="x")])
    assert not result.successful
    assert "expected a integer value, got 'x'" in result.reason


def test_bad_parameter_files_and_arguments(tmp_path: Path) -> None:
    from tube_modal_ros.runtime.parameters import load_parameter_file

    with pytest.raises(ConfigError, match="cannot read parameter file"):
        load_parameter_file(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("a: [1,\n")
    with pytest.raises(ConfigError, match="is not valid YAML"):
        load_parameter_file(broken)
    empty = tmp_path / "empty.yaml"
    empty.write_text("plant_sim:\n  typo: {}\n")
    with pytest.raises(ConfigError, match="no 'ros__parameters' section"):
        load_parameter_file(empty)
    with pytest.raises(ConfigError, match="needs a value"):
        parse_ros_arguments(["--ros-args", "--params-file"])
    with pytest.raises(ConfigError, match="must read name:=value"):
        parse_ros_arguments(["--ros-args", "-p", "modes=3"])

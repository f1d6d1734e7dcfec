"""ROS 2 parameters for the Cyclone DDS runtime: values, descriptors, files and arguments.

Parameter files have the ROS 2 layout (``node_name: ros__parameters: {...}``) with node keys
that are fully qualified names, relative names (taken from the root namespace, as rcl does),
or wildcards (``/**`` any node, ``*`` one name token). Nested dictionaries under
``ros__parameters`` give dotted names. Command lines follow ``--ros-args`` with
``--params-file FILE``, ``-p name:=value`` and ``-r __ns:=/ns`` / ``-r __node:=name``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError, ParameterError

__all__ = [
    "FloatingPointRange",
    "IntegerRange",
    "Parameter",
    "ParameterDescriptor",
    "RosArguments",
    "SetParametersResult",
    "check_value",
    "load_parameter_file",
    "parameters_for_node",
    "parse_ros_arguments",
]


@dataclass
class FloatingPointRange:
    """Allowed interval of a double parameter (``rcl_interfaces/msg/FloatingPointRange``)."""

    from_value: float = 0.0
    to_value: float = 0.0
    step: float = 0.0


@dataclass
class IntegerRange:
    """Allowed interval of an integer parameter (``rcl_interfaces/msg/IntegerRange``)."""

    from_value: int = 0
    to_value: int = 0
    step: int = 0


@dataclass
class ParameterDescriptor:
    """Description and constraints of a parameter (``rcl_interfaces/msg/ParameterDescriptor``)."""

    name: str = ""
    type: int = 0
    description: str = ""
    additional_constraints: str = ""
    read_only: bool = False
    dynamic_typing: bool = False
    floating_point_range: list[FloatingPointRange] = field(default_factory=list)
    integer_range: list[IntegerRange] = field(default_factory=list)


@dataclass
class SetParametersResult:
    """Outcome of setting one parameter (``rcl_interfaces/msg/SetParametersResult``)."""

    successful: bool = False
    reason: str = ""


@dataclass(frozen=True)
class Parameter:
    """A named parameter value, as ``rclpy.parameter.Parameter`` (``name``, ``value``)."""

    name: str
    value: Any = None


class _RosLoader(yaml.SafeLoader):
    """YAML loader that reads ``1e6`` and ``5.0e8`` as floats, as rcl's parser does."""


_RosLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_RosLoader)


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        kinds = {_kind(item) for item in value}
        if not kinds:
            return "array"
        if kinds == {"integer", "double"}:
            return "double_array"
        if len(kinds) == 1:
            return f"{kinds.pop()}_array"
    message = f"unsupported parameter value {value!r} of type {type(value).__name__}"
    raise ParameterError(message)


def check_value(name: str, value: Any, descriptor: ParameterDescriptor, declared: Any) -> Any:
    """Validate ``value`` against the type of ``declared`` and the ranges of ``descriptor``.

    Returns the value to store (an integer is accepted for a double parameter and widened).

    Raises
    ------
    ParameterError
        Wrong type or outside the allowed range; the message names both.
    """
    kind = _kind(value)
    expected = _kind(declared) if declared is not None else kind
    if expected == "double" and kind == "integer":
        value, kind = float(value), "double"
    if expected == "double_array" and kind in ("integer_array", "array"):
        value, kind = [float(v) for v in value], "double_array"
    if kind == "array" and expected.endswith("array"):
        kind = expected
    if kind != expected and not descriptor.dynamic_typing:
        message = f"parameter {name!r}: expected a {expected} value, got {value!r} ({kind})"
        raise ParameterError(message)
    items = value if isinstance(value, (list, tuple)) else [value]
    for item in items:
        if isinstance(item, float) and not math.isfinite(item):
            message = f"parameter {name!r}: value {item!r} is not finite"
            raise ParameterError(message)
        for span in descriptor.floating_point_range if isinstance(item, float) else []:
            if not span.from_value <= item <= span.to_value:
                message = (
                    f"parameter {name!r}: value {item!r} is outside the allowed range "
                    f"[{span.from_value}, {span.to_value}]"
                )
                raise ParameterError(message)
        is_int = isinstance(item, int) and not isinstance(item, bool)
        for ispan in descriptor.integer_range if is_int else []:
            inside = ispan.from_value <= item <= ispan.to_value
            on_step = ispan.step <= 0 or (item - ispan.from_value) % ispan.step == 0
            if not (inside and on_step):
                message = (
                    f"parameter {name!r}: value {item!r} is outside the allowed range "
                    f"[{ispan.from_value}, {ispan.to_value}] step {ispan.step}"
                )
                raise ParameterError(message)
    return list(value) if isinstance(value, tuple) else value


def _flatten(prefix: str, values: dict[str, Any], out: dict[str, Any]) -> None:
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            _flatten(f"{name}.", value, out)
        else:
            out[name] = value


def _collect(path: str, tree: Any, out: list[tuple[str, dict[str, Any]]], source: Path) -> None:
    if not isinstance(tree, dict):
        message = f"{source}: expected a mapping under {path or 'the top level'!r}"
        raise ConfigError(message)
    for key, value in tree.items():
        if key == "ros__parameters":
            if not isinstance(value, dict):
                message = f"{source}: 'ros__parameters' of {path!r} must be a mapping"
                raise ConfigError(message)
            flat: dict[str, Any] = {}
            _flatten("", value, flat)
            out.append((path, flat))
        else:
            joined = f"{path}/{key}" if path else str(key)
            _collect(joined, value, out, source)


def load_parameter_file(path: str | Path) -> list[tuple[str, dict[str, Any]]]:
    """Read a ROS 2 parameter YAML file.

    Returns
    -------
    list of (node key, parameters)
        Node keys as written (``/**``, ``plant_sim``, ``/tube/plant_sim``), in file order,
        with flat dotted parameter names.

    Raises
    ------
    ConfigError
        The file is missing, is not YAML, or has no ``ros__parameters`` section.
    """
    source = Path(path)
    try:
        tree = _load_yaml(source.read_text(encoding="utf-8"))
    except OSError as exc:
        message = f"cannot read parameter file {source}: {exc.strerror}"
        raise ConfigError(message) from exc
    except yaml.YAMLError as exc:
        message = f"parameter file {source} is not valid YAML: {exc}"
        raise ConfigError(message) from exc
    out: list[tuple[str, dict[str, Any]]] = []
    _collect("", tree, out, source)
    if not out:
        message = f"parameter file {source} has no 'ros__parameters' section"
        raise ConfigError(message)
    return out


def _key_pattern(key: str) -> re.Pattern[str]:
    text = key if key.startswith("/") else f"/{key}"
    parts = []
    for token in text.strip("/").split("/"):
        if token == "**":
            parts.append("(?:/[^/]+)*")
        elif token == "*":
            parts.append("/[^/]+")
        else:
            parts.append("/" + re.escape(token))
    return re.compile("".join(parts) + "$")


def parameters_for_node(
    entries: list[tuple[str, dict[str, Any]]], fully_qualified_name: str
) -> dict[str, Any]:
    """Merge the entries whose node key matches ``fully_qualified_name`` (later ones win)."""
    merged: dict[str, Any] = {}
    for key, values in entries:
        if _key_pattern(key).match(fully_qualified_name):
            merged.update(values)
    return merged


@dataclass
class RosArguments:
    """What a ``--ros-args`` section says."""

    parameter_files: list[Path] = field(default_factory=list)
    overrides: dict[str, Any] = field(default_factory=dict)
    namespace: str | None = None
    node_name: str | None = None
    remaps: dict[str, str] = field(default_factory=dict)

    def parameters(self, fully_qualified_name: str) -> dict[str, Any]:
        """Parameter values for a node: files in order, then ``-p`` overrides."""
        values: dict[str, Any] = {}
        for path in self.parameter_files:
            values.update(parameters_for_node(load_parameter_file(path), fully_qualified_name))
        values.update(self.overrides)
        return values


def parse_ros_arguments(args: list[str] | None) -> tuple[RosArguments, list[str]]:
    """Split a command line into its ``--ros-args`` part and the rest.

    Raises
    ------
    ConfigError
        An option lacks its value, or a ``-p``/``-r`` rule has no ``:=``.
    """
    parsed = RosArguments()
    rest: list[str] = []
    inside = False
    items = list(args or [])
    index = 0
    while index < len(items):
        item = items[index]
        index += 1
        if item == "--ros-args":
            inside = True
            continue
        if item == "--":
            inside = False
            continue
        if not inside:
            rest.append(item)
            continue
        if item in ("--params-file", "-p", "--param", "-r", "--remap"):
            if index >= len(items):
                message = f"--ros-args option {item} needs a value"
                raise ConfigError(message)
            value = items[index]
            index += 1
            if item == "--params-file":
                parsed.parameter_files.append(Path(value))
                continue
            if ":=" not in value:
                message = f"--ros-args rule {value!r} after {item} must read name:=value"
                raise ConfigError(message)
            name, text = value.split(":=", 1)
            if item in ("-p", "--param"):
                parsed.overrides[name] = _load_yaml(text) if text else ""
            elif name == "__ns":
                parsed.namespace = text
            elif name in ("__node", "__name"):
                parsed.node_name = text
            else:
                parsed.remaps[name] = text
        else:
            message = f"unsupported --ros-args option {item!r}"
            raise ConfigError(message)
    return parsed, rest

"""ROS 2 parameters for the Cyclone DDS runtime: values, descriptors, files and arguments.

Parameter files are read by :mod:`tube_modal_ros.config`. Command lines follow ``--ros-args`` with
``--params-file FILE``, ``-p name:=value`` and ``-r __ns:=/ns`` / ``-r __node:=name``, and
rcl's logging and security arguments (``--log-level [logger:=]level``, ``--log-config-file``,
``--log-file-name``, ``--enable-``/``--disable-`` ``rosout``/``stdout``/``external-lib``
``-logs``, ``--enclave``/``-e``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import load_parameter_file, load_yaml, parameters_for_node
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
    try:
        kind = _kind(value)
    except ParameterError as exc:
        message = f"parameter {name!r}: {exc} (a list must hold values of one type)"
        raise ParameterError(message) from exc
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


@dataclass
class RosArguments:
    """What a ``--ros-args`` section says."""

    parameter_files: list[Path] = field(default_factory=list)
    overrides: dict[str, Any] = field(default_factory=dict)
    namespace: str | None = None
    node_name: str | None = None
    remaps: list[tuple[str | None, str, str]] = field(default_factory=list)
    node_renames: list[tuple[str, str, str]] = field(default_factory=list)
    # rcl's logging and security arguments
    log_levels: dict[str, str] = field(default_factory=dict)  # logger ("" for all) -> level
    log_config_file: Path | None = None
    log_file_name: str | None = None
    rosout_logs: bool = True
    stdout_logs: bool = True
    external_lib_logs: bool = True
    enclave: str | None = None

    def log_level(self, logger: str) -> str | None:
        """The level ``--log-level`` sets for ``logger`` (its own rule, else the default)."""
        return self.log_levels.get(logger, self.log_levels.get(""))

    def node_identity(self, name: str, namespace: str | None) -> tuple[str, str | None]:
        """Name and namespace of node ``name`` after ``__node`` / ``__ns`` rules (rcl order:
        node-specific rules first, then the global ones)."""
        new_name, new_namespace = self.node_name, self.namespace
        for target, key, value in self.node_renames:
            if target == name:
                if key == "__node":
                    new_name = value
                else:
                    new_namespace = value
        return (new_name or name), (new_namespace if new_namespace is not None else namespace)

    def remap_rules(self, node_name: str) -> list[tuple[str, str]]:
        """``(from, to)`` topic and service rules that apply to ``node_name``, in order."""
        return [(a, b) for target, a, b in self.remaps if target is None or target == node_name]

    def parameters(self, fully_qualified_name: str) -> dict[str, Any]:
        """Parameter values for a node: files in order, then ``-p`` overrides."""
        values: dict[str, Any] = {}
        for path in self.parameter_files:
            values.update(parameters_for_node(load_parameter_file(path), fully_qualified_name))
        values.update(self.overrides)
        return values


LOG_LEVELS = ("debug", "info", "warn", "error", "fatal", "unset")
_SWITCHES = {
    f"--{sense}-{what}-logs": (f"{what.replace('-', '_')}_logs", sense == "enable")
    for sense in ("enable", "disable")
    for what in ("rosout", "stdout", "external-lib")
}


def _logging_argument(parsed: RosArguments, option: str, value: str) -> None:
    """One of rcl's ``--log-level``, ``--log-config-file``, ``--log-file-name``,
    ``--enclave`` (``-e``) with its value."""
    if option == "--log-level":
        logger, _, level = value.rpartition(":=")
        if level.lower() not in LOG_LEVELS:
            message = (
                f"--log-level {value!r}: the level must be one of {', '.join(LOG_LEVELS)} "
                "(or logger:=level)"
            )
            raise ConfigError(message)
        parsed.log_levels[logger] = level.lower()
    elif option == "--log-config-file":
        parsed.log_config_file = Path(value)
    elif option == "--log-file-name":
        parsed.log_file_name = value
    else:
        parsed.enclave = value


def _rule(parsed: RosArguments, option: str, value: str) -> None:
    """``--params-file FILE``, ``-p name:=value`` or ``-r [node:]from:=to``."""
    if option == "--params-file":
        parsed.parameter_files.append(Path(value))
        return
    if ":=" not in value:
        message = f"--ros-args rule {value!r} after {option} must read name:=value"
        raise ConfigError(message)
    name, text = value.split(":=", 1)
    if option in ("-p", "--param"):
        parsed.overrides[name] = load_yaml(text) if text else ""
        return
    # rcl: an optional ``node:`` prefix limits a rule to one node.
    target, _, name = name.rpartition(":")
    key = "__node" if name == "__name" else name
    if key in ("__ns", "__node"):
        if target:
            parsed.node_renames.append((target, key, text))
        elif key == "__ns":
            parsed.namespace = text
        else:
            parsed.node_name = text
    else:
        parsed.remaps.append((target or None, name, text))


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
        if item in _SWITCHES:
            setattr(parsed, _SWITCHES[item][0], _SWITCHES[item][1])
            continue
        if item in ("--log-level", "--log-config-file", "--log-file-name", "--enclave", "-e"):
            if index >= len(items):
                message = f"--ros-args option {item} needs a value"
                raise ConfigError(message)
            _logging_argument(parsed, item, items[index])
            index += 1
            continue
        if item in ("--params-file", "-p", "--param", "-r", "--remap"):
            if index >= len(items):
                message = f"--ros-args option {item} needs a value"
                raise ConfigError(message)
            _rule(parsed, item, items[index])
            index += 1
        else:
            message = f"unsupported --ros-args option {item!r}"
            raise ConfigError(message)
    return parsed, rest

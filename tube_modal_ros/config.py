"""Configuration files: ROS 2 parameter YAML, read without any middleware.

Parameter files have the ROS 2 layout (``node_name: ros__parameters: {...}``) with node keys
that are fully qualified names, relative names (taken from the root namespace, as rcl does),
or wildcards (``/**`` any node, ``*`` one name token). Nested dictionaries under
``ros__parameters`` give dotted names. Both the runtimes (node parameters) and the physics
(scanner description) read them through this module, so a file means the same everywhere.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

__all__ = [
    "PACKAGE",
    "default_config",
    "load_parameter_file",
    "load_yaml",
    "parameters_for_node",
    "share_dir",
]

PACKAGE = "tube_modal_ros"


def share_dir() -> Path:
    """Folder holding ``msg/``, ``srv/`` and ``config/`` of the installed package.

    A wheel carries them in ``tube_modal_ros/share``; a source checkout (editable install,
    tests) has them at the repository root; a ROS 2 install in ``share/tube_modal_ros``.
    """
    here = Path(__file__).resolve().parent
    candidates = [here / "share", here.parent]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)))
    except Exception:  # not under ROS 2, or the package is not in the ament index
        pass
    for candidate in candidates:
        if (candidate / "msg").is_dir() and (candidate / "config").is_dir():
            return candidate
    message = f"no msg/ and config/ folders found in any of {[str(c) for c in candidates]}"
    raise ConfigError(message)


def unknown_key_message(key: str, known: Any, what: str = "parameter") -> str:
    """``unknown <what> 'key'; did you mean 'closest'?`` (or the known keys if none is close)."""
    names = sorted(known)
    close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
    hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(names)}"
    return f"unknown {what} {key!r}; {hint}"


def default_config(name: str = "pt130") -> Path:
    """Path of an embedded configuration, ``config/<name>.yaml``."""
    path = share_dir() / "config" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (share_dir() / "config").glob("*.yaml"))
        message = f"no embedded configuration {name!r}; known: {', '.join(known)}"
        raise ConfigError(message)
    return path


class _RosLoader(yaml.SafeLoader):
    """YAML loader that reads ``1e6`` and ``5.0e8`` as floats, as rcl's parser does."""


_RosLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml(text: str) -> Any:
    """Parse YAML text with the ROS 2 reading of untagged scalars."""
    return yaml.load(text, Loader=_RosLoader)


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
        tree = load_yaml(source.read_text(encoding="utf-8"))
    except OSError as exc:
        message = f"cannot read parameter file {source}: {exc.strerror}"
        raise ConfigError(message) from exc
    except UnicodeDecodeError as exc:
        message = f"parameter file {source} is not UTF-8 text (byte {exc.start}): not a YAML file"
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

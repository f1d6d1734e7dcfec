"""Interface definitions of tube_modal_ros, read from the ``msg/`` and ``srv/`` files.

The files are the single source of truth for every representation: rosidl generates the
classes from them under ROS 2, the Cyclone DDS runtime builds its classes from them at import
(:mod:`tube_modal_ros.runtime.interfaces`), and bags store their text. Parsing uses rosbags'
``get_types_from_msg``; the standard packages (``std_msgs``, ``builtin_interfaces``,
``diagnostic_msgs``, ``rcl_interfaces``) come from rosbags' ROS 2 Humble type store and
``type_description_interfaces`` from its Jazzy store; the parameter and type description
services are in ``standard_srv/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..config import PACKAGE, share_dir
from ..errors import InterfaceError

__all__ = [
    "PACKAGE",
    "InterfaceDefinitions",
    "load_definitions",
    "share_dir",
]


@dataclass(frozen=True)
class InterfaceDefinitions:
    """Parsed interfaces of the package, registered in a rosbags type store.

    Attributes
    ----------
    typestore
        rosbags type store (ROS 2 Humble) with the package's types added.
    messages
        Names of the package's messages, ``tube_modal_ros/msg/Name``.
    services
        Service name ``tube_modal_ros/srv/Name`` to the type names of its request and
        response bodies (``..._Request``, ``..._Response``).
    texts
        Definition text of each package type (messages, request and response bodies).
    standard_services
        The ``rcl_interfaces`` parameter services every node offers, as ``services``.
    """

    typestore: Typestore
    messages: tuple[str, ...]
    services: dict[str, tuple[str, str]]
    texts: dict[str, str]
    standard_services: dict[str, tuple[str, str]]

    def fields(self, typename: str) -> list[tuple[str, Any]]:
        """Field list of ``typename`` in rosbags' form ``[(name, (nodetype, detail))]``."""
        try:
            return list(self.typestore.fielddefs[typename][1])
        except KeyError:
            message = f"unknown interface type {typename!r}"
            raise InterfaceError(message) from None

    def constants(self, typename: str) -> list[tuple[str, str, Any]]:
        """Constants of ``typename`` as ``[(name, type, value)]``."""
        return list(self.typestore.fielddefs[typename][0])


def _parse(text: str, typename: str, path: Path) -> dict[str, Any]:
    try:
        # Relative names resolve against pkg/msg/, also inside a service body.
        parsed = get_types_from_msg(text, typename.replace("/srv/", "/msg/"))
    except Exception as exc:  # rosbags raises its own parser errors
        message = f"cannot parse {path}: {exc}"
        raise InterfaceError(message) from exc
    # rosbags files every name under pkg/msg/; service bodies belong under pkg/srv/.
    (value,) = parsed.values()
    return {typename: value}


STANDARD_SERVICES = Path(__file__).resolve().parent / "standard_srv"


def _services(
    root: Path, package: str, found: dict[str, Any], texts: dict[str, str]
) -> dict[str, tuple[str, str]]:
    services: dict[str, tuple[str, str]] = {}
    for path in sorted(root.glob("*.srv")):
        text = path.read_text(encoding="utf-8")
        parts = [part for part in text.split("\n") if part.strip() == "---"]
        if len(parts) != 1:
            message = f"{path} must contain exactly one '---' line, found {len(parts)}"
            raise InterfaceError(message)
        lines = text.split("\n")
        cut = next(i for i, line in enumerate(lines) if line.strip() == "---")
        request_text = "\n".join(lines[:cut]) + "\n"
        response_text = "\n".join(lines[cut + 1 :])
        request = f"{package}/srv/{path.stem}_Request"
        response = f"{package}/srv/{path.stem}_Response"
        found.update(_parse(request_text, request, path))
        found.update(_parse(response_text, response, path))
        texts[request] = request_text
        texts[response] = response_text
        services[f"{package}/srv/{path.stem}"] = (request, response)
    return services


def load_definitions(directory: Path | None = None) -> InterfaceDefinitions:
    """Parse every ``.msg`` and ``.srv`` file of the package.

    Parameters
    ----------
    directory
        Folder with ``msg/`` and ``srv/``; default :func:`share_dir`.

    Raises
    ------
    InterfaceError
        A file does not parse, or a service file lacks its ``---`` separator.
    """
    root = share_dir() if directory is None else directory
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    # type_description_interfaces (Iron and later) for ~/get_type_description.
    newer = get_typestore(Stores.ROS2_JAZZY).fielddefs
    found: dict[str, Any] = {
        name: definition
        for name, definition in newer.items()
        if name.startswith("type_description_interfaces/msg/")
    }
    texts: dict[str, str] = {}
    messages: list[str] = []
    for path in sorted((root / "msg").glob("*.msg")):
        name = f"{PACKAGE}/msg/{path.stem}"
        text = path.read_text(encoding="utf-8")
        found.update(_parse(text, name, path))
        texts[name] = text
        messages.append(name)
    services = _services(root / "srv", PACKAGE, found, texts)
    standard: dict[str, tuple[str, str]] = {}
    standard_texts: dict[str, str] = {}
    for folder in sorted(p for p in STANDARD_SERVICES.iterdir() if p.is_dir()):
        standard.update(_services(folder, folder.name, found, standard_texts))
    if not messages:
        message = f"no .msg files in {root / 'msg'}"
        raise InterfaceError(message)
    typestore.register(found)
    return InterfaceDefinitions(typestore, tuple(messages), services, texts, standard)

"""Interface definitions of tube_modal_ros, read from the ``msg/``, ``srv/`` and ``action/`` files.

The files are the single source of truth for every representation: rosidl generates the
classes from them under ROS 2, the Cyclone DDS runtime builds its classes from them at import
(:mod:`tube_modal_ros.runtime.interfaces`), and bags store their text. Parsing uses rosbags'
``get_types_from_msg``; the standard packages (``std_msgs``, ``builtin_interfaces``,
``diagnostic_msgs``, ``rcl_interfaces``) come from rosbags' ROS 2 Humble type store and
``type_description_interfaces`` from its Jazzy store; the parameter and type description
services are in ``standard_srv/``.

An action ``pkg/action/Name`` (goal, result and feedback separated by ``---``) brings the
types rosidl derives from it: ``Name_Goal``, ``Name_Result``, ``Name_Feedback``, the services
``Name_SendGoal`` (``goal_id``, ``goal`` -> ``accepted``, ``stamp``) and ``Name_GetResult``
(``goal_id`` -> ``status``, ``result``), and the message ``Name_FeedbackMessage``
(``goal_id``, ``feedback``), all under ``pkg/action/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Nodetype, Typestore

from ..config import PACKAGE, share_dir
from ..errors import InterfaceError

__all__ = [
    "PACKAGE",
    "ActionNames",
    "InterfaceDefinitions",
    "load_definitions",
    "share_dir",
]


@dataclass(frozen=True)
class ActionNames:
    """The types an action ``pkg/action/Name`` brings (see the module documentation)."""

    name: str
    goal: str
    result: str
    feedback: str
    feedback_message: str
    send_goal: str  # service
    get_result: str  # service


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
        The ``rcl_interfaces`` parameter services every node offers, and
        ``action_msgs/srv/CancelGoal``, as ``services``.
    actions
        Action name ``pkg/action/Name`` to the types it brings.
    action_services
        The actions' services (``..._SendGoal``, ``..._GetResult``), as ``services``.
    """

    typestore: Typestore
    messages: tuple[str, ...]
    services: dict[str, tuple[str, str]]
    texts: dict[str, str]
    standard_services: dict[str, tuple[str, str]]
    actions: dict[str, ActionNames] = field(default_factory=dict)
    action_services: dict[str, tuple[str, str]] = field(default_factory=dict)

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
        # Relative names resolve against pkg/msg/, also inside a service or action body.
        parsed = get_types_from_msg(
            text, typename.replace("/srv/", "/msg/").replace("/action/", "/msg/")
        )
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


_UUID = (Nodetype.NAME, "unique_identifier_msgs/msg/UUID")


def _actions(
    root: Path,
    package: str,
    found: dict[str, Any],
    texts: dict[str, str],
    services: dict[str, tuple[str, str]],
) -> dict[str, ActionNames]:
    actions: dict[str, ActionNames] = {}
    for path in sorted(root.glob("*.action")):
        lines = path.read_text(encoding="utf-8").split("\n")
        cuts = [i for i, line in enumerate(lines) if line.strip() == "---"]
        if len(cuts) != 2:
            message = f"{path} must contain exactly two '---' lines, found {len(cuts)}"
            raise InterfaceError(message)
        sections = (
            "\n".join(lines[: cuts[0]]) + "\n",
            "\n".join(lines[cuts[0] + 1 : cuts[1]]) + "\n",
            "\n".join(lines[cuts[1] + 1 :]),
        )
        base = f"{package}/action/{path.stem}"
        names = ActionNames(
            name=base,
            goal=f"{base}_Goal",
            result=f"{base}_Result",
            feedback=f"{base}_Feedback",
            feedback_message=f"{base}_FeedbackMessage",
            send_goal=f"{base}_SendGoal",
            get_result=f"{base}_GetResult",
        )
        for typename, text in zip(
            (names.goal, names.result, names.feedback), sections, strict=True
        ):
            found.update(_parse(text, typename, path))
            texts[typename] = text
        derived = {
            f"{names.send_goal}_Request": [
                ("goal_id", _UUID),
                ("goal", (Nodetype.NAME, names.goal)),
            ],
            f"{names.send_goal}_Response": [
                ("accepted", (Nodetype.BASE, ("bool", 0))),
                ("stamp", (Nodetype.NAME, "builtin_interfaces/msg/Time")),
            ],
            f"{names.get_result}_Request": [("goal_id", _UUID)],
            f"{names.get_result}_Response": [
                ("status", (Nodetype.BASE, ("int8", 0))),
                ("result", (Nodetype.NAME, names.result)),
            ],
            names.feedback_message: [
                ("goal_id", _UUID),
                ("feedback", (Nodetype.NAME, names.feedback)),
            ],
        }
        found.update({typename: ([], fields) for typename, fields in derived.items()})
        for service in (names.send_goal, names.get_result):
            services[service] = (f"{service}_Request", f"{service}_Response")
        actions[base] = names
    return actions


def load_definitions(
    directory: Path | None = None, package: str = PACKAGE
) -> InterfaceDefinitions:
    """Parse every ``.msg`` and ``.srv`` file of the package.

    Parameters
    ----------
    directory
        Folder with ``msg/``, ``srv/`` and ``action/``; default :func:`share_dir`.
    package
        The package whose interfaces these are.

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
        name = f"{package}/msg/{path.stem}"
        text = path.read_text(encoding="utf-8")
        found.update(_parse(text, name, path))
        texts[name] = text
        messages.append(name)
    services = _services(root / "srv", package, found, texts)
    action_services: dict[str, tuple[str, str]] = {}
    actions = _actions(root / "action", package, found, texts, action_services)
    standard: dict[str, tuple[str, str]] = {}
    standard_texts: dict[str, str] = {}
    for folder in sorted(p for p in STANDARD_SERVICES.iterdir() if p.is_dir()):
        standard.update(_services(folder, folder.name, found, standard_texts))
    if not messages and not actions:
        message = f"no .msg files in {root / 'msg'}"
        raise InterfaceError(message)
    typestore.register(found)
    return InterfaceDefinitions(
        typestore, tuple(messages), services, texts, standard, actions, action_services
    )

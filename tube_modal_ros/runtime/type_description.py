"""Type descriptions and RIHS01 type hashes of ROS interfaces (REP 2011), as rosidl makes them.

From Iron on, every ROS type has a hash that rosidl_generator_type_description computes from
its type description: the type's fields (name, field type id, capacity, string capacity,
nested type name) and those of every type it refers to, sorted by name, written as compact
JSON (``", "`` and ``": "`` separators, default values left out) and hashed with SHA-256.
A service ``pkg/srv/Name`` is described by three fields (``request_message``,
``response_message``, ``event_message``) and brings ``Name_Event``, which holds a
``service_msgs/msg/ServiceEventInfo`` and at most one request and one response.
rmw_cyclonedds_cpp puts ``typehash=RIHS01_<hex>;`` into the user data of every reader and
writer; ``~/get_type_description`` answers with the description.

Field lists come from the package's interface definitions (rosbags' parsed form), which hold
the package's messages and services and the standard types they use.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from rosbags.typesys.store import Nodetype

from ..errors import InterfaceError
from .definitions import InterfaceDefinitions

__all__ = ["RIHS01_PREFIX", "TypeDescriptions"]

RIHS01_PREFIX = "RIHS01_"

# type_description_interfaces/msg/FieldType; .msg ``char`` is uint8 and ``byte`` octet in IDL.
_BASE_IDS = {
    "int8": 2,
    "uint8": 3,
    "int16": 4,
    "uint16": 5,
    "int32": 6,
    "uint32": 7,
    "int64": 8,
    "uint64": 9,
    "float32": 10,
    "float64": 11,
    "char": 3,
    "bool": 15,
    "byte": 16,
    "string": 17,
    "wstring": 18,
}
_BOUNDED_STRING = {"string": 21, "wstring": 22}
_NESTED = 1
_ARRAY, _BOUNDED_SEQUENCE, _SEQUENCE = 48, 96, 144

# Types of other packages that the interface definitions do not carry (Iron and later).
_EXTRA_FIELDS: dict[str, list[tuple[str, Any]]] = {
    "service_msgs/msg/ServiceEventInfo": [
        ("event_type", (Nodetype.BASE, ("uint8", 0))),
        ("stamp", (Nodetype.NAME, "builtin_interfaces/msg/Time")),
        ("client_gid", (Nodetype.ARRAY, ((Nodetype.BASE, ("char", 0)), 16))),
        ("sequence_number", (Nodetype.BASE, ("int64", 0))),
    ],
    "rmw_dds_common/msg/Gid": [
        ("data", (Nodetype.ARRAY, ((Nodetype.BASE, ("char", 0)), 16))),
    ],
}


def _field_type(node: tuple[Any, Any]) -> dict[str, Any]:
    kind, detail = node
    offset = capacity = 0
    if kind == Nodetype.ARRAY:
        node, capacity = detail
        offset = _ARRAY
    elif kind == Nodetype.SEQUENCE:
        node, bound = detail
        offset, capacity = (_BOUNDED_SEQUENCE, bound) if bound else (_SEQUENCE, 0)
    kind, detail = node
    string_capacity = 0
    nested = ""
    if kind == Nodetype.BASE:
        name, bound = detail
        if name in _BOUNDED_STRING and bound:
            type_id, string_capacity = _BOUNDED_STRING[name], int(bound)
        elif name in _BASE_IDS:
            type_id = _BASE_IDS[name]
        else:
            message = f"no ROS field type id for base type {name!r}"
            raise InterfaceError(message)
    elif kind == Nodetype.NAME:
        type_id, nested = _NESTED, str(detail)
    else:
        message = f"unsupported nested field kind {kind!r}"
        raise InterfaceError(message)
    return {
        "type_id": type_id + offset,
        "capacity": int(capacity),
        "string_capacity": string_capacity,
        "nested_type_name": nested,
    }


class TypeDescriptions:
    """Descriptions and hashes of the types known to ``definitions``.

    Parameters
    ----------
    definitions
        The package's interface definitions (messages, services, standard types).
    """

    def __init__(self, definitions: InterfaceDefinitions) -> None:
        self.definitions = definitions
        self._services = {
            **definitions.services,
            **definitions.standard_services,
            **definitions.action_services,
        }
        # Descriptions and hashes by type name; the definitions are fixed, so is each entry.
        self._individual: dict[str, dict[str, Any]] = {}
        self._hashes: dict[str, str] = {}

    def _fields(self, typename: str) -> list[tuple[str, Any]]:
        if typename in _EXTRA_FIELDS:
            return _EXTRA_FIELDS[typename]
        action = self.definitions.actions.get(typename)
        if action is not None:  # as rosidl describes an action: its parts
            return [
                ("goal", (Nodetype.NAME, action.goal)),
                ("result", (Nodetype.NAME, action.result)),
                ("feedback", (Nodetype.NAME, action.feedback)),
                ("send_goal_service", (Nodetype.NAME, action.send_goal)),
                ("get_result_service", (Nodetype.NAME, action.get_result)),
                ("feedback_message", (Nodetype.NAME, action.feedback_message)),
            ]
        if typename in self._services:
            request, response = self._services[typename]
            return [
                ("request_message", (Nodetype.NAME, request)),
                ("response_message", (Nodetype.NAME, response)),
                ("event_message", (Nodetype.NAME, typename + "_Event")),
            ]
        if typename.endswith("_Event") and typename[: -len("_Event")] in self._services:
            request, response = self._services[typename[: -len("_Event")]]
            return [
                ("info", (Nodetype.NAME, "service_msgs/msg/ServiceEventInfo")),
                ("request", (Nodetype.SEQUENCE, ((Nodetype.NAME, request), 1))),
                ("response", (Nodetype.SEQUENCE, ((Nodetype.NAME, response), 1))),
            ]
        fields = self.definitions.fields(typename)
        # rosidl gives a message without fields one uint8 member of this name.
        return fields or [("structure_needs_at_least_one_member", (Nodetype.BASE, ("uint8", 0)))]

    def individual(self, typename: str) -> dict[str, Any]:
        """``IndividualTypeDescription`` of ``typename`` as a dict (with default values)."""
        if typename not in self._individual:
            self._individual[typename] = {
                "type_name": typename,
                "fields": [
                    {"name": name, "type": _field_type(node), "default_value": ""}
                    for name, node in self._fields(typename)
                ],
            }
        return self._individual[typename]

    def full(self, typename: str) -> dict[str, Any]:
        """``TypeDescription`` of ``typename``: its description and all it refers to."""
        top = self.individual(typename)
        seen: set[str] = set()
        queue = [f["type"]["nested_type_name"] for f in top["fields"]]
        while queue:
            name = queue.pop()
            if not name or name in seen:
                continue
            seen.add(name)
            queue.extend(f["type"]["nested_type_name"] for f in self.individual(name)["fields"])
        return {
            "type_description": top,
            "referenced_type_descriptions": [self.individual(name) for name in sorted(seen)],
        }

    def type_hash(self, typename: str) -> str:
        """``RIHS01_<sha256 hex>`` of ``typename``, as rosidl_generator_type_description."""
        if typename in self._hashes:
            return self._hashes[typename]
        full = self.full(typename)
        hashable = {
            "type_description": _without_defaults(full["type_description"]),
            "referenced_type_descriptions": [
                _without_defaults(d) for d in full["referenced_type_descriptions"]
            ],
        }
        text = json.dumps(hashable, ensure_ascii=True, separators=(", ", ": "), sort_keys=False)
        self._hashes[typename] = RIHS01_PREFIX + hashlib.sha256(text.encode("utf-8")).hexdigest()
        return self._hashes[typename]


def _without_defaults(description: dict[str, Any]) -> dict[str, Any]:
    return {
        "type_name": description["type_name"],
        "fields": [{"name": f["name"], "type": f["type"]} for f in description["fields"]],
    }

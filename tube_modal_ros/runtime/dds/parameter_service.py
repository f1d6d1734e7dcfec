"""The ``rcl_interfaces`` parameter services and ``/parameter_events`` of a DDS-runtime node.

Every node offers ``~/list_parameters``, ``~/get_parameters``, ``~/set_parameters``,
``~/set_parameters_atomically``, ``~/describe_parameters`` and ``~/get_parameter_types``
with the request and reply semantics of rclpy's ``ParameterService`` (an unknown name in a
get or describe request gives an empty answer; set goes through the node's checks and its
on-set callbacks), so that ``ros2 param list/get/set/describe/dump`` work against it. Each
declaration and each accepted change is published on ``/parameter_events``.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from ...errors import ParameterError
from ..parameters import Parameter, ParameterDescriptor, SetParametersResult
from .qos import HistoryPolicy, QoSProfile

__all__ = ["ParameterService", "ParameterType", "from_parameter_value", "to_parameter_value"]

SEPARATOR = "."

qos_profile_parameters = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000)
qos_profile_parameter_events = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000)


class ParameterType:
    """``rcl_interfaces/msg/ParameterType`` constants."""

    NOT_SET = 0
    BOOL = 1
    INTEGER = 2
    DOUBLE = 3
    STRING = 4
    BYTE_ARRAY = 5
    BOOL_ARRAY = 6
    INTEGER_ARRAY = 7
    DOUBLE_ARRAY = 8
    STRING_ARRAY = 9


_ARRAY_TYPES = {
    ParameterType.BYTE_ARRAY,
    ParameterType.BOOL_ARRAY,
    ParameterType.INTEGER_ARRAY,
    ParameterType.DOUBLE_ARRAY,
    ParameterType.STRING_ARRAY,
}


def parameter_type(value: Any, declared: int = 0) -> int:
    """The ``ParameterType`` of a Python value."""
    if value is None:
        return ParameterType.NOT_SET
    if isinstance(value, bool):
        return ParameterType.BOOL
    if isinstance(value, int):
        return ParameterType.INTEGER
    if isinstance(value, float):
        return ParameterType.DOUBLE
    if isinstance(value, str):
        return ParameterType.STRING
    if isinstance(value, (bytes, bytearray)):
        return ParameterType.BYTE_ARRAY
    items = list(value)
    if not items and declared in _ARRAY_TYPES:
        return declared  # an empty list has the type it was declared with
    if items and all(isinstance(v, bool) for v in items):
        return ParameterType.BOOL_ARRAY
    if items and all(isinstance(v, int) and not isinstance(v, bool) for v in items):
        return ParameterType.INTEGER_ARRAY
    if items and all(isinstance(v, str) for v in items):
        return ParameterType.STRING_ARRAY
    return ParameterType.DOUBLE_ARRAY


def to_parameter_value(value: Any, value_type: type, declared: int = 0) -> Any:
    """``rcl_interfaces/msg/ParameterValue`` of a Python value (``declared``: the type an
    empty list was declared with)."""
    kind = parameter_type(value, declared)
    out = value_type(type=kind)
    if kind == ParameterType.BOOL:
        out.bool_value = value
    elif kind == ParameterType.INTEGER:
        out.integer_value = value
    elif kind == ParameterType.DOUBLE:
        out.double_value = value
    elif kind == ParameterType.STRING:
        out.string_value = value
    elif kind == ParameterType.BYTE_ARRAY:
        out.byte_array_value = list(value)
    elif kind == ParameterType.BOOL_ARRAY:
        out.bool_array_value = list(value)
    elif kind == ParameterType.INTEGER_ARRAY:
        out.integer_array_value = list(value)
    elif kind == ParameterType.STRING_ARRAY:
        out.string_array_value = list(value)
    elif kind == ParameterType.DOUBLE_ARRAY:
        out.double_array_value = [float(v) for v in value]
    return out


def from_parameter_value(message: Any) -> Any:
    """The Python value of a ``ParameterValue`` message.

    Raises
    ------
    ParameterError
        The type field is not one of ``ParameterType``.
    """
    kind = int(message.type)
    if kind == ParameterType.NOT_SET:
        return None
    if kind == ParameterType.BOOL:
        return bool(message.bool_value)
    if kind == ParameterType.INTEGER:
        return int(message.integer_value)
    if kind == ParameterType.DOUBLE:
        return float(message.double_value)
    if kind == ParameterType.STRING:
        return str(message.string_value)
    if kind == ParameterType.BYTE_ARRAY:
        return bytes(message.byte_array_value)
    if kind == ParameterType.BOOL_ARRAY:
        return [bool(v) for v in message.bool_array_value]
    if kind == ParameterType.INTEGER_ARRAY:
        return [int(v) for v in message.integer_array_value]
    if kind == ParameterType.DOUBLE_ARRAY:
        return np.asarray(message.double_array_value, dtype=float).tolist()
    if kind == ParameterType.STRING_ARRAY:
        return [str(v) for v in message.string_array_value]
    text = f"parameter value type {kind} is not one of 0 to 9 (rcl_interfaces/msg/ParameterType)"
    raise ParameterError(text)


class ParameterService:
    """The six parameter services of ``node`` and its ``/parameter_events`` publisher."""

    def __init__(self, node: Any) -> None:
        from ..interfaces import dds_interfaces

        self._node = weakref.ref(node)
        types = dds_interfaces
        self.value_type = types.message("rcl_interfaces/msg/ParameterValue")
        self.parameter_type = types.message("rcl_interfaces/msg/Parameter")
        self.descriptor_type = types.message("rcl_interfaces/msg/ParameterDescriptor")
        self.range_type = types.message("rcl_interfaces/msg/FloatingPointRange")
        self.integer_range_type = types.message("rcl_interfaces/msg/IntegerRange")
        self.result_type = types.message("rcl_interfaces/msg/SetParametersResult")
        self.event_type = types.message("rcl_interfaces/msg/ParameterEvent")
        name = node.get_name()
        services = {
            "describe_parameters": self._describe,
            "get_parameters": self._get,
            "get_parameter_types": self._types,
            "list_parameters": self._list,
            "set_parameters": self._set,
            "set_parameters_atomically": self._set_atomically,
        }
        group = node.parameter_callback_group
        for suffix, callback in services.items():
            srv_type = types.service(
                "rcl_interfaces/srv/" + "".join(p.title() for p in suffix.split("_"))
            )
            node.create_service(
                srv_type,
                f"{name}/{suffix}",
                callback,
                qos_profile=qos_profile_parameters,
                callback_group=group,
            )
        self.events = node.create_publisher(
            self.event_type, "/parameter_events", qos_profile_parameter_events
        )

    def node(self) -> Any:
        node = self._node()
        if node is None:
            message = "the node of this parameter service is gone"
            raise ReferenceError(message)
        return node

    # messages ---------------------------------------------------------------------------
    def _declared(self, name: str) -> int:
        node = self.node()
        return int(node.describe_parameter(name).type) if node.has_parameter(name) else 0

    def parameter_msg(self, name: str, value: Any) -> Any:
        return self.parameter_type(
            name=name, value=to_parameter_value(value, self.value_type, self._declared(name))
        )

    def descriptor_msg(self, name: str, descriptor: ParameterDescriptor, value: Any) -> Any:
        return self.descriptor_type(
            name=name,
            type=parameter_type(value, int(descriptor.type)),
            description=descriptor.description,
            additional_constraints=descriptor.additional_constraints,
            read_only=descriptor.read_only,
            dynamic_typing=descriptor.dynamic_typing,
            floating_point_range=[
                self.range_type(from_value=r.from_value, to_value=r.to_value, step=r.step)
                for r in descriptor.floating_point_range
            ],
            integer_range=[
                self.integer_range_type(from_value=r.from_value, to_value=r.to_value, step=r.step)
                for r in descriptor.integer_range
            ],
        )

    def publish_event(self, new: list[Parameter], changed: list[Parameter]) -> None:
        """Announce declared (``new``) and changed parameters on ``/parameter_events``."""
        node = self.node()
        event = self.event_type(
            stamp=node.get_clock().now().to_msg(),
            node=node.get_fully_qualified_name(),
            new_parameters=[self.parameter_msg(p.name, p.value) for p in new],
            changed_parameters=[self.parameter_msg(p.name, p.value) for p in changed],
        )
        self.events.publish(event)

    # callbacks --------------------------------------------------------------------------
    def _per_name(self, names: list[str], value: Any) -> list[Any]:
        """``value(node, name)`` for each name; none at all if one is not declared (rclpy)."""
        node = self.node()
        if not all(node.has_parameter(name) for name in names):
            return []
        return [value(node, name) for name in names]

    def _describe(self, request: Any, response: Any) -> Any:
        response.descriptors = self._per_name(
            request.names,
            lambda node, name: self.descriptor_msg(
                name, node.describe_parameter(name), node.get_parameter(name).value
            ),
        )
        return response

    def _get(self, request: Any, response: Any) -> Any:
        response.values = self._per_name(
            request.names,
            lambda node, name: to_parameter_value(
                node.get_parameter(name).value, self.value_type, self._declared(name)
            ),
        )
        return response

    def _types(self, request: Any, response: Any) -> Any:
        response.types = self._per_name(
            request.names,
            lambda node, name: parameter_type(
                node.get_parameter(name).value, self._declared(name)
            ),
        )
        return response

    def _list(self, request: Any, response: Any) -> Any:
        node = self.node()
        names: list[str] = []
        prefixes: list[str] = []
        with_prefix: list[str] = []
        for name in node.parameter_names():
            if SEPARATOR in name:
                with_prefix.append(name)
            elif request.prefixes:
                names.extend(name for prefix in request.prefixes if name.startswith(prefix))
            else:
                names.append(name)
        if request.depth != 1:
            if request.depth != request.DEPTH_RECURSIVE:
                with_prefix = [n for n in with_prefix if n.count(SEPARATOR) < request.depth]
            for name in with_prefix:
                full_prefix = SEPARATOR.join(name.split(SEPARATOR)[:-1])
                if request.prefixes:
                    for prefix in request.prefixes:
                        if name.startswith(prefix + SEPARATOR):
                            names.append(name)
                            for item in (full_prefix, prefix):
                                if item not in prefixes:
                                    prefixes.append(item)
                else:
                    if full_prefix not in prefixes:
                        prefixes.append(full_prefix)
                    names.append(name)
        response.result.names = names
        response.result.prefixes = prefixes
        return response

    def _result(self, result: SetParametersResult) -> Any:
        return self.result_type(successful=bool(result.successful), reason=result.reason)

    def _decoded(self, request: Any) -> list[Parameter]:
        return [Parameter(p.name, from_parameter_value(p.value)) for p in request.parameters]

    def _set(self, request: Any, response: Any) -> Any:
        node = self.node()
        results = []
        for item in request.parameters:
            try:
                parameter = Parameter(item.name, from_parameter_value(item.value))
            except ParameterError as exc:
                results.append(self._result(SetParametersResult(False, str(exc))))
                continue
            results.append(self._result(node.set_parameters_atomically([parameter])))
        response.results = results
        return response

    def _set_atomically(self, request: Any, response: Any) -> Any:
        node = self.node()
        try:
            parameters = self._decoded(request)
        except ParameterError as exc:
            response.result = self._result(SetParametersResult(False, str(exc)))
            return response
        response.result = self._result(node.set_parameters_atomically(parameters))
        return response

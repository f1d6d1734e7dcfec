"""``~/get_type_description`` of a DDS-runtime node (Iron and later), as rcl answers it.

The request names a type and its RIHS01 hash; a type that one of the node's endpoints uses
is answered with its full ``TypeDescription`` (and, if asked, the ``.msg``/``.srv`` text of
the package's own types as ``TypeSource``), anything else with ``successful: false`` and the
reason rcl gives. The node also declares the read-only ``start_type_description_service``
parameter that Jazzy's nodes have.
"""

from __future__ import annotations

import re
import weakref
from typing import Any

from ..parameters import ParameterDescriptor

__all__ = ["TypeDescriptionService"]

_RIHS01 = re.compile(r"RIHS01_[0-9a-f]{64}")
PARAMETER = "start_type_description_service"


class TypeDescriptionService:
    """The service of one node; ``types`` are the type names its endpoints use."""

    def __init__(self, node: Any) -> None:
        from ..interfaces import dds_interfaces, definitions, type_descriptions

        self._node = weakref.ref(node)
        self.descriptions = type_descriptions
        self.texts = definitions.texts
        self.types: set[str] = set()
        interfaces = dds_interfaces
        self.description_type = interfaces.message(
            "type_description_interfaces/msg/TypeDescription"
        )
        self.individual_type = interfaces.message(
            "type_description_interfaces/msg/IndividualTypeDescription"
        )
        self.field_type = interfaces.message("type_description_interfaces/msg/Field")
        self.field_type_type = interfaces.message("type_description_interfaces/msg/FieldType")
        self.source_type = interfaces.message("type_description_interfaces/msg/TypeSource")
        node.declare_parameter(
            PARAMETER,
            True,
            ParameterDescriptor(
                description="If enabled, start the ~/get_type_description service.",
                read_only=True,
            ),
        )
        node.create_service(
            interfaces.service("type_description_interfaces/srv/GetTypeDescription"),
            f"{node.get_name()}/get_type_description",
            self._handle,
        )

    def _individual(self, description: dict[str, Any]) -> Any:
        return self.individual_type(
            type_name=description["type_name"],
            fields=[
                self.field_type(
                    name=f["name"],
                    type=self.field_type_type(**f["type"]),
                    default_value=f["default_value"],
                )
                for f in description["fields"]
            ],
        )

    def _handle(self, request: Any, response: Any) -> Any:
        response.successful = False
        if not _RIHS01.fullmatch(request.type_hash):
            response.failure_reason = "Failed to parse type hash"
            return response
        found = [
            t for t in sorted(self.types) if self.descriptions.type_hash(t) == request.type_hash
        ]
        if not found:
            response.failure_reason = "Type not currently in use by this node"
            return response
        full = self.descriptions.full(found[0])
        response.type_description = self.description_type(
            type_description=self._individual(full["type_description"]),
            referenced_type_descriptions=[
                self._individual(d) for d in full["referenced_type_descriptions"]
            ],
        )
        if request.include_type_sources:
            names = [full["type_description"]["type_name"]] + [
                d["type_name"] for d in full["referenced_type_descriptions"]
            ]
            response.type_sources = [
                self.source_type(
                    type_name=name, encoding="msg", raw_file_contents=self.texts[name]
                )
                for name in names
                if name in self.texts
            ]
        response.successful = True
        return response

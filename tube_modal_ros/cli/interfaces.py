"""``tube-modal interfaces``: the package's messages and services with their DDS types."""

from __future__ import annotations

import argparse
import json

from .verb import VerbExtension


class InterfacesVerb(VerbExtension):
    """list messages and services"""

    name = "interfaces"
    help = "list messages and services"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--json", action="store_true", help="machine-readable output")

    def main(self, *, args: argparse.Namespace) -> int:
        return _interfaces(args)


def _interfaces(args: argparse.Namespace) -> int:
    from ..runtime.dds.type_support import dds_typename
    from ..runtime.definitions import load_definitions

    definitions = load_definitions()
    rows = [
        {"name": name, "kind": "msg", "dds_type": dds_typename(name)}
        for name in definitions.messages
    ]
    for name, (request, response) in definitions.services.items():
        rows.append(
            {
                "name": name,
                "kind": "srv",
                "dds_type": f"{dds_typename(request)} / {dds_typename(response)}",
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    width = max(len(row["name"]) for row in rows)
    for row in rows:
        print(f"{row['name']:<{width}}  {row['dds_type']}")
    return 0

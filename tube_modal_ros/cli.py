"""The ``tube-modal`` command: one subcommand per job.

``tube-modal interfaces`` lists the package's messages and services with their DDS names.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence

from .errors import TubeModalError

__all__ = ["main"]


def _interfaces(args: argparse.Namespace) -> int:
    from .runtime.dds_types import dds_typename
    from .runtime.definitions import load_definitions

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


def _parser() -> tuple[argparse.ArgumentParser, dict[str, Callable[[argparse.Namespace], int]]]:
    parser = argparse.ArgumentParser(
        prog="tube-modal",
        description="Model, simulate, identify and tune a sectioned piezoelectric tube scanner.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    handlers: dict[str, Callable[[argparse.Namespace], int]] = {}

    interfaces = commands.add_parser("interfaces", help="list messages and services")
    interfaces.add_argument("--json", action="store_true", help="machine-readable output")
    handlers["interfaces"] = _interfaces
    return parser, handlers


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``tube-modal``; returns the process exit code."""
    parser, handlers = _parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    try:
        return handlers[args.command](args)
    except TubeModalError as exc:
        print(f"tube-modal {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""``tube-modal record``: the suite's topics into a bag (the bag_recorder node)."""

from __future__ import annotations

import argparse

from .common import node_with
from .verb import VerbExtension


class RecordVerb(VerbExtension):
    """record the suite's topics (bag_recorder)"""

    name = "record"
    help = "record the suite's topics (bag_recorder)"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="bag folder to create (or parent of per-sweep bags)")
        parser.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
        parser.add_argument("--per-sweep", action="store_true", help="one bag per sweep")
        parser.add_argument("--topics", nargs="+", help="topics (default: the sweep topics)")
        parser.add_argument("--namespace", default="tube")
        parser.add_argument("--domain-id", type=int)

    def main(self, *, args: argparse.Namespace) -> int:
        return _record(args)


def _record(args: argparse.Namespace) -> int:
    parameters = {
        "bag.path": str(args.bag),
        "bag.storage": args.storage,
        "bag.per_sweep": "true" if args.per_sweep else "false",
    }
    if args.topics:
        parameters["bag.topics"] = f"[{','.join(args.topics)}]"
    return node_with("bag_recorder", args, parameters)

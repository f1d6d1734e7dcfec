"""``tube-modal reindex``: a bag whose recorder was killed made readable again."""

from __future__ import annotations

import argparse
import json

from .verb import VerbExtension


class ReindexVerb(VerbExtension):
    """make a bag whose recorder was killed readable again"""

    name = "reindex"
    help = "make a bag whose recorder was killed readable again"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="rosbag2 folder without metadata.yaml (mcap or sqlite3)")
        parser.add_argument("--json", action="store_true", help="machine-readable output")

    def main(self, *, args: argparse.Namespace) -> int:
        return _reindex(args)


def _reindex(args: argparse.Namespace) -> int:
    from ..messages.bag_reindex import reindex
    from ..runtime.interfaces import definitions

    report = reindex(args.bag, definitions)
    if args.json:
        print(
            json.dumps(
                {
                    "bag": str(report.path),
                    "storage": report.storage,
                    "messages": report.messages,
                    "topics": report.topics,
                    "dropped_bytes": report.dropped_bytes,
                    "original": str(report.original),
                }
            )
        )
    else:
        topics = ", ".join(f"{t} {n}" for t, n in sorted(report.topics.items()))
        print(
            f"{report.path}: {report.messages} messages recovered ({report.storage}; {topics}); "
            f"{report.dropped_bytes} bytes of a cut record dropped; original in {report.original}"
        )
    return 0

"""``tube-modal report``: the figures and summary of the tuning study."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .common import load_scanner
from .verb import VerbExtension


class ReportVerb(VerbExtension):
    """figures and summary of the tuning study"""

    name = "report"
    help = "figures and summary of the tuning study"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
        parser.add_argument("--out", default="report", help="output folder (default: report)")
        parser.add_argument("--json", action="store_true", help="machine-readable output")

    def main(self, *, args: argparse.Namespace) -> int:
        return _report(args)


def _report(args: argparse.Namespace) -> int:
    from ..report import write_report

    scanner, _, _ = load_scanner(args.params_file)
    result = write_report(scanner, Path(args.out))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"wrote {result['summary']} and {len(result['figures'])} figures")
    return 0

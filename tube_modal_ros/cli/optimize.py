"""``tube-modal optimize``: the section gains of one of the paper's cases."""

from __future__ import annotations

import argparse
import json

from .common import load_scanner
from .verb import VerbExtension


class OptimizeVerb(VerbExtension):
    """section gains for a paper case"""

    name = "optimize"
    help = "section gains for a paper case"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
        parser.add_argument("--case", type=int, choices=[1, 2, 3, 4], default=1)
        parser.add_argument("--method", choices=["fe", "ritz"], default="fe")
        parser.add_argument("--solver", help="qpsolvers back end (default: fastest exact)")
        parser.add_argument("--json", action="store_true", help="machine-readable output")

    def main(self, *, args: argparse.Namespace) -> int:
        return _optimize(args)


def _optimize(args: argparse.Namespace) -> int:
    from ..physics.models import modal_model
    from ..tuning.gains import PAPER_CASES, optimize_gains, suppression_summary

    scanner, _path, _ = load_scanner(args.params_file)
    model = modal_model(scanner, args.method, 30)
    result = optimize_gains(
        model.frequency_response, model.natural_frequency_hz, args.case, solver=args.solver
    )
    case = PAPER_CASES[args.case]
    report = {
        "scanner": scanner.name,
        "case": args.case,
        "description": case.description,
        "gains": result.section_gains.tolist(),
        "normalized_gains": result.normalized.tolist(),
        "residual": result.residual,
        "natural_frequency_hz": result.frequency_hz.tolist(),
        "peak_change_db": result.peak_change_db.tolist(),
        "solver": result.solver,
        "suppression": suppression_summary(case, result),
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{scanner.name}: {case.name} ({case.description}), solver {result.solver}")
    print("gains:      " + "  ".join(f"{g:8.4f}" for g in result.section_gains))
    print("normalised: " + "  ".join(f"{g:8.4f}" for g in result.normalized))
    print(f"residual:   {result.residual:.4e} (m/V)^2")
    for f, change in zip(result.frequency_hz, result.peak_change_db, strict=True):
        print(f"  {f / 1e3:9.3f} kHz  {change:+7.1f} dB against uniform drive")
    print(suppression_summary(case, result))
    return 0

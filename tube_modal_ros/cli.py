"""The ``tube-modal`` command: one subcommand per job.

``tube-modal model`` solves the scanner model and prints its modes and static gains;
``tube-modal interfaces`` lists the package's messages and services with their DDS names.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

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


def _load_scanner(params_file: str | None):  # type: ignore[no-untyped-def]
    import warnings

    from .config import default_config
    from .physics.scanner import Scanner, ThinShellWarning

    path = params_file or str(default_config("pt130"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ThinShellWarning)
        scanner = Scanner.from_file(path)
    notes = [str(w.message) for w in caught if issubclass(w.category, ThinShellWarning)]
    return scanner, path, notes


def _model(args: argparse.Namespace) -> int:
    import numpy as np

    from .physics.modal import modal_model

    scanner, path, notes = _load_scanner(args.params_file)
    model = modal_model(scanner, args.method, args.modes, elements=args.elements, terms=args.terms)
    static = model.static_gain()
    report = {
        "scanner": scanner.name,
        "params_file": path,
        "method": args.method,
        "load_mass_kg": scanner.load.mass_kg,
        "natural_frequency_hz": model.natural_frequency_hz.tolist(),
        "damping_ratio": model.damping_ratio.tolist(),
        "character": list(model.character),
        "modal_mass_kg": (
            model.modal_mass_kg if model.modal_mass_kg is not None else np.zeros(0)
        ).tolist(),
        "inputs": list(model.input_names),
        "static_gain_m_per_v": static.tolist(),
        "uniform_static_gain_m_per_v": float(static.sum()),
        "anti_resonance_hz": model.anti_resonances_hz().tolist(),
        "notes": notes,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(
        f"{scanner.name} ({path}), method {args.method}, load {scanner.load.mass_kg * 1e3:.3f} g"
    )
    for note in notes:
        print(f"note: {note}")
    print(f"{'mode':>4}  {'frequency':>12}  {'character':<9}  {'modal mass':>12}")
    masses = report["modal_mass_kg"]
    for k, (f, kind) in enumerate(
        zip(model.natural_frequency_hz, model.character, strict=True), start=1
    ):
        mass = f"{masses[k - 1] * 1e3:9.4f} g" if masses else ""
        print(f"{k:>4}  {f / 1e3:9.3f} kHz  {kind:<9}  {mass:>12}")
    print("static gain per section:")
    for name, gain in zip(model.input_names, static, strict=True):
        print(f"  {name:<12} {gain * 1e9:8.4f} nm/V")
    print(f"  {'all':<12} {static.sum() * 1e9:8.4f} nm/V")
    anti = report["anti_resonance_hz"][:3]
    print("anti-resonances, uniform drive: " + ", ".join(f"{a / 1e3:.3f} kHz" for a in anti))
    return 0


def _optimize(args: argparse.Namespace) -> int:
    from .physics.modal import modal_model
    from .tuning.gains import PAPER_CASES, optimize_gains

    scanner, _path, _ = _load_scanner(args.params_file)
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
    return 0


def _report(args: argparse.Namespace) -> int:
    from .report import write_report

    scanner, _, _ = _load_scanner(args.params_file)
    result = write_report(scanner, Path(args.out))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"wrote {result['summary']} and {len(result['figures'])} figures")
    return 0


def _parser() -> tuple[argparse.ArgumentParser, dict[str, Callable[[argparse.Namespace], int]]]:
    parser = argparse.ArgumentParser(
        prog="tube-modal",
        description="Model, simulate, identify and tune a sectioned piezoelectric tube scanner.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    handlers: dict[str, Callable[[argparse.Namespace], int]] = {}

    model = commands.add_parser("model", help="modes and static gains of the scanner model")
    model.add_argument("--params-file", help="ROS 2 parameter file (default: config/pt130.yaml)")
    model.add_argument("--method", choices=["fe", "ritz", "rod", "radial"], default="fe")
    model.add_argument("--modes", type=int, default=10, help="number of modes (default 10)")
    model.add_argument(
        "--elements", type=int, default=80, help="finite elements (fe, rod, radial)"
    )
    model.add_argument("--terms", type=int, default=24, help="beam functions per family (ritz)")
    model.add_argument("--json", action="store_true", help="machine-readable output")
    handlers["model"] = _model

    optimize = commands.add_parser("optimize", help="section gains for a paper case")
    optimize.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
    optimize.add_argument("--case", type=int, choices=[1, 2, 3, 4], default=1)
    optimize.add_argument("--method", choices=["fe", "ritz"], default="fe")
    optimize.add_argument("--solver", help="qpsolvers back end (default: fastest exact)")
    optimize.add_argument("--json", action="store_true", help="machine-readable output")
    handlers["optimize"] = _optimize

    report = commands.add_parser("report", help="figures and summary of the tuning study")
    report.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
    report.add_argument("--out", default="report", help="output folder (default: report)")
    report.add_argument("--json", action="store_true", help="machine-readable output")
    handlers["report"] = _report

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

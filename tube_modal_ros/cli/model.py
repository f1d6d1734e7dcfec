"""``tube-modal model``: the modes and static gains of the scanner model."""

from __future__ import annotations

import argparse
import json

from .common import load_scanner
from .verb import VerbExtension


class ModelVerb(VerbExtension):
    """modes and static gains of the scanner model"""

    name = "model"
    help = "modes and static gains of the scanner model"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--params-file", help="ROS 2 parameter file (default: config/pt130.yaml)"
        )
        parser.add_argument(
            "--method", choices=["fe", "ritz", "rod", "radial", "axisymmetric"], default="fe"
        )
        parser.add_argument("--modes", type=int, default=10, help="number of modes (default 10)")
        parser.add_argument(
            "--elements", type=int, default=80, help="finite elements (fe, rod, radial)"
        )
        parser.add_argument(
            "--terms", type=int, default=24, help="beam functions per family (ritz)"
        )
        parser.add_argument("--json", action="store_true", help="machine-readable output")

    def main(self, *, args: argparse.Namespace) -> int:
        return _model(args)


def _model(args: argparse.Namespace) -> int:
    import numpy as np

    from ..physics.models import modal_model

    scanner, path, notes = load_scanner(args.params_file)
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

"""``tube-modal sweep``: a sweep on a running suite, and the modes it shows."""

from __future__ import annotations

import argparse
import json

from .common import add_client_arguments, domain_of, show_progress
from .verb import VerbExtension


class SweepVerb(VerbExtension):
    """run a sweep on a running suite"""

    name = "sweep"
    help = "run a sweep on a running suite"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_client_arguments(parser)
        parser.add_argument(
            "--command",
            dest="drive_command",
            action="store_true",
            help="drive the common command, not each section",
        )

    def main(self, *, args: argparse.Namespace) -> int:
        return _sweep(args)


def _sweep(args: argparse.Namespace) -> int:
    from ..identification.fit import modal_fit
    from ..suite import SuiteClient

    client = SuiteClient(namespace=args.namespace, domain_id=domain_of(args))
    if not args.json:
        client.on_progress = show_progress
    try:
        sweep, response = client.sweep(
            per_section=not args.drive_command, duration_s=args.duration
        )
    finally:
        client.close()
    fit = modal_fit(response, 2)
    report = {
        "sweep_id": sweep,
        "inputs": list(response.inputs),
        "frequency_hz": response.frequency_hz.tolist(),
        "natural_frequency_hz": fit.natural_frequency_hz.tolist(),
        "damping_ratio": fit.damping_ratio.tolist(),
        "mean_coherence": float(response.coherence[response.excited].mean()),
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(
        f"sweep {sweep}: {len(response.frequency_hz)} lines, inputs {', '.join(response.inputs)}"
    )
    for k, (f, z) in enumerate(
        zip(fit.natural_frequency_hz, fit.damping_ratio, strict=True), start=1
    ):
        print(f"  mode {k}: {f / 1e3:9.3f} kHz, damping ratio {z:.5f}")
    return 0

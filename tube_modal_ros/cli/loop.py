"""``tube-modal loop``: the z loop designed from the measurement and measured on the bench."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from .loop_bench import add_loop_arguments, design_for, drive_of, load_bench
from .verb import VerbExtension


class LoopVerb(VerbExtension):
    """design the z loop from the measurement, measure it"""

    name = "loop"
    help = "design the z loop from the measurement, measure it"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_loop_arguments(parser)
        parser.add_argument("--sensor-bandwidth-hz", type=float, help="another sensor bandwidth")
        parser.add_argument("--delay-samples", type=int, default=1, help="computation delay")
        parser.add_argument(
            "--export",
            metavar="FILE",
            help="write the controller as second-order sections (YAML) for a real-time target",
        )
        parser.add_argument(
            "--bits",
            type=int,
            default=0,
            help="with --export: quantise to N-bit fixed-point coefficients (0: float64)",
        )

    def main(self, *, args: argparse.Namespace) -> int:
        return _loop(args)


def _loop(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..zloop.design import plant_variants
    from ..zloop.export import export_controller, write_export
    from ..zloop.loop import ZLoop
    from ..zloop.measure import measure_moved, step_response

    if args.bits and not args.export:
        message = f"--bits {args.bits} needs --export FILE"
        raise ConfigError(message)
    setup = load_bench(args.params_file, args.sensor_bandwidth_hz)
    drive = drive_of(args.drive)
    design = design_for(setup, drive, args.structure, args.delay_samples)
    gains = setup.drives[drive]
    exported = None
    if args.export:
        m_ = setup.measurement
        variants = plant_variants(m_.fit, gains, m_.band_hz, design.bounds.shift)
        exported = export_controller(design, variants, bits=args.bits)
        write_export(exported, args.export)
    measured = measure_moved(
        setup.bench,
        gains,
        design.controller,
        design.constraint.mode_hz,
        shift=design.bounds.shift,
        mode2_hz=setup.measurement.fit.modes[1].natural_frequency_hz,
    )
    sweep = measured.nominal
    setup.bench.reset()
    step = step_response(ZLoop(setup.bench, gains, design.controller))
    m = sweep.figures
    w = measured.worst
    if args.json:
        print(
            json.dumps(
                {
                    "scanner": setup.name,
                    "drive": drive,
                    "gains": [float(g) for g in gains],
                    "controller": design.controller.describe(),
                    "design": dataclasses.asdict(design.nominal),
                    "design_worst": dataclasses.asdict(design.worst),
                    "binding": dataclasses.asdict(design.constraint),
                    "search": design.search,
                    "measured": dataclasses.asdict(m),
                    "measured_uncertainty": sweep.uncertainty,
                    "measured_worst": dataclasses.asdict(w),
                    "measured_worst_uncertainty": measured.uncertainty,
                    "measured_worst_benches": [label for label, _ in measured.moved],
                    "step": dataclasses.asdict(step),
                    "export": (
                        {"file": args.export, "bits": args.bits, **exported.as_dict()["margins"]}
                        if exported
                        else None
                    ),
                },
                indent=2,
            )
        )
        return 0
    print(f"{setup.name}, {drive} drive, gains {np.round(gains, 3).tolist()}")
    for line in design.lines():
        print(line)
    print(
        f"measured: crossover {m.crossover_hz / 1e3:.2f} kHz, -3 dB {m.minus3_hz / 1e3:.2f} "
        f"kHz, -6 dB {m.minus6_hz / 1e3:.2f} kHz, peaking {m.peaking_db:.1f} dB; "
        f"{m.margins_text()}; loop gain at mode 2 {m.mode2_loop_gain_db:.1f} dB"
    )
    u = measured.uncertainty
    print(
        f"measured with the modes moved ({', '.join(label for label, _ in measured.moved)}), "
        f"worst: {w.margins_text()} (+- {u['gain_margin_db']:.2f} dB, "
        f"{u['phase_margin_deg']:.1f} deg, {u['modulus_margin']:.3f}), crossover "
        f"{w.crossover_hz / 1e3:.2f} kHz, peaking {w.peaking_db:.1f} dB"
    )
    if exported:
        what = f"{args.bits}-bit fixed point" if args.bits else "float64"
        print(
            f"exported to {args.export} ({what}, second-order sections at "
            f"{design.controller.sample_rate_hz:g} Hz): {exported.worst.margins_text()} "
            f"({exported.worst_variant})"
        )
    print(
        f"step of 20 nm: settles to {step.band:.0%} in {step.settling_s * 1e6:.0f} us, "
        f"overshoot {step.overshoot:.0%}"
    )
    return 0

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

    def main(self, *, args: argparse.Namespace) -> int:
        return _loop(args)


def _loop(args: argparse.Namespace) -> int:
    from ..zloop.loop import ZLoop
    from ..zloop.measure import closed_loop_sweep, step_response

    setup = load_bench(args.params_file, args.sensor_bandwidth_hz)
    drive = drive_of(args.drive)
    design = design_for(setup, drive, args.structure, args.delay_samples)
    gains = setup.drives[drive]
    setup.bench.reset()
    loop = ZLoop(setup.bench, gains, design.controller)
    loop.run(samples=50_000)
    sweep = closed_loop_sweep(loop, mode2_hz=setup.measurement.fit.modes[1].natural_frequency_hz)
    setup.bench.reset()
    step = step_response(ZLoop(setup.bench, gains, design.controller))
    m = sweep.figures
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
                    "measured": dataclasses.asdict(m),
                    "step": dataclasses.asdict(step),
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
    print(
        f"step of 20 nm: settles to {step.band:.0%} in {step.settling_s * 1e6:.0f} us, "
        f"overshoot {step.overshoot:.0%}"
    )
    return 0

"""``tube-modal scan``: a sample imaged through the z loop on the bench."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from .loop_bench import add_loop_arguments, design_for, drive_of, load_bench, static_gain
from .verb import VerbExtension


class ScanVerb(VerbExtension):
    """image a sample through the z loop"""

    name = "scan"
    help = "image a sample through the z loop"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_loop_arguments(parser)
        parser.add_argument(
            "--sample",
            default="grating",
            help="grating[:pitch_m=..,step_m=..], terraces[:..], or a .npy/.png/.gwy",
        )
        parser.add_argument("--pixels", type=int, default=256)
        parser.add_argument("--lines", type=int, default=256)
        parser.add_argument("--line-rate", type=float, default=10.0, help="lines per second")
        parser.add_argument("--setpoint-nm", type=float, default=10.0, help="deflection setpoint")
        parser.add_argument("--out", default="scan_out", help="folder for scan.png and scan.gwy")

    def main(self, *, args: argparse.Namespace) -> int:
        return _scan(args)


def _scan(args: argparse.Namespace) -> int:
    from ..zloop.loop import ZLoop
    from ..zloop.scan import ScanSettings, raster_scan, sample_from_spec, save_gwy, save_png

    sample = sample_from_spec(args.sample)
    settings = ScanSettings(
        pixels=args.pixels,
        lines=args.lines,
        line_rate_hz=args.line_rate,
        setpoint_m=args.setpoint_nm * 1e-9,
    )
    setup = load_bench(args.params_file)
    drive = drive_of(args.drive)
    design = design_for(setup, drive, args.structure)
    gains = setup.drives[drive]
    setup.bench.reset()
    loop = ZLoop(setup.bench, gains, design.controller, contact=True)
    if not args.json:
        print(f"{setup.name}, {drive} drive; {design.controller.describe()}")

    def line_done(line: Any) -> None:
        if not args.json:
            print(f"\rline {line.index + 1}/{settings.lines}", end="", flush=True)

    started = time.monotonic()
    result = raster_scan(loop, sample, settings, static_gain(setup, gains), on_line=line_done)
    if not args.json:
        print()
    out = Path(args.out)
    png = save_png(result, out / "scan.png")
    gwy = save_gwy(result, out / "scan.gwy")
    wall = time.monotonic() - started
    if args.json:
        print(
            json.dumps(
                {
                    "summary": result.summary(),
                    "png": str(png),
                    "gwy": str(gwy),
                    "tracking_rms_m": result.tracking_rms_m,
                    "tracking_max_m": result.tracking_max_m,
                    "height_error_rms_m": result.height_error_rms_m,
                    "step_height_m": result.step_height_m(),
                    "counters": result.counters,
                    "events": result.events,
                    "wall_s": wall,
                },
                indent=2,
            )
        )
        return 0
    print(result.summary())
    for event in result.events[:10]:
        print(event)
    step = result.step_height_m()
    if math.isfinite(step):
        print(
            f"step height in the image: {step * 1e9:.2f} nm "
            f"(sample: {sample.feature_m * 1e9:.3g} nm)"
        )
    print(f"wrote {png} and {gwy} ({wall:.1f} s)")
    return 0

"""``tube-modal analyze``: identification and tuning from a recorded bag."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..errors import TubeModalError
from .verb import VerbExtension


class AnalyzeVerb(VerbExtension):
    """identify and tune from a recorded bag"""

    name = "analyze"
    help = "identify and tune from a recorded bag"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="rosbag2 folder (mcap or sqlite3)")
        parser.add_argument("--sweep-id", type=int, help="sweep to analyse (default: the last)")
        parser.add_argument("--out", help="folder for the figure")
        parser.add_argument("--json", action="store_true", help="machine-readable output")
        parser.add_argument(
            "--stroke-span-v",
            type=float,
            default=160.0,
            help="amplifier span the usable stroke is given for, in V (160: -30..130 V)",
        )

    def main(self, *, args: argparse.Namespace) -> int:
        return _analyze(args)


def _analyze(args: argparse.Namespace) -> int:
    import numpy as np

    from ..errors import IdentificationError
    from ..identification.fit import modal_fit
    from ..identification.kinds import kind
    from ..messages.bags import sweep_from_bag
    from ..tuning.retune import gains_from_measurement, stroke_from_measurement

    sweep = sweep_from_bag(args.bag, args.sweep_id)
    estimate = kind(sweep.excitation.kind).estimate
    response = estimate(sweep.excitation, sweep.measured, sweep.inputs or None)
    try:
        fit = modal_fit(response, 2)
    except IdentificationError as exc:  # the lines and the distortion are still worth showing
        return _analysis_without_fit(args, sweep, response, exc)
    report: dict[str, object] = {
        "bag": str(args.bag),
        "sweep_id": sweep.sweep_id,
        "excitation": sweep.excitation.kind,
        "inputs": list(response.inputs),
        "lines": len(response.frequency_hz),
        "natural_frequency_hz": fit.natural_frequency_hz.tolist(),
        "damping_ratio": fit.damping_ratio.tolist(),
    }
    distortion = {
        "odd_distortion_db": response.odd_distortion_db,
        "even_distortion_db": response.even_distortion_db,
    }
    report.update({key: round(v, 2) for key, v in distortion.items() if v is not None})
    if sweep.live_response is not None:
        live = sweep.live_response.h
        both = np.isfinite(live) & np.isfinite(response.h)
        report["max_difference_to_live"] = float(
            np.abs(response.h[both] - live[both]).max() / np.abs(live[both]).max()
        )
    if len(response.inputs) > 1:
        gains = gains_from_measurement(response, (2,), positive=True)
        report["gains"] = gains.section_gains.tolist()
        report["normalized_gains"] = gains.normalized.tolist()
        report["peak_change_db"] = gains.peak_change_db.tolist()
        report["residual"] = gains.residual
        try:
            stroke = stroke_from_measurement(response, (2,), positive=True)
        except TubeModalError as exc:
            report["stroke_error"] = str(exc)
        else:
            span = float(args.stroke_span_v)
            report["stroke_gains"] = stroke.gains.tolist()
            report["static_before_nm_per_v"] = stroke.static_uniform_m_per_v * 1e9
            report["static_after_nm_per_v"] = stroke.static_m_per_v * 1e9
            report["stroke_before_um"] = stroke.static_uniform_m_per_v * span * 1e6
            report["stroke_after_um"] = stroke.static_m_per_v * span * 1e6
            report["tradeoff"] = [
                [margin, None if ratio is None else round(ratio, 4)]
                for margin, ratio in stroke.tradeoff
            ]
    if args.out:
        from ..plots import measured_bode

        report["figure"] = str(measured_bode(response, fit, Path(args.out) / "analysis.png"))
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    for key, value in report.items():
        print(f"{key}: {value}")
    return 0


def _analysis_without_fit(args: argparse.Namespace, sweep: Any, response: Any, error: Any) -> int:
    """What ``analyze`` can say of a sweep whose modes could not be fitted; exit status 1."""
    report: dict[str, object] = {
        "bag": str(args.bag),
        "sweep_id": sweep.sweep_id,
        "excitation": sweep.excitation.kind,
        "inputs": list(response.inputs),
        "lines": len(response.frequency_hz),
        "fit_error": str(error),
    }
    for key in ("odd_distortion_db", "even_distortion_db"):
        value = getattr(response, key)
        if value is not None:
            report[key] = round(value, 2)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for key, value in report.items():
            print(f"{key}: {value}")
    return 1

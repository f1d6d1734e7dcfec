"""``tube-modal retune``: retune a running suite; what a retune reply says, as lines."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from .common import add_client_arguments, domain_of, show_progress
from .verb import VerbExtension


class RetuneVerb(VerbExtension):
    """retune the gains of a running suite"""

    name = "retune"
    help = "retune the gains of a running suite"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_client_arguments(parser)
        parser.add_argument(
            "--modes", type=int, nargs="+", default=[2], help="modes to suppress (default: 2)"
        )
        parser.add_argument("--free", action="store_true", help="allow negative gains")
        parser.add_argument(
            "--objective",
            help="how the gains are chosen: stroke, robust or paper (default: the node's "
            "retune.objective)",
        )
        parser.add_argument("--timeout", type=float, default=600.0)

    def main(self, *, args: argparse.Namespace) -> int:
        return _retune(args)


def _retune(args: argparse.Namespace) -> int:
    from ..runtime.interfaces import srv
    from ..suite import SuiteClient

    client = SuiteClient(namespace=args.namespace, domain_id=domain_of(args))
    if not args.json:
        client.on_progress = show_progress
    try:
        request = srv.Retune.Request(
            suppress_modes=args.modes,
            positive=not args.free,
            duration_s=args.duration,
            objective=args.objective or "",
        )
        reply = client.call("retune", request, args.timeout)
    finally:
        client.close()
    report = {
        "success": reply.success,
        "message": reply.message,
        "gains": list(reply.gains),
        "natural_frequency_hz": list(reply.natural_frequency),
        "peak_before_db": list(reply.peak_before_db),
        "peak_after_db": list(reply.peak_after_db),
        "peak_change_db": [
            a - b for a, b in zip(reply.peak_after_db, reply.peak_before_db, strict=False)
        ],
        "objective": reply.objective,
        **band_report(reply),
        "drift": [
            list(pair) for pair in zip(reply.drift_shift, reply.drift_suppression_db, strict=True)
        ],
        "damping_drift": [
            list(pair) for pair in zip(reply.drift_damping, reply.drift_damping_db, strict=True)
        ],
        "robust_width": reply.robust_width,
        "robust_depth_db": reply.robust_depth_db,
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(reply.message)
        print("gains: " + "  ".join(f"{g:.4f}" for g in reply.gains))
        for line in retune_lines(reply):
            print(line)
    return 0 if reply.success else 1


def band_report(reply: Any) -> dict[str, Any]:
    """The band check, static gain, stroke and trade-off of a Retune reply, for JSON."""
    return {
        "level_db": reply.level_db,
        "worst_mode": reply.worst_mode,
        "worst_peak_db": reply.worst_peak_db,
        "static_nm_per_v": [reply.static_before_nm_per_v, reply.static_after_nm_per_v],
        "stroke_um": [reply.stroke_before_um, reply.stroke_after_um],
        "tradeoff": [
            list(pair)
            for pair in zip(reply.tradeoff_margin_db, reply.tradeoff_static_ratio, strict=True)
        ],
    }


def retune_lines(reply: Any) -> list[str]:
    """What a retune checked across the band, and what it kept of the stroke."""
    lines: list[str] = []
    before, after = list(reply.peak_before_db), list(reply.peak_after_db)
    if len(after) != len(before) or not after:
        return lines
    level = float(reply.level_db)
    shown = [k for k in range(len(after)) if max(before[k], after[k]) > level - 20.0]
    lines.append(
        f"resonances in the band: {len(after)}; those within 20 dB of the limit "
        f"{level:+.1f} dB, before -> after (dB above static):"
    )
    for k in shown:
        lines.append(
            f"{k + 1:>4}  {reply.natural_frequency[k] / 1e3:8.3f} kHz  {before[k]:+6.1f} +- "
            f"{reply.peak_before_std_db[k]:.2f} -> {after[k]:+6.1f} +- "
            f"{reply.peak_after_std_db[k]:.2f} dB"
        )
    if reply.worst_mode:
        lines.append(
            f"largest peak above mode 1 after: mode {reply.worst_mode} "
            f"({reply.natural_frequency[reply.worst_mode - 1] / 1e3:.1f} kHz) "
            f"{reply.worst_peak_db:+.1f} dB, limit {level:+.1f} dB"
        )
    lines.append(
        f"static gain {reply.static_before_nm_per_v:.2f} -> {reply.static_after_nm_per_v:.2f} "
        f"nm/V, usable stroke {reply.stroke_before_um:.2f} -> {reply.stroke_after_um:.2f} um "
        f"({reply.objective} objective)"
    )
    if len(reply.tradeoff_margin_db):
        table = ", ".join(
            f"{m:g} dB x{r:.3f}" if math.isfinite(r) else f"{m:g} dB none"
            for m, r in zip(reply.tradeoff_margin_db, reply.tradeoff_static_ratio, strict=True)
        )
        lines.append(f"static gain kept against the margin: {table}")
    if reply.robust_width > 0:
        lines.append(
            f"robust: the response within {100 * reply.robust_width:g} % of the suppressed "
            f"mode(s) designed {reply.robust_depth_db:g} dB down (for drift of the load)"
        )
    if len(reply.drift_shift):
        shifts = ", ".join(f"{100 * x:+g}" for x in reply.drift_shift)
        depth = ", ".join(f"{d:.1f}" for d in reply.drift_suppression_db)
        lines.append(
            f"suppression with the mode moved by {shifts} %: {depth} dB (fitted model, shape kept)"
        )
    if len(reply.drift_damping):
        factors = ", ".join(f"x{x:g}" for x in reply.drift_damping)
        depth = ", ".join(f"{d:.1f}" for d in reply.drift_damping_db)
        lines.append(f"suppression with the mode's damping {factors}: {depth} dB (fitted model)")
    return lines

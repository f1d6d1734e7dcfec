"""The tuning report: figures and a Markdown summary of modes, gain cases, load balancing.

``write_report(scanner, out_dir)`` solves the 1D model of the scanner, runs the paper's four
modal actuation cases, a disk-thickness sweep and the figures of merit, writes the four
figures of :mod:`tube_modal_ros.plots` and ``summary.md``, and returns the numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import plots
from .physics.materials import ELASTIC_MATERIALS
from .physics.models import modal_model
from .physics.scanner import Load, Scanner
from .physics.shell import discretize, solve_modes
from .tuning.gains import PAPER_CASES, optimize_gains, suppression_summary
from .tuning.load_balance import sweep_disk_thickness
from .tuning.merit import merit

__all__ = ["write_report"]

THICKNESSES_M = np.linspace(0.5e-3, 3.0e-3, 11)


def _disk(scanner: Scanner, thickness_m: float) -> Scanner:
    material = scanner.load.material or ELASTIC_MATERIALS["steel"]
    radius = scanner.load.radius_m if scanner.load.kind == "disk" else 6e-3
    return scanner.with_load(Load.disk(material, radius, thickness_m))


def disk_comparison(
    scanner: Scanner, thicknesses_m: tuple[float, ...] = (0.76e-3, 1.56e-3)
) -> list[dict[str, Any]]:
    """Positive gains on the exact responses of the solid model with a flexible disk of each
    thickness: paper case 2 (keep mode 1, suppress 2-5) and case 3 (suppress mode 2 only).

    With a thin disk mode 2 is the disk's own bending, not a beam-like extension, and positive
    gains suppress it less (paper, section 6.2)."""
    rows = []
    for thickness in thicknesses_m:
        model = modal_model(_disk(scanner, thickness), "axisymmetric", 30)
        row: dict[str, Any] = {
            "thickness_mm": thickness * 1e3,
            "natural_frequency_hz": model.natural_frequency_hz[:2].tolist(),
            "mode_2_character": model.character[1],
        }
        for k in (2, 3):
            result = optimize_gains(model.frequency_response, model.natural_frequency_hz, k)
            row[f"case_{k}"] = {
                "gains": result.normalized.tolist(),
                "residual": result.residual,
                "mode_2_change_db": float(result.peak_change_db[1]),
            }
        rows.append(row)
    return rows


def disk_comparison_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The comparison as Markdown, with the conclusion it supports."""
    lines = [
        "## Positive gains and the flexible disk (solid model, exact responses)",
        "",
        "| disk (mm) | f1, f2 (kHz) | mode 2 | case 2: mode-2 change (dB), residual |"
        " case 3: mode-2 change (dB) |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        f1, f2 = (f / 1e3 for f in row["natural_frequency_hz"])
        lines.append(
            f"| {row['thickness_mm']:.2f} | {f1:.2f}, {f2:.2f} | {row['mode_2_character']} | "
            f"{row['case_2']['mode_2_change_db']:+.1f}, {row['case_2']['residual']:.2e} | "
            f"{row['case_3']['mode_2_change_db']:+.1f} |"
        )
    thin, thick = rows[0], rows[-1]
    worse = thin["case_2"]["mode_2_change_db"] > thick["case_2"]["mode_2_change_db"]
    lines += [
        "",
        (
            f"With positive gains mode 2 of the {thin['thickness_mm']:.2f} mm disk "
            f"({thin['mode_2_character']}-dominated) falls by "
            f"{-thin['case_2']['mode_2_change_db']:.1f} dB (case 2) and "
            f"{-thin['case_3']['mode_2_change_db']:.1f} dB (case 3), against "
            f"{-thick['case_2']['mode_2_change_db']:.1f} and "
            f"{-thick['case_3']['mode_2_change_db']:.1f} dB with the "
            f"{thick['thickness_mm']:.2f} mm disk: "
            + (
                "positive gains do worse on the disk-dominated mode."
                if worse
                else "here the thin disk does not do worse."
            )
        ),
    ]
    return lines


def write_report(scanner: Scanner, out_dir: Path, *, n_modes: int = 30) -> dict[str, Any]:
    """Write the figures and ``summary.md`` into ``out_dir``; return the numbers."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = modal_model(scanner, n_modes=n_modes)
    cases = {
        f"case {k}": optimize_gains(model.frequency_response, model.natural_frequency_hz, k)
        for k in PAPER_CASES
    }
    sweep = sweep_disk_thickness(scanner, THICKNESSES_M, n_modes=20)
    heavy = modal_model(_disk(scanner, sweep.optimum.thickness_m), n_modes=n_modes)
    merits = [
        merit("uniform drive", model, np.ones(model.n_inputs)),
        merit("modal actuation (case 3)", model, cases["case 3"].section_gains),
        merit(
            f"load balancing ({sweep.optimum.thickness_m * 1e3:.2f} mm disk)",
            heavy,
            np.ones(heavy.n_inputs),
        ),
    ]
    rod = solve_modes(discretize(scanner, "rod"), 6).natural_frequency_hz
    full = solve_modes(discretize(scanner, "fe"), 14)
    figures = {
        "sections": plots.section_bode(model, out / "fig7_sections.png"),
        "cases": plots.modal_cases(model, cases, out / "fig8_modal_actuation.png"),
        "load": plots.load_sweep(
            [
                (f"{t * 1e3:.2f} mm", modal_model(_disk(scanner, t), n_modes=20))
                for t in (0.76e-3, 1.52e-3, 2.28e-3)
            ],
            sweep,
            out / "fig3_load_balancing.png",
        ),
        "frequencies": plots.frequency_chart(
            full.natural_frequency_hz, full.character, rod, out / "fig9_frequencies.png"
        ),
    }
    lines = [
        f"# Tuning report: {scanner.name}",
        "",
        f"Load {scanner.load.mass_kg * 1e3:.3f} g, damping ratio "
        f"{model.damping_ratio[0]:.5f}, static gain of uniform drive "
        f"{model.static_gain().sum() * 1e9:.3f} nm/V.",
        "",
        "## Modes (1D shell model, FE)",
        "",
        "| mode | frequency (kHz) | character | modal mass (g) |",
        "|---|---|---|---|",
    ]
    masses = model.modal_mass_kg if model.modal_mass_kg is not None else np.zeros(n_modes)
    for k in range(min(10, model.n_modes)):
        lines.append(
            f"| {k + 1} | {model.natural_frequency_hz[k] / 1e3:.3f} | "
            f"{model.character[k]} | {masses[k] * 1e3:.4f} |"
        )
    lines += [
        "",
        "## Modal actuation (normalised gains, Table 2 style)",
        "",
        "| case | g1 | g2 | g3 | g4 | g5 | residual ((m/V)^2) | change at targets (dB) |"
        " what it suppressed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (name, result), case in zip(cases.items(), PAPER_CASES.values(), strict=True):
        gains = " | ".join(f"{g:.4f}" for g in result.normalized)
        change = ", ".join(f"{c:.1f}" for c in result.peak_change_db)
        what = suppression_summary(case, result)
        lines.append(f"| {name} | {gains} | {result.residual:.3e} | {change} | {what} |")
    lines += [
        "",
        "## Load balancing (rigid steel disk)",
        "",
        "| thickness (mm) | mass (g) | f1 (kHz) | f2 (kHz) | f2 - anti-resonance (kHz) |"
        " mode-2 peak (dB) |",
        "|---|---|---|---|---|---|",
    ]
    for p in sweep.points:
        lines.append(
            f"| {p.thickness_m * 1e3:.2f} | {p.mass_kg * 1e3:.3f} | "
            f"{p.natural_frequency_hz[0] / 1e3:.2f} | "
            f"{p.natural_frequency_hz[1] / 1e3:.2f} | {p.mode2_distance_hz / 1e3:.2f} "
            f"| {p.mode2_peak_db:.2f} |"
        )
    lines += [
        "",
        f"Lowest mode-2 peak in the range: {sweep.optimum.mode2_peak_db:.2f} dB at "
        f"{sweep.optimum.thickness_m * 1e3:.2f} mm.",
        "",
        "## Figures of merit",
        "",
        "| drive | static gain (nm/V) | mode peaks 1-3 (dB) | phase lag at 30 kHz (deg) |"
        " ideal integral bandwidth (kHz) |",
        "|---|---|---|---|---|",
    ]
    for m in merits:
        peaks = ", ".join(f"{p:.1f}" for p in m.peaks_db)
        lines.append(
            f"| {m.name} | {m.static_gain_m_per_v * 1e9:.3f} | {peaks} | "
            f"{m.phase_lag_deg:.1f} | {m.bandwidth_hz / 1e3:.2f} |"
        )
    lines += [
        "",
        "The ideal integral bandwidth is an upper bound of the nominal model alone: no sensor, "
        "amplifier, hold or computation delay, and a notch exactly on the model's mode-1 "
        "poles. The loop closed on the bench reaches 0.1-4 kHz; `tube-modal loop-report` "
        "measures it (docs/zloop.md).",
        "",
        "The integral controller carries a notch on mode 1 and is tuned for a 6 dB gain margin.",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{name}]({path.name})" for name, path in figures.items()]
    (out / "summary.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return {
        "natural_frequency_hz": model.natural_frequency_hz.tolist(),
        "cases": {
            name: {
                "gains": r.section_gains.tolist(),
                "normalized": r.normalized.tolist(),
                "residual": r.residual,
                "peak_change_db": r.peak_change_db.tolist(),
            }
            for name, r in cases.items()
        },
        "load_optimum_thickness_m": sweep.optimum.thickness_m,
        "bandwidth_hz": {m.name: m.bandwidth_hz for m in merits},
        "figures": [str(p) for p in figures.values()],
        "summary": str(out / "summary.md"),
    }

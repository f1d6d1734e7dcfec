"""``tube-modal loop-report``: the tables and images of docs/zloop.md."""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .loop_bench import DRIVES, LoopBench, design_for, load_bench, static_gain
from .verb import VerbExtension


class LoopReportVerb(VerbExtension):
    """write docs/zloop.md: tables and images"""

    name = "loop-report"
    help = "write docs/zloop.md: tables and images"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", default="docs", help="folder (zloop.md and zloop/*.png)")

    def main(self, *, args: argparse.Namespace) -> int:
        return _loop_report(args)


def _loop_report(args: argparse.Namespace) -> int:
    path = write_report(Path(args.out), progress=print)
    print(f"wrote {path}")
    return 0


def _table(
    setup: LoopBench, title: str, drives: Sequence[str], structures: Sequence[str]
) -> tuple[list[Any], list[str]]:
    """One bench's closed-loop table: its rows and its Markdown section."""
    from ..zloop.study import loop_table, table_lines

    chosen = {d: g for d, g in setup.drives.items() if d in drives}
    rows = loop_table(
        setup.bench, setup.measurement, chosen, structures=structures, nominal_model=setup.nominal
    )
    gains = "; ".join(f"{k} {np.round(v, 2).tolist()}" for k, v in chosen.items())
    missing = [d for d in drives if d not in setup.drives]
    note = (
        f" No {', '.join(missing)} gains: the stroke retune found none that suppress mode "
        "2 by 20 dB or more with the other modes 1 dB below its old peak."
        if missing
        else ""
    )
    return rows, [f"### {title}", "", f"Gains: {gains}.{note}", "", *table_lines(rows), ""]


def table_section(
    title: str,
    params: str | None,
    sensor: float | None,
    drives: Sequence[str],
    structures: Sequence[str],
) -> list[str]:
    """The Markdown section of one bench's table (run in a worker process)."""
    return _table(load_bench(params, sensor), title, drives, structures)[1]


class _InProcess:
    """A pool of no worker: the jobs run when their result is asked for."""

    def shutdown(self) -> None:
        return None

    def submit(self, function: Callable[..., Any], *args: Any) -> Any:
        class _Later:
            def result(self) -> Any:
                return function(*args)

        return _Later()


def _pool() -> Any:
    """A worker process where this machine has a second core, else none."""
    import concurrent.futures
    import multiprocessing
    import os

    if (os.cpu_count() or 1) < 2:
        return _InProcess()
    context = multiprocessing.get_context("spawn")
    return concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=context)


def rates_table(rows: Sequence[tuple[str, str, float, Any]]) -> list[str]:
    """Markdown rows of (drive, controller, line rate, ScanResult)."""
    out = [
        "| drive | controller | lines/s | tracking error rms nm (of step) | max nm | "
        "height image rms nm | contact lost samples |",
        "|---|---|---|---|---|---|---|",
    ]
    for drive, controller, rate, r in rows:
        out.append(
            f"| {drive} | {controller} | {rate:g} | {r.tracking_rms_m * 1e9:.2f} "
            f"({r.tracking_rms_m / r.feature_m:.1%}) | {r.tracking_max_m * 1e9:.1f} | "
            f"{r.height_error_rms_m * 1e9:.2f} | {r.counters.get('contact_lost', 0)} |"
        )
    return out


REPORT_RATES = (2.0, 5.0, 10.0, 30.0, 100.0)


REPORT_STRUCTURES = ("I", "I+notch", "IRC", "PPF")


WITHIN = 0.05  # tracking error rms, fraction of the step, for "the fastest line rate"


STRESS = (
    ("as it is", 1.0, 1.0),
    ("damping x0.25", 1.0, 0.25),
    ("frequency -3 %", 0.97, 1.0),
    ("frequency +3 %", 1.03, 1.0),
)


def _fastest(rows: Sequence[tuple[float, Any]]) -> float:
    """The highest line rate (log-interpolated) at which the rms tracking error is within
    ``WITHIN`` of the step, from (rate, result) in ascending rate."""
    best = math.nan
    previous: tuple[float, float] | None = None
    for rate, r in rows:
        value = r.tracking_rms_m / r.feature_m
        if value <= WITHIN:
            best = rate
        elif previous is not None and previous[1] <= WITHIN:
            t = (math.log(WITHIN) - math.log(previous[1])) / (
                math.log(value) - math.log(previous[1])
            )
            best = math.exp(math.log(previous[0]) + t * (math.log(rate) - math.log(previous[0])))
            break
        else:
            break
        previous = (rate, value)
    return best


def _findings(rows: Sequence[Any], stress: Sequence[tuple[str, str, str, Any]]) -> list[str]:
    """What the default bench's table says, in sentences with its own numbers."""
    by = {(r.drive, r.structure): r for r in rows if r.measured is not None}
    lines: list[str] = []
    if ("uniform", "I") in by and ("uniform", "I+notch") in by:
        bare, notch = by[("uniform", "I")], by[("uniform", "I+notch")]
        lines.append(
            f"- Mode 1 bounds a bare integrator: crossover "
            f"{bare.measured.crossover_hz / 1e3:.2f} kHz ({bare.design.binding}). A notch on "
            f"it gives {notch.measured.crossover_hz / 1e3:.2f} kHz, still bound by mode 1 "
            "moved 1 % (the notch must be wide to hold that shift)."
        )
    damping = {
        "IRC": "Integral resonant control damps mode 1 instead, the integrator in its tracking "
        "form (through the damping loop, so that above the damping filter's corner it rolls "
        "off rather than cancel the damping)",
        "PPF": "Positive position feedback on mode 1, in the same tracking form",
    }
    for structure, what in damping.items():
        row = by.get(("uniform", structure))
        if row is None:
            continue
        m = row.measured
        lines.append(
            f"- {what}: {m.crossover_hz / 1e3:.2f} kHz, peaking {m.peaking_db:.1f} dB, gain "
            f"margin {m.gain_margin_db:.1f} dB, bound by {row.design.binding}. "
            f"{row.design.search}."
        )
    for structure in ("I+notch", "IRC", "PPF"):
        u, m = by.get(("uniform", structure)), by.get(("modal (stroke)", structure))
        if u is None or m is None:
            continue
        lines.append(
            f"- {structure}: the stroke-retuned gains change the crossover "
            f"{u.measured.crossover_hz / 1e3:.2f} -> {m.measured.crossover_hz / 1e3:.2f} kHz "
            f"and the loop gain at mode 2 {u.measured.mode2_loop_gain_db:.1f} -> "
            f"{m.measured.mode2_loop_gain_db:.1f} dB."
        )
    weak = {(d, s): f for d, s, label, f in stress if label == "damping x0.25"}
    u, m = weak.get(("uniform", "I+notch")), weak.get(("modal (stroke)", "I+notch"))
    if u is not None and m is not None:
        lines.append(
            f"- Where mode 2 becomes the limit: with a quarter of its damping, the notched loop "
            f"with uniform drive has {u.mode2_loop_gain_db:+.1f} dB of loop gain at mode 2 (a "
            f"second crossover there, phase margin {u.phase_margin_deg:.0f} deg), the retuned "
            f"drive {m.mode2_loop_gain_db:+.1f} dB. On this bench the drive buys robustness at "
            "mode 2 more than bandwidth: mode 1 and the loop's own phase lag (sensor, "
            "amplifier, hold, one sample of computation) set the crossover."
        )
    return lines


def write_report(out: Path, progress: Callable[[str], None] = print) -> Path:
    """Measure everything docs/zloop.md shows and write it (with its images)."""
    from ..config import default_config

    images = out / "zloop"
    images.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    sections: list[str] = []
    # (title, parameter file, sensor bandwidth, drives, structures): the bare integrator is
    # bound by mode 1 on every bench, so the other benches show the two that are not
    setups = (
        (
            "pt130 (config/pt130.yaml): the demo's bench, 100 kHz sensor",
            None,
            None,
            DRIVES,
            REPORT_STRUCTURES,
        ),
        (
            "pt130 with a 400 kHz sensor (less lag in the loop)",
            None,
            400e3,
            ("uniform", "modal (stroke)"),
            ("I+notch", "IRC"),
        ),
        (
            "thick disk (config/pt130_thick_disk.yaml): load balancing",
            str(default_config("pt130_thick_disk")),
            None,
            DRIVES,
            REPORT_STRUCTURES,
        ),
    )
    # The other benches' tables in a worker process beside the first one and the images
    # (where there is a second core): the same numbers, computed apart.
    pool = _pool()
    later = [pool.submit(table_section, *spec) for spec in setups[1:]]
    try:
        return _write(out, images, started, sections, setups, later, progress)
    finally:
        pool.shutdown()


def _write(
    out: Path,
    images: Path,
    started: float,
    sections: list[str],
    setups: Sequence[Any],
    later: Sequence[Any],
    progress: Callable[[str], None],
) -> Path:
    """The report, with the tables of ``setups[1:]`` coming from ``later``."""
    from ..zloop.loop import ZLoop
    from ..zloop.measure import closed_loop_sweep, modified_bench, step_response
    from ..zloop.scan import Grating, ScanSettings, raster_scan, save_png

    title, params, sensor, drives, structures = setups[0]
    progress(f"closed-loop table: {title}")
    default_setup = load_bench(params, sensor)
    default_rows, first = _table(default_setup, title, drives, structures)
    sections += first
    setup = default_setup
    grating = Grating()
    compared = ("uniform", "modal (stroke)")
    static = {d: static_gain(setup, setup.drives[d]) for d in compared}
    designs = {
        (d, s): design_for(setup, d, s)
        for d in ("uniform", "modal (stroke)")
        for s in REPORT_STRUCTURES
    }
    progress("error against line rate")
    rate_rows: list[tuple[str, str, float, Any]] = []
    steps: list[str] = [
        "| drive | controller | settling to 5 % us | overshoot |",
        "|---|---|---|---|",
    ]
    fastest: list[str] = []
    for (drive, structure), design in designs.items():
        setup.bench.reset()
        response = step_response(ZLoop(setup.bench, setup.drives[drive], design.controller))
        steps.append(
            f"| {drive} | {structure} | {response.settling_s * 1e6:.0f} | "
            f"{response.overshoot:.0%} |"
        )
        results = []
        for rate in REPORT_RATES:
            setup.bench.reset()
            loop = ZLoop(setup.bench, setup.drives[drive], design.controller, contact=True)
            r = raster_scan(
                loop, grating, ScanSettings(pixels=256, lines=2, line_rate_hz=rate), static[drive]
            )
            rate_rows.append((drive, structure, rate, r))
            results.append((rate, r))
        best = _fastest(results)
        fastest.append(
            f"| {drive} | {structure} | "
            f"{f'below {REPORT_RATES[0]:g}' if not math.isfinite(best) else f'{best:.3g}'} |"
        )
    progress("mode 2 under stress")
    stress = [
        "| drive | controller | mode 2 on the bench | GM dB | PM deg | MM | "
        "loop gain at mode 2 dB |",
        "|---|---|---|---|---|---|---|",
    ]
    mode2 = setup.measurement.fit.modes[1].natural_frequency_hz
    stress_rows: list[tuple[str, str, str, Any]] = []
    for (drive, structure), design in designs.items():
        if structure != "I+notch":  # the notched loop is the one mode 2 can reach
            continue
        for label, frequency, damping in STRESS:
            moved = modified_bench(setup.bench, 2, frequency=frequency, damping=damping)
            loop = ZLoop(moved, setup.drives[drive], design.controller)
            loop.run(samples=50_000)
            f = closed_loop_sweep(loop, mode2_hz=mode2 * frequency).figures
            stress_rows.append((drive, structure, label, f))
            stress.append(
                f"| {drive} | {structure} | {label} | {f.gain_margin_db:.1f} | "
                f"{f.phase_margin_deg:.0f} | {f.modulus_margin:.2f} | {f.mode2_loop_gain_db:.1f} |"
            )
    progress("images")
    pictures: list[str] = []
    for drive in compared:
        for rate in (5.0, 100.0):
            setup.bench.reset()
            design = designs[(drive, "I+notch")]
            loop = ZLoop(setup.bench, setup.drives[drive], design.controller, contact=True)
            r = raster_scan(
                loop, grating, ScanSettings(pixels=256, lines=16, line_rate_hz=rate), static[drive]
            )
            name = f"grating_{drive.split()[0]}_{rate:g}.png"
            save_png(
                r,
                images / name,
                title=f"{drive} drive, I+notch, {rate:g} lines/s: "
                f"rms error {r.tracking_rms_m * 1e9:.2f} nm, image rms "
                f"{r.height_error_rms_m * 1e9:.2f} nm",
            )
            pictures.append(f"![{drive}, {rate:g} lines/s](zloop/{name})")
    for spec, job in zip(setups[1:], later, strict=True):
        progress(f"closed-loop table: {spec[0]}")
        sections += job.result()
    path = out / "zloop.md"
    text = [
        "# The z loop, closed on the bench",
        "",
        "Written by `tube-modal loop-report --out docs` (all figures measured in that run, "
        f"{time.monotonic() - started:.0f} s on this machine). The loop runs sample by sample "
        "at 1 MHz on the realistic bench (axisymmetric tube with the flexible disk and base, "
        "3 % piezo spread, amplifier phase mismatch, slew and limits, sensor noise and "
        "bandwidth); each controller is designed from the measured per-section responses "
        "with the drive's gains (GM >= 6 dB, PM >= 45 deg, modulus margin >= 0.5 with every "
        "fitted mode moved +-1 % together and one by one, one sample of computation delay), "
        "then measured on the bench by closed-loop sweeps, and again on four benches: every "
        "mode moved -1 % and +1 %, and the binding mode alone moved -1 % and +1 % (a moved "
        "mode keeps its damping ratio and its static contribution, in the design's variants "
        "as on the bench). The design holds each margin 2 % above its bound, so that the "
        "measurement, which reads it through the sensor's noise, finds it met. 'Bound by' "
        "is the constraint active at the design's gain: which margin, where, on which "
        "variant. Definitions: crossover where |L| falls through 1; -3 and "
        "-6 dB of the closed loop reference -> measured z; rejection: up to where a topography "
        "(a disturbance at the measured output) reaches the error 3 dB down or more; "
        "peaking the closed loop's largest gain; GM, PM, "
        "MM of the loop gain measured at the plant input; loop gain at mode 2 from the "
        "measured L. Lateral motion is ideal.",
        "",
        "## Findings",
        "",
        *_findings(default_rows, stress_rows),
        "",
        "## Bandwidth and robustness",
        "",
        *sections,
        "The offline column is `tuning/merit.py`'s integral bandwidth on the nominal 1-D "
        "model: no sensor, amplifier, hold or computation delay, and a notch with zeros "
        "exactly on the model's own mode-1 poles. It is an upper bound that no loop on the "
        "bench reaches (10-20 kHz against 0.1-4 kHz measured), kept only as the paper's kind "
        "of figure; the measured columns are the ones to use.",
        "",
        "## Tracking a grating against line rate",
        "",
        f"Grating: pitch {grating.pitch_m * 1e6:g} um, step {grating.step_m * 1e9:g} nm, "
        "256 pixels, deflection setpoint 10 nm (down steps faster than the loop lift the "
        "tip off: counted as contact lost).",
        "",
        *rates_table(rate_rows),
        "",
        f"Fastest line rate with the rms tracking error within {WITHIN:.0%} of the step:",
        "",
        "| drive | controller | lines/s |",
        "|---|---|---|",
        *fastest,
        "",
        "Ringing after a 20 nm topography step:",
        "",
        *steps,
        "",
        "## Mode 2 under stress",
        "",
        "The designs above, kept, on benches whose mode 2 has changed (a quarter of its "
        "damping, or moved 3 %), the other modes as they were:",
        "",
        *stress,
        "",
        "## Images",
        "",
        *pictures,
        "",
    ]
    path.write_text("\n".join(text))
    return path

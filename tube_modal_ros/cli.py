"""The ``tube-modal`` command: one subcommand per job.

Commands: ``demo`` (the main job: start the nodes, sweep, retune, report), ``run NODE``
(one node, as ``ros2 run``), ``sweep`` and ``retune`` (clients of a running suite),
``model``, ``optimize`` and ``report`` (the models, no nodes) and ``interfaces``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .errors import ConfigError, TubeModalError

__all__ = ["main"]


def _interfaces(args: argparse.Namespace) -> int:
    from .runtime.dds.type_support import dds_typename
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

    from .physics.models import modal_model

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
    from .physics.models import modal_model
    from .tuning.gains import PAPER_CASES, optimize_gains, suppression_summary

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
        "suppression": suppression_summary(case, result),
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
    print(suppression_summary(case, result))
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


def _domain(args: argparse.Namespace) -> int:
    if args.domain_id is not None:
        return int(args.domain_id)
    return int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)


def _run(args: argparse.Namespace) -> int:
    from .config import default_config
    from .suite import node_main, ros_arguments

    main_of = node_main(args.node)
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    params = args.params_file or str(default_config("pt130"))
    return main_of(ros_arguments(params, args.namespace) + list(args.ros_args or []))


def _progress(message: object) -> None:
    state = getattr(message, "state", 0)
    progress = float(getattr(message, "progress", 0.0))
    bar = "#" * int(30 * progress)
    end = "\n" if state in (2, 3, 4) else ""
    label = {1: "running", 2: "done", 3: "FAILED", 4: "aborted"}.get(state, "")
    sys.stderr.write(
        f"\rsweep {getattr(message, 'sweep_id', 0)} [{bar:<30}] {progress:6.1%} {label}{end}"
    )
    sys.stderr.flush()


def _sweep(args: argparse.Namespace) -> int:
    from .identification.fit import modal_fit
    from .suite import SuiteClient

    client = SuiteClient(namespace=args.namespace, domain_id=_domain(args))
    if not args.json:
        client.on_progress = _progress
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


def _retune(args: argparse.Namespace) -> int:
    from .runtime.interfaces import srv
    from .suite import SuiteClient

    client = SuiteClient(namespace=args.namespace, domain_id=_domain(args))
    if not args.json:
        client.on_progress = _progress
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
        **_band_report(reply),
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


def _demo(args: argparse.Namespace) -> int:
    import numpy as np

    from .config import default_config
    from .devices.bench import truth_from_file
    from .identification.fit import modal_fit
    from .physics.models import modal_model
    from .report import disk_comparison, disk_comparison_lines, write_report
    from .runtime.interfaces import srv
    from .suite import Suite, SuiteClient

    scanner, path, _ = _load_scanner(args.params_file)
    params = args.params_file or str(default_config("pt130"))
    from .runtime.domains import domain_in_use, lease_domain

    if args.domain_id is not None:
        domain = _domain(args)
        # Nodes started with tube-modal run or ros2 run hold no lease: the probe finds them.
        busy = "" if args.force else domain_in_use(domain)
        if busy:
            message = (
                f"{busy}; choose another --domain-id, leave it out for a free one, or --force"
            )
            raise ConfigError(message)
        lease = lease_domain(domain, domain, probe=False)
    else:
        lease = lease_domain()
        domain = lease.domain_id
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = (lambda *_: None) if args.json else print
    say(
        f"starting the five nodes ({'one process each' if args.processes else 'one process'},"
        f" DDS domain {domain}) for {scanner.name}"
    )
    with Suite(
        params, domain_id=domain, processes=args.processes, record=out / "bags", zloop=True
    ) as suite:
        client = SuiteClient(domain_id=domain, context=None)
        if not args.json:
            client.on_progress = _progress
        try:
            _, response = client.sweep(per_section=True)
            reply = client.call(
                "retune", srv.Retune.Request(suppress_modes=[2], positive=True), 600.0
            )
            zloop = _demo_zloop(client, out, say) if reply.success else {}
        finally:
            client.close()
        del suite
    lease.release()
    model = modal_model(scanner, n_modes=30, channels=True)
    # The bench the nodes simulated (the truth), as their parameters describe it: the
    # identification is checked against its exact response, the retune on its true peaks.
    truth = truth_from_file(params)
    truth_model = truth.model(scanner)
    bench = truth.bench(scanner, truth_model)
    exact = bench.frequency_response(response.frequency_hz)[0]
    band = (response.frequency_hz >= 1e3) & (response.frequency_hz <= 120e3)
    good = response.excited[0] & (response.coherence[0] >= 0.99) & band[None, :]
    ratio = response.h[0][good] / exact[good]
    fit = modal_fit(response, 2)
    true_before, true_after = (
        (
            bench.drive_peak(g, truth_model.natural_frequency_hz[1], points=4001)[0]
            for g in (np.ones(len(reply.gains)), np.asarray(reply.gains))
        )
        if reply.success
        else (float("nan"), float("nan"))
    )
    figures = write_report(scanner, out)
    disks = disk_comparison(scanner)
    disk_lines = disk_comparison_lines(disks)
    summary = out / "summary.md"
    bench_lines = [
        "",
        "## The demo's bench",
        "",
        f"plant_sim simulated the {truth.method} model with a {truth.piezo_spread:.0%} piezo "
        f"spread; measured modes "
        + ", ".join(f"{f / 1e3:.3f}" for f in fit.natural_frequency_hz)
        + " kHz against the nominal 1D model's "
        + ", ".join(f"{f / 1e3:.3f}" for f in model.natural_frequency_hz[:2])
        + " kHz. Retune: "
        + reply.message,
        "",
        *disk_lines,
    ]
    summary.write_text(summary.read_text(encoding="utf-8") + "\n".join(bench_lines) + "\n")
    change = [a - b for a, b in zip(reply.peak_after_db, reply.peak_before_db, strict=False)]
    result = {
        "scanner": scanner.name,
        "params_file": path,
        "processes": bool(args.processes),
        "natural_frequency_hz": fit.natural_frequency_hz.tolist(),
        "damping_ratio": fit.damping_ratio.tolist(),
        "model_natural_frequency_hz": model.natural_frequency_hz[:2].tolist(),
        "truth": {
            "method": truth.method,
            "piezo_spread": truth.piezo_spread,
            "phase_mismatch_deg": list(truth.phase_mismatch_deg),
            "natural_frequency_hz": truth_model.natural_frequency_hz[:2].tolist(),
            "mode_2_peak_db": [true_before, true_after],
        },
        "natural_frequency_std_hz": [m.frequency_std_hz for m in fit.modes],
        "frf_lines": int(good.sum()),
        "frf_max_error": float(np.abs(np.abs(ratio) - 1).max()),
        "frf_max_phase_error_deg": float(np.degrees(np.abs(np.angle(ratio))).max()),
        "retune_success": bool(reply.success),
        "retune_message": reply.message,
        "gains": list(reply.gains),
        "peak_before_db": list(reply.peak_before_db),
        "peak_after_db": list(reply.peak_after_db),
        "peak_change_db": change,
        "retune_objective": reply.objective,
        **_band_report(reply),
        "disk_comparison": disks,
        "out": str(out),
        "figures": figures["figures"],
        "bags": sorted(str(p) for p in (out / "bags").glob("sweep_*")),
        "zloop": zloop,
    }
    (out / "demo.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(result, indent=2))
        return 0 if reply.success else 1
    print(
        f"identified {result['frf_lines']} lines with coherence >= 0.99: max |H| error "
        f"{result['frf_max_error']:.2%}, max phase error "
        f"{result['frf_max_phase_error_deg']:.2f} deg against the exact bench response"
    )
    print(
        f"the bench is the {truth.method} model ({truth.piezo_spread:.0%} piezo spread, phase "
        f"mismatch up to {max(truth.phase_mismatch_deg, default=0.0):.1f} deg); the model "
        "column is the nominal 1D model that the optimiser was not given"
    )
    print(
        f"{'mode':>4}  {'measured':>12}  {'model':>12}  {'damping':>8}  {'peak before':>11}  "
        f"{'peak after':>10}  {'change':>8}"
    )
    for k in range(min(len(fit.natural_frequency_hz), len(reply.peak_after_db))):
        print(
            f"{k + 1:>4}  {fit.natural_frequency_hz[k] / 1e3:8.3f} kHz  "
            f"{model.natural_frequency_hz[k] / 1e3:8.3f} kHz  {fit.damping_ratio[k]:8.5f}  "
            f"{reply.peak_before_db[k]:8.1f} dB  {reply.peak_after_db[k]:7.1f} dB  "
            f"{change[k]:+6.1f} dB"
        )
    gains_text = "  ".join(f"{g:.4f}" for g in reply.gains)
    if reply.success:
        print(f"retuned gains (sections 1-5): {gains_text}")
    elif len(reply.gains):
        print(f"gains tried and taken back (sections 1-5): {gains_text}")
    else:
        print("no gains were applied: the gains in force stay")
    print(f"{'retune: ' if reply.success else 'retune failed: '}{reply.message}")
    for line in retune_lines(reply):
        print(line)
    if reply.success:
        print(
            f"on the simulated bench itself: mode 2 peak {true_before:+.1f} -> "
            f"{true_after:+.1f} dB above static ({true_after - true_before:+.1f} dB)"
        )
    print(disk_lines[-1])
    for line in zloop.get("lines", []):
        print(line)
    print(f"figures and summary in {out}/ (summary.md, demo.json)")
    return 0 if reply.success else 1


def _demo_zloop(client: Any, out: Path, say: Callable[..., None]) -> dict[str, Any]:
    """The z loop on the retuned suite: design_z_loop from the retune's per-section sweep
    with the retuned gains in force, then a grating scan (images into ``out/scan``)."""
    from .runtime.interfaces import srv

    say("z loop: design_z_loop for the retuned gains, then a grating scan")
    design = client.call(
        "design_z_loop", srv.DesignZLoop.Request(structure="I+notch", apply=True), 600.0
    )
    if not design.success:
        return {
            "design_success": False,
            "message": design.message,
            "lines": [f"z loop: design refused: {design.message}"],
        }
    scan = client.scan(
        srv.RunScan.Request(
            sample="grating", pixels=128, lines=32, line_rate_hz=10.0, out_dir=str(out / "scan")
        )
    )
    lines = [
        f"z loop ({design.controller}): crossover {design.crossover_hz / 1e3:.2f} kHz designed, "
        f"{design.measured_crossover_hz / 1e3:.2f} kHz measured on the bench; GM "
        f"{design.measured_gain_margin_db:.1f} dB, PM {design.measured_phase_margin_deg:.0f} "
        f"deg, MM {design.measured_modulus_margin:.2f} measured (worst designed with the modes "
        f"shifted: GM {design.worst_gain_margin_db:.1f} dB, PM "
        f"{design.worst_phase_margin_deg:.0f} deg); loop gain at mode 2 "
        f"{design.measured_mode2_loop_gain_db:.1f} dB",
        f"scan: {scan.message}",
        f"images in {out / 'scan'}/ (scan.png, scan.gwy)",
    ]
    return {
        "design_success": True,
        "controller": design.controller,
        "crossover_hz": design.crossover_hz,
        "measured_crossover_hz": design.measured_crossover_hz,
        "measured_gain_margin_db": design.measured_gain_margin_db,
        "measured_phase_margin_deg": design.measured_phase_margin_deg,
        "measured_modulus_margin": design.measured_modulus_margin,
        "measured_mode2_loop_gain_db": design.measured_mode2_loop_gain_db,
        "scan_state": int(scan.state),
        "scan_message": scan.message,
        "tracking_rms_m": scan.tracking_rms_m,
        "lines": lines,
    }


def _band_report(reply: Any) -> dict[str, Any]:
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


def _reindex(args: argparse.Namespace) -> int:
    from .messages.bag_reindex import reindex
    from .runtime.interfaces import definitions

    report = reindex(args.bag, definitions)
    if args.json:
        print(
            json.dumps(
                {
                    "bag": str(report.path),
                    "storage": report.storage,
                    "messages": report.messages,
                    "topics": report.topics,
                    "dropped_bytes": report.dropped_bytes,
                    "original": str(report.original),
                }
            )
        )
    else:
        topics = ", ".join(f"{t} {n}" for t, n in sorted(report.topics.items()))
        print(
            f"{report.path}: {report.messages} messages recovered ({report.storage}; {topics}); "
            f"{report.dropped_bytes} bytes of a cut record dropped; original in {report.original}"
        )
    return 0


def _analyze(args: argparse.Namespace) -> int:
    import numpy as np

    from .errors import IdentificationError
    from .identification.fit import modal_fit
    from .identification.kinds import kind
    from .messages.bags import sweep_from_bag
    from .tuning.retune import gains_from_measurement, stroke_from_measurement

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
        from .plots import measured_bode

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


def _node_with(name: str, args: argparse.Namespace, parameters: dict[str, str]) -> int:
    """Run node ``name`` in the namespace and domain of ``args`` with ``-p`` overrides."""
    from .suite import node_main, ros_arguments

    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    extra = [item for key, value in parameters.items() for item in ("-p", f"{key}:={value}")]
    return node_main(name)(ros_arguments(None, args.namespace) + extra)


def _record(args: argparse.Namespace) -> int:
    parameters = {
        "bag.path": str(args.bag),
        "bag.storage": args.storage,
        "bag.per_sweep": "true" if args.per_sweep else "false",
    }
    if args.topics:
        parameters["bag.topics"] = f"[{','.join(args.topics)}]"
    return _node_with("bag_recorder", args, parameters)


def _play(args: argparse.Namespace) -> int:
    parameters = {
        "play.bag": str(args.bag),
        "play.mode": args.mode,
        "play.rate": str(float(args.rate)),
        "play.start_s": str(float(args.start)),
        "play.end_s": str(float(args.end)),
    }
    if args.remap:
        parameters["play.remap"] = f"[{','.join(args.remap)}]"
    return _node_with("bag_player", args, parameters)


def _parser() -> tuple[argparse.ArgumentParser, dict[str, Callable[[argparse.Namespace], int]]]:
    parser = argparse.ArgumentParser(
        prog="tube-modal",
        description="Model, simulate, identify and tune a sectioned piezoelectric tube scanner.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    handlers: dict[str, Callable[[argparse.Namespace], int]] = {}

    model = commands.add_parser("model", help="modes and static gains of the scanner model")
    model.add_argument("--params-file", help="ROS 2 parameter file (default: config/pt130.yaml)")
    model.add_argument(
        "--method", choices=["fe", "ritz", "rod", "radial", "axisymmetric"], default="fe"
    )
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

    demo = commands.add_parser("demo", help="the main job: nodes, sweep, retune, report")
    demo.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
    demo.add_argument("--out", default="demo_out", help="folder for figures (demo_out)")
    demo.add_argument("--processes", action="store_true", help="one process per node")
    demo.add_argument("--domain-id", type=int, help="DDS domain (default: a private one)")
    demo.add_argument(
        "--force",
        action="store_true",
        help="start on --domain-id even where other nodes answer there",
    )
    demo.add_argument("--json", action="store_true", help="machine-readable output")
    handlers["demo"] = _demo

    run = commands.add_parser("run", help="run one node (as ros2 run tube_modal_ros NODE)")
    run.add_argument(
        "node",
        choices=[
            "amplifier",
            "plant_sim",
            "sensor",
            "frf_identifier",
            "gain_optimizer",
            "bag_recorder",
            "z_controller",
        ],
    )
    run.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
    run.add_argument("--namespace", default="tube", help="node namespace (default: tube)")
    run.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID)")
    run.epilog = "Anything from --ros-args on is passed to the node as ROS 2 arguments."
    handlers["run"] = _run

    for name, helptext in (
        ("sweep", "run a sweep on a running suite"),
        ("retune", "retune the gains of a running suite"),
    ):
        sub = commands.add_parser(name, help=helptext)
        sub.add_argument("--namespace", default="tube", help="suite namespace (tube)")
        sub.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID)")
        sub.add_argument("--duration", type=float, default=0.0, help="sweep length in s")
        sub.add_argument("--json", action="store_true", help="machine-readable output")
    commands.choices["sweep"].add_argument(
        "--command",
        dest="drive_command",
        action="store_true",
        help="drive the common command, not each section",
    )
    commands.choices["retune"].add_argument(
        "--modes", type=int, nargs="+", default=[2], help="modes to suppress (default: 2)"
    )
    commands.choices["retune"].add_argument(
        "--free", action="store_true", help="allow negative gains"
    )
    commands.choices["retune"].add_argument(
        "--objective",
        help="how the gains are chosen: stroke, robust or paper (default: the node's "
        "retune.objective)",
    )
    commands.choices["retune"].add_argument("--timeout", type=float, default=600.0)
    handlers["sweep"] = _sweep
    handlers["retune"] = _retune

    record = commands.add_parser("record", help="record the suite's topics (bag_recorder)")
    record.add_argument("bag", help="bag folder to create (or parent of per-sweep bags)")
    record.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    record.add_argument("--per-sweep", action="store_true", help="one bag per sweep")
    record.add_argument("--topics", nargs="+", help="topics (default: the sweep topics)")
    record.add_argument("--namespace", default="tube")
    record.add_argument("--domain-id", type=int)
    handlers["record"] = _record

    play = commands.add_parser("play", help="publish a bag back (bag_player)")
    play.add_argument("bag", help="bag folder")
    play.add_argument("--mode", choices=["timed", "respond"], default="timed")
    play.add_argument("--rate", type=float, default=1.0, help="pace factor (0: fastest)")
    play.add_argument("--start", type=float, default=0.0, help="start, s into the bag")
    play.add_argument("--end", type=float, default=0.0, help="end, s into the bag (0: all)")
    play.add_argument("--remap", nargs="+", help="rules from:=to")
    play.add_argument("--namespace", default="tube")
    play.add_argument("--domain-id", type=int)
    handlers["play"] = _play

    analyze = commands.add_parser("analyze", help="identify and tune from a recorded bag")
    analyze.add_argument("bag", help="rosbag2 folder (mcap or sqlite3)")
    analyze.add_argument("--sweep-id", type=int, help="sweep to analyse (default: the last)")
    analyze.add_argument("--out", help="folder for the figure")
    analyze.add_argument("--json", action="store_true", help="machine-readable output")
    analyze.add_argument(
        "--stroke-span-v",
        type=float,
        default=160.0,
        help="amplifier span the usable stroke is given for, in V (160: -30..130 V)",
    )
    handlers["analyze"] = _analyze

    reindex = commands.add_parser(
        "reindex", help="make a bag whose recorder was killed readable again"
    )
    reindex.add_argument("bag", help="rosbag2 folder without metadata.yaml (mcap or sqlite3)")
    reindex.add_argument("--json", action="store_true", help="machine-readable output")
    handlers["reindex"] = _reindex

    interfaces = commands.add_parser("interfaces", help="list messages and services")
    interfaces.add_argument("--json", action="store_true", help="machine-readable output")
    handlers["interfaces"] = _interfaces
    from .loop_cli import add_commands

    add_commands(commands, handlers)
    return parser, handlers


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``tube-modal``; returns the process exit code."""
    import warnings

    # Many small matrix products in node callbacks: one BLAS thread each is faster than a
    # pool contending with the other nodes for the cores. Set before numpy loads.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from .physics.scanner import ThinShellWarning
    from .runtime.memory import keep_freed_blocks

    keep_freed_blocks()  # the command owns its process: streamed blocks reuse freed memory

    warnings.filterwarnings("ignore", category=ThinShellWarning)  # reported as a note
    parser, handlers = _parser()
    items = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--ros-args" in items:
        cut = items.index("--ros-args")
        items, extra = items[:cut], items[cut:]
    args = parser.parse_args(items)
    args.ros_args = extra
    try:
        return handlers[args.command](args)
    except TubeModalError as exc:
        print(f"tube-modal {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

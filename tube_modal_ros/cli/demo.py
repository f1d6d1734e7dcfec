"""``tube-modal demo``: the main job (nodes, sweep, retune, z loop, report)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .common import domain_of, load_scanner, show_progress
from .retune import band_report, retune_lines
from .verb import VerbExtension


class DemoVerb(VerbExtension):
    """the main job: nodes, sweep, retune, report"""

    name = "demo"
    help = "the main job: nodes, sweep, retune, report"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
        parser.add_argument("--out", default="demo_out", help="folder for figures (demo_out)")
        parser.add_argument("--processes", action="store_true", help="one process per node")
        parser.add_argument("--domain-id", type=int, help="DDS domain (default: a private one)")
        parser.add_argument(
            "--force",
            action="store_true",
            help="start on --domain-id even where other nodes answer there",
        )
        parser.add_argument(
            "--instrument",
            choices=["simulated", "nidaqmx", "redpitaya"],
            default="simulated",
            help="simulated: plant_sim is the tube; nidaqmx: the amplifier and the sensor "
            "drive a virtual NI device that is the bench, through the real nidaqmx client; "
            "redpitaya: a virtual rack of three Red Pitaya boards, over their SCPI protocol "
            "through pyvisa, in frames",
        )
        parser.add_argument("--json", action="store_true", help="machine-readable output")

    def main(self, *, args: argparse.Namespace) -> int:
        return _demo(args)


def _lease(args: argparse.Namespace) -> Any:
    """The demo's domain: the one asked for, if nothing answers there, or a free one."""
    from ..runtime.domains import domain_in_use, lease_domain

    if args.domain_id is None:
        return lease_domain()
    domain = domain_of(args)
    # Nodes started with tube-modal run or ros2 run hold no lease: the probe finds them.
    busy = "" if args.force else domain_in_use(domain)
    if busy:
        message = f"{busy}; choose another --domain-id, leave it out for a free one, or --force"
        raise ConfigError(message)
    return lease_domain(domain, domain, probe=False)


def _run_suite(
    args: argparse.Namespace,
    params: str,
    domain: int,
    out: Path,
    say: Callable[..., None],
    address: str = "",
) -> tuple[Any, Any, dict[str, Any]]:
    """The suite on ``domain``: a per-section sweep, the retune, the z loop; the sweep's
    response, the retune's reply and the z loop's figures."""
    from ..runtime.interfaces import srv
    from ..suite import Suite, SuiteClient

    with Suite(
        params,
        domain_id=domain,
        processes=args.processes,
        record=out / "bags",
        zloop=True,
        scan_root=out,
        instrument=args.instrument,
        instrument_address=address,
    ) as suite:
        client = SuiteClient(domain_id=domain, context=None)
        if not args.json:
            client.on_progress = show_progress
        try:
            _, response = client.sweep(per_section=True)
            reply = client.call(
                "retune", srv.Retune.Request(suppress_modes=[2], positive=True), 600.0
            )
            zloop = _demo_zloop(client, out, say) if reply.success else {}
        finally:
            client.close()
        del suite
    return response, reply, zloop


def _demo(args: argparse.Namespace) -> int:
    import numpy as np

    from ..config import default_config
    from ..devices.bench import truth_from_file
    from ..identification.fit import modal_fit
    from ..physics.models import modal_model
    from ..report import disk_comparison, disk_comparison_lines, write_report

    scanner, path, _ = load_scanner(args.params_file)
    params = args.params_file or str(default_config("pt130"))
    lease = _lease(args)
    domain = lease.domain_id
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = (lambda *_: None) if args.json else print
    device: Any = None
    rack: Any = None
    instrument: dict[str, Any] = {"kind": args.instrument}
    address = ""
    try:
        if args.instrument == "nidaqmx":
            device = _virtual_daq(params)
            address = instrument["address"] = device[1]
            say(
                f"the tube is a virtual NI device on {device[1]} (NI's gRPC protocol; its "
                "analogue side is the bench): amplifier and sensor drive it through the real "
                "nidaqmx client, plant_sim does not run"
            )
        elif args.instrument == "redpitaya":
            rack = _virtual_rack(params)
            address = instrument["address"] = ",".join(rack.addresses)
            instrument["boards"] = len(rack.addresses)
            params = str(_frame_parameters(params, out))
            say(
                f"the tube is a virtual rack of {len(rack.addresses)} Red Pitaya boards on "
                f"{address} (their SCPI protocol; its analogue side is the bench): amplifier "
                "and sensor drive it through pyvisa in 16384-sample frames, with sweeps of "
                f"{FRAME_RESOLUTION_HZ} Hz lines (parameters in {params}), plant_sim does "
                "not run"
            )
        simulated = device is None and rack is None
        say(
            f"starting the {'five' if simulated else 'four'} nodes "
            f"({'one process each' if args.processes else 'one process'}, DDS domain "
            f"{domain}) for {scanner.name}"
        )
        response, reply, zloop = _run_suite(args, params, domain, out, say, address)
    finally:
        lease.release()
        if device is not None:
            device[0].stop(1.0).wait()
        if rack is not None:
            instrument["violations"] = list(rack.rack.violations)
            instrument["captures"] = rack.rack.captures
            rack.close()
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
        f"{_simulator(args.instrument)} simulated the "
        f"{truth.method} model with a {truth.piezo_spread:.0%} piezo "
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
        "instrument": instrument,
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
        "frf_sections": _section_errors(response.h[0], exact, good),
        "frf_max_error": float(np.abs(np.abs(ratio) - 1).max()),
        "frf_max_phase_error_deg": float(np.degrees(np.abs(np.angle(ratio))).max()),
        "retune_success": bool(reply.success),
        "retune_message": reply.message,
        "gains": list(reply.gains),
        "peak_before_db": list(reply.peak_before_db),
        "peak_after_db": list(reply.peak_after_db),
        "peak_change_db": change,
        "retune_objective": reply.objective,
        **band_report(reply),
        "disk_comparison": disks,
        "out": str(out),
        "figures": figures["figures"],
        "bags": sorted(str(p) for p in (out / "bags").glob("sweep_*")),
        "zloop": zloop,
    }
    (out / "demo.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print(result, reply, fit, model, truth, disk_lines)
    return 0 if reply.success else 1


FRAME_RESOLUTION_HZ = 488.28125  # 1 MS/s / 2048: eight periods in a 16384-sample frame
FRAME_AMPLITUDE_V = 3.0  # RMS per section at the amplifier input: room within +-10 V


def _section_errors(h: Any, exact: Any, good: Any) -> list[dict[str, float]]:
    """Per section, the relative complex error |H / H_exact - 1| over its good lines."""
    import numpy as np

    out = []
    for j in range(h.shape[0]):
        error = np.abs(h[j][good[j]] / exact[j][good[j]] - 1)
        out.append(
            {
                "lines": int(good[j].sum()),
                "median_error": float(np.median(error)) if error.size else float("nan"),
                "max_error": float(error.max()) if error.size else float("nan"),
            }
        )
    return out


def _simulator(kind: str) -> str:
    return {
        "simulated": "plant_sim",
        "nidaqmx": "The virtual NI device",
        "redpitaya": "The virtual Red Pitaya rack",
    }[kind]


def _frame_parameters(params: str, out: Path) -> Path:
    """``params`` with the identifier's sweeps fitted to the frames (a period that divides
    16384 samples, an amplitude the boards reach), written into ``out``."""
    import yaml

    tree = yaml.safe_load(Path(params).read_text(encoding="utf-8"))
    node = tree.setdefault("/**/frf_identifier", {}).setdefault("ros__parameters", {})
    sweep = node.setdefault("sweep", {})
    sweep["resolution_hz"] = FRAME_RESOLUTION_HZ
    sweep["amplitude_v"] = FRAME_AMPLITUDE_V
    path = out / "params_redpitaya.yaml"
    header = f"# {params} with the sweeps fitted to the Red Pitaya rack's frames\n"
    path.write_text(header + yaml.safe_dump(tree, sort_keys=False), encoding="utf-8")
    return path


def _virtual_rack(params: str) -> Any:
    """The virtual rack of three Red Pitaya boards of the bench of ``params`` on loopback."""
    try:
        from ..instruments.redpitaya_scpi import serve_rack
    except ImportError as exc:
        message = f"--instrument redpitaya needs pyvisa ({exc}): pip install pyvisa pyvisa-py"
        raise ConfigError(message) from None
    return serve_rack(params, boards=3)


def _virtual_daq(params: str) -> tuple[Any, str]:
    """The virtual NI device of the bench of ``params`` on loopback: its server, its address."""
    try:
        from ..instruments.nidaqmx_server import serve
        from ..instruments.virtual_nidaqmx import VirtualDaq
    except ImportError as exc:
        message = f"--instrument nidaqmx needs nidaqmx[grpc] ({exc}): pip install 'nidaqmx[grpc]'"
        raise ConfigError(message) from None
    server, port, _ = serve(VirtualDaq.for_parameters(params))
    return server, f"127.0.0.1:{port}"


def _print(
    result: dict[str, Any], reply: Any, fit: Any, model: Any, truth: Any, disk_lines: list[str]
) -> None:
    """What the demo prints (the README shows it)."""
    change = result["peak_change_db"]
    true_before, true_after = result["truth"]["mode_2_peak_db"]
    zloop, out = result["zloop"], result["out"]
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


def _demo_zloop(client: Any, out: Path, say: Callable[..., None]) -> dict[str, Any]:
    """The z loop on the retuned suite: design_z_loop from the retune's per-section sweep
    with the retuned gains in force, then a grating scan (images into ``out/scan``)."""
    from ..runtime.interfaces import srv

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
        f"{design.measured_mode2_loop_gain_db:.1f} dB; bound by "
        f"{design.binding.rsplit(' (', 1)[0]}",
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
        "binding": design.binding,
        "scan_state": int(scan.state),
        "scan_message": scan.message,
        "tracking_rms_m": scan.tracking_rms_m,
        "lines": lines,
    }

"""``z_controller`` node: the z loop, designed from the measurement, and raster imaging.

The loop itself runs here, sample by sample, the way an FPGA owns its ADC and DAC: a
:class:`~..zloop.loop.ZLoop` on the bench that ``bench.params_file`` describes (the same
plant_sim, amplifier and sensor parameters the suite's nodes run; default the package's
``config/pt130.yaml``). The graph configures and supervises it:

- subscribes the latched ``section_gains`` (the gains in force) and ``frequency_response``
  (it keeps the last per-section measurement of frf_identifier: the sections' responses do
  not depend on the gains, which the design combines them with);
- ``design_z_loop``: a controller of the asked structure for the measured plant with those
  gains, at the ``design.*`` margins; measured on the bench by closed-loop sweeps; applied
  on request. The gains and the measurement are taken once, when the design starts: a
  design whose gains or measurement changed before it ends is refused, and so is a
  controller whose margins *measured on the bench* miss a bound (named with both values);
- ``run_scan`` starts a raster scan in a worker thread: each line on ``scan_line``, the
  height image so far on ``scan_image`` (``sensor_msgs/Image``, 32FC1, metres; at most once
  a second, and at the end), progress with the tracking figures so far on ``scan_status``;
  ``abort_scan`` cancels (the tube is retracted), so does stopping the node, each within a
  chunk of the loop (33 ms of scanning). A change of the gains in force under a scan stops
  it (FAILED, retracted, the reason in its status). A scan is bounded before it starts
  (pixels, samples per line, duration: :meth:`..zloop.scan.ScanSettings.check_budget`), its
  sample file is read only under ``scan.sample_root`` and its images are written only under
  ``scan.out_root`` (both default to the node's working directory), checked before it runs;
  scan ids count on from the start time in seconds, so they do not repeat across restarts;
- ``section_gains`` and ``frequency_response`` from more than the suite's one writer are
  refused (as frf_identifier and gain_optimizer refuse a second writer), and neither a
  design nor a scan starts on gains that are on trial;
- ``/diagnostics``: the loop's counters (command at a limit, integrator held, amplifier
  clipped, slew limited, contact lost, sensor saturated) and the state.
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..config import default_config
from ..errors import ConfigError, InterfaceError, TubeModalError, TuningError
from ..messages.convert import frequency_response_from_msg
from ..runtime import api
from ..runtime.interfaces import action, msg, sensor_msgs, srv
from ..zloop.controller import STRUCTURES
from ..zloop.design import (
    Design,
    DesignBounds,
    PlantVariants,
    design_controller,
    plant_variants,
)
from ..zloop.export import MAX_BITS, MIN_BITS, dump_export, export_controller
from ..zloop.files import out_folder, sample_under
from ..zloop.loop import ZLoop
from ..zloop.measure import closed_loop_sweep
from ..zloop.scan import LineResult, ScanSettings, raster_scan, save_gwy, save_png
from ..zloop.study import LOOP_FIT_ORDERS
from .common import (
    SuiteNode,
    declare,
    extra_writers,
    main_for,
    serve_action,
    setter,
)
from .z_scans import STATE_NAMES, LatestPublisher, ScanOutputs, figures_into, same_gains

__all__ = ["ZControllerNode", "main"]

IMAGE_PERIOD_S = 1.0  # scan_image at most this often (and once at the end)
ABORT_WAIT_S = 5.0  # abort_scan waits this long for the scan to end and says what happened
STOP_WAIT_S = 10.0


def _bench(params_file: str) -> Any:
    from ..devices.bench import truth_from_file
    from ..physics.scanner import Scanner

    path = Path(params_file)
    if not path.is_file():
        message = f"bench.params_file {params_file!r} does not exist"
        raise ConfigError(message)
    scanner = Scanner.from_file(path)
    truth = truth_from_file(path)
    return truth.bench(scanner, truth.model(scanner))


class ZControllerNode(SuiteNode, ScanOutputs):
    """The z loop and imaging as a ROS 2 node."""

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("z_controller", "z_controller", namespace=namespace, context=context)
        params_file = declare(
            self,
            "bench.params_file",
            str(default_config("pt130")),
            "parameter file whose plant_sim, amplifier and sensor sections the loop's bench is",
            read_only=True,
        )
        self.structure = declare(
            self,
            "controller.structure",
            "I+notch",
            f"structure design_z_loop uses when the request names none: {', '.join(STRUCTURES)}",
            apply=setter(self, "structure", self._check_structure),
        )
        self.delay_samples = declare(
            self,
            "controller.delay_samples",
            1,
            "computation delay of the loop, in samples",
            low=1,
            high=1000,
            read_only=True,
        )
        self.bounds = DesignBounds()
        for name, default, low, high, text in (
            ("gain_margin_db", 6.0, 0.1, 40.0, "least gain margin of a design, in dB"),
            ("phase_margin_deg", 45.0, 1.0, 89.0, "least phase margin of a design, in deg"),
            ("modulus_margin", 0.5, 0.01, 0.99, "least distance of the loop gain from -1"),
            ("shift", 0.01, 0.0, 0.1, "relative shift of the fitted modes a design must hold"),
        ):
            value = declare(
                self,
                f"design.{name}",
                default,
                text,
                low=low,
                high=high,
                apply=self._bound_setter(name),
            )
            self.bounds = DesignBounds(**{**self.bounds.__dict__, name: float(value)})
        self.setpoint_nm = declare(
            self,
            "scan.setpoint_nm",
            10.0,
            "deflection setpoint when a scan names none, in nm",
            low=0.1,
            high=500.0,
            apply=setter(self, "setpoint_nm"),
        )
        roots = {}
        for name, text in (
            ("out_root", "folder under which run_scan writes images ('' the working directory)"),
            ("sample_root", "folder from which run_scan reads sample files ('' the same)"),
        ):
            value = declare(self, f"scan.{name}", "", text, read_only=True)
            roots[name] = Path(str(value) or os.getcwd()).resolve()
        self.out_root, self.sample_root = roots["out_root"], roots["sample_root"]
        self.bench = _bench(str(params_file))
        self.gains = np.ones(self.bench.n_inputs)
        self.gains_source = "default"
        self.response: Any = None  # the last per-section measurement
        self.response_sweep = 0
        self.design: Design | None = None
        self.design_gains: np.ndarray | None = None
        self.loop: ZLoop | None = None
        self.scan_id = 0
        self.stop_reason = ""  # why the running scan was stopped, if not by a cancel
        self.scan_thread: threading.Thread | None = None
        self.cancel = threading.Event()
        self.lock = threading.Lock()
        self.state = "idle"
        self.group = api.ReentrantCallbackGroup()
        self.lines = self.create_publisher(msg.ScanLine, "scan_line", 50)
        self.status = self.create_publisher(msg.ScanStatus, "scan_status", 50)
        self.image = (
            self.create_publisher(sensor_msgs.Image, "scan_image", 5)
            if sensor_msgs is not None
            else None
        )
        if self.image is None:
            self.get_logger().warning("sensor_msgs is not installed: no scan_image topic")
        self.images = LatestPublisher(
            lambda item: self._image(item[0].copy(), item[1]), IMAGE_PERIOD_S, "scan_image"
        )
        self.create_subscription(msg.SectionGains, "section_gains", self.on_gains, api.LATCHED)
        self.create_subscription(
            msg.FrequencyResponse, "frequency_response", self.on_response, api.LATCHED
        )
        self.create_service(
            srv.DesignZLoop, "design_z_loop", self.on_design, callback_group=self.group
        )
        self.create_service(srv.RunScan, "run_scan", self.on_run_scan, callback_group=self.group)
        self.create_service(
            srv.AbortScan, "abort_scan", self.on_abort_scan, callback_group=self.group
        )
        self.scan_states: dict[int, Any] = {}  # scan id: its last status (the last 16)
        self.scan_changed = threading.Condition()
        self.scan_action = serve_action(
            self, action.Scan, "scan", self.execute_scan, self.group, self.on_scan_goal
        )
        self.create_timer(1.0, self.publish_health)

    # parameters --------------------------------------------------------------------------
    @staticmethod
    def _check_structure(value: Any) -> None:
        if value not in STRUCTURES:
            message = f"structure {value!r} is not one of {', '.join(STRUCTURES)}"
            raise TuningError(message)

    def _bound_setter(self, name: str) -> Any:
        def apply(value: Any) -> Any:
            bounds = DesignBounds(**{**self.bounds.__dict__, name: float(value)})
            return lambda: setattr(self, "bounds", bounds)

        return apply

    # inputs ------------------------------------------------------------------------------
    def on_gains(self, message: Any) -> None:
        mixed = extra_writers(self, "section_gains")
        if mixed:
            self.health.reject("section_gains", InterfaceError(mixed))
            return
        gains = np.asarray(message.gains, dtype=float)
        self.bench.amplifier.check_gains(gains)
        with self.lock:
            self.gains = gains
            self.gains_source = str(message.source)
            designed = self.design_gains
            if (
                self.state == "scanning"
                and designed is not None
                and not same_gains(designed, gains)
            ):
                self.stop_reason = (
                    f"the section gains in force changed under the scan "
                    f"({np.round(designed, 4).tolist()} -> {np.round(gains, 4).tolist()}, "
                    f"{self.gains_source}): stopped; call design_z_loop for the new gains"
                )
                self.cancel.set()

    def on_response(self, message: Any) -> None:
        mixed = extra_writers(self, "frequency_response")
        if mixed:
            self.health.reject("frequency_response", InterfaceError(mixed))
            return
        response = frequency_response_from_msg(message)
        if response.h.shape[1] == self.gains.size:  # per section: what a design needs
            with self.lock:
                self.response = response
                self.response_sweep = int(message.sweep_id)

    def _check_gains_usable(self) -> None:
        """Refuse work on gains on trial (holding ``self.lock``)."""
        if self.gains_source.endswith("(on trial)"):
            message = (
                f"the amplifier's gains are on trial ({self.gains_source}): call again once "
                "they are confirmed or restored"
            )
            raise TuningError(message)

    # design ------------------------------------------------------------------------------
    def on_design(self, request: Any, response: Any) -> Any:
        structure = request.structure or self.structure
        try:
            self._check_structure(structure)
            bits = int(request.export_bits)
            if bits and not request.export_sections:
                message = f"export_bits {bits} needs export_sections: true"
                raise TuningError(message)
            if bits and not MIN_BITS <= bits <= MAX_BITS:
                message = (
                    f"export_bits must be 0 (float64) or in [{MIN_BITS}, {MAX_BITS}], got {bits}"
                )
                raise TuningError(message)
            with self.lock:
                if self.state != "idle":
                    message = (
                        "a scan is running: cancel it (abort_scan) or wait for it to end"
                        if self.state == "scanning"
                        else "a design is running: wait for it to end"
                    )
                    raise TuningError(message)
                if self.response is None:
                    message = (
                        "no per-section measurement yet: run a per-section sweep (run_sweep) first"
                    )
                    raise TuningError(message)
                self._check_gains_usable()
                # one plant for the whole design: what is in force now
                gains, measurement, bounds = self.gains.copy(), self.response, self.bounds
                self.state = "designing"
            try:
                design, measured, variants = self._design(structure, gains, measurement, bounds)
                figures_into(response, design, measured)
                response.binding = design.binding
                if request.export_sections:
                    response.export_yaml = dump_export(
                        export_controller(design, variants, bits=bits)
                    )
                short = measured.short_of(
                    bounds.gain_margin_db, bounds.phase_margin_deg, bounds.modulus_margin
                )
                if short:
                    message = (
                        f"{design.controller.describe()}: measured on the bench, {short} "
                        f"(bounds design.*); not applied"
                    )
                    raise TuningError(message)
                with self.lock:
                    if not same_gains(self.gains, gains) or self.response is not measurement:
                        message = (
                            "the section gains or the measurement changed during the design ("
                            f"{np.round(gains, 4).tolist()} -> {np.round(self.gains, 4).tolist()}"
                            f", sweep {self.response_sweep}): not applied; call design_z_loop "
                            "again"
                        )
                        raise TuningError(message)
                    if request.apply:
                        self.design = design
                        self.design_gains = gains
                        self.bench.reset()
                        self.loop = ZLoop(self.bench, gains, design.controller, contact=True)
            finally:
                with self.lock:
                    self.state = "idle"
        except TubeModalError as error:
            response.success = False
            response.message = str(error)
            self.health.last_error = f"design_z_loop: {error}"
            self.get_logger().warning(f"design_z_loop refused: {error}")
            return response
        m = measured
        applied = "applied" if request.apply else "not applied"
        response.success = True
        response.message = (
            "; ".join(design.lines())
            + f"; measured: crossover {m.crossover_hz / 1e3:.2f} kHz, {m.margins_text()} "
            f"({applied})"
        )
        self.get_logger().info(f"design_z_loop: {response.message}")
        return response

    def _design(
        self, structure: str, gains: np.ndarray, response: Any, bounds: DesignBounds
    ) -> tuple[Design, Any, PlantVariants]:
        from ..identification.fit import modal_fit

        fit = modal_fit(response, 2, orders=LOOP_FIT_ORDERS)
        band = (float(response.frequency_hz.min()), float(response.frequency_hz.max()))
        variants = plant_variants(fit, gains, band, bounds.shift)
        design = design_controller(
            fit,
            gains,
            band,
            structure,
            bounds=bounds,
            sample_rate_hz=self.bench.sample_rate_hz,
            delay_samples=int(self.delay_samples),
            variants=variants,
        )
        self.bench.reset()
        loop = ZLoop(self.bench, gains, design.controller)
        loop.run(samples=50_000)
        mode2 = fit.modes[1].natural_frequency_hz if len(fit.modes) > 1 else math.nan
        measured = closed_loop_sweep(loop, mode2_hz=mode2).figures
        self.bench.reset()
        return design, measured, variants

    # scans -------------------------------------------------------------------------------
    def _plan(self, request: Any) -> tuple[Any, ScanSettings, Path | None]:
        """What a scan request asks for, every bound and path checked; nothing started
        (call holding ``self.lock``)."""
        if self.state != "idle":
            message = (
                f"scan {self.scan_id} is running: abort_scan it first"
                if self.state == "scanning"
                else "a design is running: wait for it to end"
            )
            raise TuningError(message)
        if self.loop is None or self.design is None:
            message = "no z controller: call design_z_loop with apply: true first"
            raise TuningError(message)
        self._check_gains_usable()
        if self.design_gains is not None and not same_gains(self.design_gains, self.gains):
            message = (
                f"the section gains changed since the controller was designed "
                f"({np.round(self.design_gains, 3).tolist()} -> "
                f"{np.round(self.gains, 3).tolist()}): call design_z_loop again"
            )
            raise TuningError(message)
        settings = ScanSettings(
            pixels=int(request.pixels) or 256,
            lines=int(request.lines) or 256,
            line_rate_hz=float(request.line_rate_hz) or 10.0,
            setpoint_m=(float(request.setpoint_nm) or float(self.setpoint_nm)) * 1e-9,
        )
        settings.check_budget(self.bench.sample_rate_hz)
        folder = out_folder(request.out_dir, self.out_root) if request.out_dir else None
        sample = sample_under(request.sample or "grating", self.sample_root)
        return sample, settings, folder

    def on_scan_goal(self, goal: Any) -> Any:
        """A scan goal that cannot run is rejected, not accepted and then aborted."""
        try:
            with self.lock:
                self._plan(goal)
        except TubeModalError as error:
            self.get_logger().warning(f"scan goal rejected: {error}")
            return api.GoalResponse.REJECT
        return api.GoalResponse.ACCEPT

    def on_run_scan(self, request: Any, response: Any) -> Any:
        try:
            with self.lock:
                sample, settings, folder = self._plan(request)
                assert self.design is not None
                # ids from the start time: a restarted node never reuses one
                self.scan_id = max(self.scan_id + 1, int(time.time()))
                self.state = "scanning"
                self.stop_reason = ""
                self.cancel.clear()
                self.bench.reset()
                self.loop = ZLoop(self.bench, self.gains, self.design.controller, contact=True)
                scan_id = self.scan_id
                thread = threading.Thread(
                    target=self._scan,
                    args=(scan_id, sample, settings, folder),
                    name=f"scan-{scan_id}",
                    daemon=True,
                )
                self.scan_thread = thread
            thread.start()
        except TubeModalError as error:
            response.success = False
            response.message = str(error)
            self.get_logger().warning(f"run_scan refused: {error}")
            return response
        response.success = True
        response.scan_id = scan_id
        response.message = (
            f"scan {scan_id}: {sample.name}, {settings.lines} lines of {settings.pixels} px at "
            f"{settings.line_rate_hz:g} lines/s"
        )
        return response

    def _scan(
        self, scan_id: int, sample: Any, settings: ScanSettings, folder: Path | None
    ) -> None:
        assert self.loop is not None and self.design is not None
        loop = self.loop
        static = float((self.gains @ self.bench.frequency_response([100.0])[0]).real[0])
        image = np.full((settings.lines, settings.pixels), np.nan, dtype=np.float32)
        self._status(scan_id, msg.ScanStatus.RUNNING, 0, settings, sample.name, "approach")

        def on_line(line: LineResult) -> None:
            self._line(scan_id, line, settings, sample)
            image[line.index] = line.height_trace
            self.images.offer((image, sample))  # published from its own thread
            tracking = (line.tracking_rms_m, line.tracking_max_m)
            self._status(
                scan_id,
                msg.ScanStatus.RUNNING,
                line.index + 1,
                settings,
                sample.name,
                "",
                tracking,
            )

        try:
            result = raster_scan(
                loop,
                sample,
                settings,
                static,
                on_line=on_line,
                should_stop=lambda: self.cancel.is_set() or self.stopping.is_set(),
            )
            self.images.offer((image, sample), final=True)
            for key, value in result.counters.items():
                self.health.count(key, value)
            if folder is not None:
                save_png(result, folder / "scan.png")
                save_gwy(result, folder / "scan.gwy")
            stopped = result.cancelled and bool(self.stop_reason)
            state = msg.ScanStatus.DONE
            if result.cancelled:
                state = msg.ScanStatus.FAILED if stopped else msg.ScanStatus.CANCELLED
            events = ([self.stop_reason] if stopped else []) + result.events[:3]
            text = result.summary() + "".join(f"; {e}" for e in events)
            if result.cancelled:
                text += f"; retracted to z = {result.retracted_z_m * 1e9:.0f} nm"
            self._status(scan_id, state, result.lines_done, settings, sample.name, text, result)
            if stopped:
                self.health.reject(f"scan {scan_id}", TuningError(self.stop_reason))
            self.get_logger().info(f"scan {scan_id}: {text}")
        except Exception as error:  # a fault in the scan: reported, the node goes on
            self.health.fault(f"scan {scan_id}", error)
            self._status(
                scan_id,
                msg.ScanStatus.FAILED,
                0,
                settings,
                sample.name,
                f"{type(error).__name__}: {error}",
            )
        finally:
            with self.lock:
                self.state = "idle"

    def on_abort_scan(self, request: Any, response: Any) -> Any:
        with self.lock:
            running = self.state == "scanning"
            wanted = int(request.scan_id)
            if not running or (wanted and wanted != self.scan_id):
                response.success = False
                response.message = (
                    f"scan {wanted} is not running" if wanted else "no scan is running"
                )
                return response
            self.cancel.set()
            thread, scan_id = self.scan_thread, self.scan_id
        if thread is not None:
            thread.join(timeout=ABORT_WAIT_S)
        status = self.scan_states.get(scan_id)
        if (thread is not None and thread.is_alive()) or status is None:
            response.success = False
            response.message = (
                f"scan {scan_id}: cancel asked, but the scan has not ended within "
                f"{ABORT_WAIT_S:g} s; watch scan_status for its end"
            )
            return response
        retracted = math.isfinite(status.retracted_z_m)
        response.success = status.state == msg.ScanStatus.CANCELLED
        response.message = f"scan {scan_id} ended {STATE_NAMES.get(status.state, '?')} after " + (
            f"{status.lines_done} lines; "
            + (
                f"the tube was retracted to z = {status.retracted_z_m * 1e9:.0f} nm"
                if retracted
                else "the tube was not retracted"
            )
        )
        return response

    def on_stop(self) -> None:
        self.cancel.set()
        thread = self.scan_thread
        if thread is not None and thread.is_alive():
            thread.join(timeout=STOP_WAIT_S)  # the scan retracts the tube before it ends
        self.images.close()

    def publish_health(self) -> None:
        loop = self.loop
        if loop is not None:
            for key, value in loop.counters.as_dict().items():
                self.health.values[key] = value
            self.health.values["integrator_v"] = round(loop.integrator_v, 3)
        self.health.values["state"] = self.state
        self.health.values["controller"] = (
            self.design.controller.describe() if self.design else "none"
        )
        self.health.values["gains_source"] = self.gains_source
        if self.image is None:
            self.health.values["scan_image"] = "absent: sensor_msgs is not installed"
        self.health.publish()


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``z_controller`` executable."""
    return main_for(ZControllerNode, args)

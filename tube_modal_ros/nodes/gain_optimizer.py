"""``gain_optimizer`` node: modal actuation from measured or model responses; ``retune``.

Subscribes ``frequency_response`` and ``sweep_status``; serves ``optimize_gains`` (from the
latest per-section measurement or from the model, optionally applied with the amplifier's
``set_gains``) and ``retune``: a sweep of the current drive, a per-section sweep, the
optimisation, ``set_gains``, and a verifying sweep. Long calls run in a reentrant callback
group while the subscriptions and client replies keep being served.

A retune applies its gains on trial (``set_gains`` with ``trial_s`` = ``retune.trial_s``),
renews the trial while it verifies them, and confirms them only once verified; a failure
restores (and confirms) the gains that were in force. A retune that dies on the way (SIGKILL)
leaves the amplifier to return to its last confirmed gains when the trial runs out, and a retune
asked for while the amplifier's gains are on trial is refused until then.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from ..errors import CancelledError, InterfaceError, TubeModalError, TuningError
from ..identification.frf import FrequencyResponse
from ..physics.models import modal_model
from ..runtime import api
from ..runtime.interfaces import action, msg, srv
from ..tuning.gains import PAPER_CASES, TuningCase, optimize_gains, suppression_summary
from ..tuning.retune import RobustSettings, gains_from_measurement, run_retune
from .common import (
    SuiteNode,
    copy_fields,
    end_goal,
    extra_writers,
    main_for,
    scanner_parameters,
    serve_action,
    wait_for,
)
from .retune_parameters import check_objective, declare_retune_parameters
from .sweep_client import SweepClient

__all__ = ["GainOptimizerNode", "main"]

_MAX_MODE = 30
_BUSY = "busy: a retune or an applying optimize_gains is running; call again when it has ended"


GAINS_WAIT_S = 2.0
"""How long a retune waits for the amplifier's gains in force before it goes on without."""


class GainOptimizerNode(SuiteNode):
    """Gain optimisation and retuning as a ROS 2 node."""

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("gain_optimizer", "gain_optimizer", namespace=namespace, context=context)
        self.scanner = scanner_parameters(self)
        declare_retune_parameters(self)
        self.calls = api.ReentrantCallbackGroup()
        self.events = api.ReentrantCallbackGroup()
        # One operation that changes the amplifier at a time; others are refused as busy.
        self.busy = threading.Lock()
        self.gains_in_force: np.ndarray | None = None
        self.gains_known = threading.Event()  # the amplifier's latched gains arrived
        self.gains_source = ""
        self.latest_per_section: FrequencyResponse | None = None
        self.model: Any = None
        self.sweeps = SweepClient(self, self.events, self._keep_per_section)
        self.create_subscription(
            msg.SectionGains,
            "section_gains",
            self.on_gains,
            api.LATCHED,
            callback_group=self.events,
        )
        self.set_gains = self.create_client(srv.SetGains, "set_gains", callback_group=self.events)
        self.create_service(
            srv.OptimizeGains,
            "optimize_gains",
            self.on_optimize,
            callback_group=self.calls,
        )
        self.create_service(srv.Retune, "retune", self.on_retune, callback_group=self.calls)
        self.progress: _Progress | None = None  # of the retune action running now
        self.retune_action = serve_action(
            self, action.Retune, "retune", self.execute_retune, self.calls, self._retune_goal
        )
        self.create_timer(1.0, self.health.publish)
        self.refuse_unknown("retune.")

    # events -----------------------------------------------------------------------------
    def _keep_per_section(self, response: FrequencyResponse) -> None:
        """The latest per-section measurement (called holding the sweeps' lock)."""
        if len(response.inputs) == self.scanner.n_channels:
            self.latest_per_section = response

    def on_gains(self, message: Any) -> None:
        """The gains the amplifier has in force (to restore them if a retune fails); a
        second writer of section_gains is refused, as of every input."""
        mixed = extra_writers(self, "section_gains")
        if mixed:
            self.health.reject("section_gains", InterfaceError(mixed))
            return
        self.gains_in_force = np.asarray(message.gains, dtype=float)
        self.gains_source = str(message.source)
        self.gains_known.set()

    def on_stop(self) -> None:
        """Wake the sweeps being waited for; they end at once."""
        self.sweeps.wake()

    # helpers ----------------------------------------------------------------------------
    def _sweep(self, per_section: bool, duration_s: float = 0.0) -> tuple[int, FrequencyResponse]:
        return self.sweeps.sweep(per_section, duration_s, self.progress)

    def _apply(self, gains: np.ndarray, source: str, trial_s: float = 0.0, token: str = "") -> str:
        """``set_gains``; returns the trial's token (give it to renew or confirm the trial)."""
        if not self.set_gains.wait_for_service(timeout_sec=self.service_timeout):
            message = "set_gains is not available"
            raise InterfaceError(message)
        request = srv.SetGains.Request(
            gains=gains.tolist(), source=source, trial_s=trial_s, trial_token=token
        )
        reply = wait_for(
            self.set_gains.call_async(request),
            self.service_timeout,
            "set_gains",
            self.stopping,
        )
        if not reply.success:
            message = f"set_gains refused: {reply.message}"
            raise InterfaceError(message)
        return str(reply.trial_token)

    # services ---------------------------------------------------------------------------
    @staticmethod
    def _suppressed(modes: Any) -> tuple[int, ...]:
        """The modes to suppress of a request: 1-based, 2 to 30 (mode 1 is the one kept)."""
        chosen = tuple(int(m) for m in modes) or (2,)
        bad = [m for m in chosen if not 2 <= m <= _MAX_MODE]
        if bad:
            message = (
                f"suppress_modes {list(chosen)}: modes are numbered from 1 and mode 1 is the "
                f"one kept; suppress modes 2 to {_MAX_MODE} (got {bad[0]})"
            )
            raise TuningError(message)
        return chosen

    def _exclusive(self) -> bool:
        if self.busy.acquire(blocking=False):
            return True
        self.health.count("busy_refusals")
        return False

    def on_optimize(self, request: Any, response: Any) -> Any:
        """Optimise from the latest measurement or from the model; apply if asked."""
        sources = (
            srv.OptimizeGains.Request.SOURCE_MEASURED,
            srv.OptimizeGains.Request.SOURCE_MODEL,
        )
        if request.apply and not self._exclusive():
            response.success = False
            response.message = _BUSY
            return response
        try:
            if request.source not in sources:
                message = f"source must be 0 (measured) or 1 (model), got {request.source}"
                raise InterfaceError(message)
            if request.case_number and request.case_number not in PAPER_CASES:
                message = f"case_number must be 0 to 4, got {request.case_number}"
                raise InterfaceError(message)
            suppress = self._suppressed(request.suppress_modes)
            if request.source == srv.OptimizeGains.Request.SOURCE_MODEL:
                if self.model is None:
                    self.model = modal_model(self.scanner, n_modes=30, channels=True)
                case = (
                    PAPER_CASES[request.case_number]
                    if request.case_number
                    else TuningCase("request", (1,), suppress, bool(request.positive))
                )
                result = optimize_gains(
                    self.model.frequency_response, self.model.natural_frequency_hz, case
                )
            else:
                with self.sweeps.lock:
                    measured = self.latest_per_section
                if measured is None:
                    message = "no per-section frequency_response received yet"
                    raise InterfaceError(message)
                result = gains_from_measurement(
                    measured, suppress, positive=bool(request.positive)
                )
                case = TuningCase("measured", (1,), suppress, bool(request.positive))
            if request.apply:
                self._apply(result.section_gains, "optimize_gains")
        except TubeModalError as exc:
            response.success = False
            response.message = str(exc)
            return response
        finally:
            if request.apply:
                self.busy.release()
        response.success = True
        response.message = ("applied" if request.apply else "computed") + (
            f"; {suppression_summary(case, result)}"
        )
        response.gains = result.section_gains.tolist()
        response.normalized_gains = result.normalized.tolist()
        response.residual = result.residual
        response.natural_frequency = result.frequency_hz.tolist()
        response.peak_change_db = result.peak_change_db.tolist()
        return response

    def on_retune(self, request: Any, response: Any) -> Any:
        """Sweep, optimise, apply, verify; a failure after the gains changed restores them."""
        if not self._exclusive():
            response.success = False
            response.message = _BUSY
            return response
        try:
            return self._retune(request, response)
        finally:
            self.busy.release()

    def _retune(self, request: Any, response: Any) -> Any:
        # Called at once after start, the amplifier's latched gains may still be on their
        # way: wait for them a little (they are what a failed retune puts back).
        self.gains_known.wait(GAINS_WAIT_S)
        if self.gains_source.endswith("(on trial)"):
            response.success = False
            response.message = (
                f"the amplifier's gains are on trial ({self.gains_source}); it returns to its "
                "confirmed gains when the trial ends: call again then"
            )
            return response
        objective = getattr(request, "objective", "") or self.objective
        try:
            check_objective(objective)
        except TuningError as exc:
            response.success = False
            response.message = str(exc)
            return response
        applied = False
        previous = None if self.gains_in_force is None else self.gains_in_force.copy()
        trial = _Trial(self)

        def apply(gains: np.ndarray) -> None:
            nonlocal applied
            if self.progress is not None and self.progress.cancel_requested():
                message = "cancelled before the new gains were applied"
                raise CancelledError(message)
            trial.start(gains)
            applied = True

        try:
            try:
                outcome = run_retune(
                    lambda per_section: self._sweep(per_section, request.duration_s),
                    apply,
                    self._suppressed(request.suppress_modes),
                    positive=bool(request.positive),
                    objective=objective,
                    margin_db=self.margin_db,
                    max_mode1_shift=self.max_mode1_shift,
                    min_static_ratio=self.min_static_ratio,
                    robust=RobustSettings(
                        float(self.robust_width),
                        float(self.robust_depth_db),
                        float(self.robust_negative_gain),
                    ),
                    report=None if self.progress is None else self.progress.stage,
                )
            finally:
                trial.stop()
        except TubeModalError as exc:
            response.success = False
            response.message = str(exc)
            if applied and previous is not None:
                response.message += self._restore(previous, trial.token)
            return response
        if outcome.check.ok and trial.ended:
            self.health.count("retunes_undone")
            response.success = False
            response.message = (
                "verification failed: the amplifier ended the trial of the new gains before "
                f"they were verified ({trial.ended})"
            )
            return response
        if outcome.check.ok:
            try:
                self._apply(outcome.gains, "retune", token=trial.token)  # confirmed: verified
            except TubeModalError as exc:
                response.success = False
                response.message = f"confirming the verified gains failed: {exc}"
                return response
        before, after, check = outcome.before, outcome.after, outcome.check
        response.gains = outcome.gains.tolist()
        response.natural_frequency = before.natural_frequency_hz.tolist()
        response.natural_frequency_after = after.natural_frequency_hz.tolist()
        response.peak_before_db = before.peak_db.tolist()
        response.peak_after_db = after.peak_db.tolist()
        response.peak_before_std_db = before.peak_std_db.tolist()
        response.peak_after_std_db = after.peak_std_db.tolist()
        response.sweep_before = outcome.sweep_before
        response.sweep_after = outcome.sweep_after
        self._report(outcome, previous, response)
        response.success = check.ok
        robust = outcome.robust
        if robust is not None:
            response.robust_width = robust.width
            response.robust_depth_db = robust.depth_db
        if check.ok:
            response.message = check.reason
            if robust is not None:
                response.message += (
                    f"; robust: the response within {robust.width:.1%} of the suppressed "
                    f"mode(s) designed {robust.depth_db:g} dB down"
                )
            return response
        self.health.count("retunes_undone")
        response.message = f"verification failed: {check.reason}"
        if previous is not None:
            response.message += self._restore(previous, trial.token)
        else:
            response.message += "; no earlier gains known to restore"
        return response

    def _retune_goal(self, goal: Any) -> Any:
        """Accept a retune goal unless another retune or applying optimisation runs."""
        if self.busy.locked():
            self.get_logger().warn(f"retune goal rejected: {_BUSY}")
            self.health.count("busy_refusals")
            return api.GoalResponse.REJECT
        return api.GoalResponse.ACCEPT

    def execute_retune(self, handle: Any) -> Any:
        """The ``retune`` action: the service's retune with feedback; a cancel aborts the
        running sweep and puts back the gains that were in force."""
        if not self._exclusive():
            handle.abort()
            return action.Retune.Result(success=False, message=_BUSY)
        self.progress = _Progress(handle)
        self.gains_known.wait(GAINS_WAIT_S)
        previous = None if self.gains_in_force is None else self.gains_in_force.copy()
        try:
            response = self._retune(
                copy_fields(handle.request, srv.Retune.Request()), srv.Retune.Response()
            )
            if handle.is_cancel_requested and response.success and previous is not None:
                # cancelled after its last check: what it changed is undone all the same
                response.success = False
                response.message = "cancelled after the verification" + self._restore(previous)
        finally:
            self.progress = None
            self.busy.release()
        return end_goal(handle, copy_fields(response, action.Retune.Result()), cancelled=True)

    def _report(self, outcome: Any, previous: np.ndarray | None, response: Any) -> None:
        """The band check, static gain and stroke, trade-off and drift of a retune."""
        check = outcome.check
        response.objective = outcome.objective
        response.level_db = float(check.level_db)
        response.worst_mode = int(check.worst_mode)
        response.worst_peak_db = float(check.worst_peak_db)
        drive_before = previous if previous is not None else np.ones(len(outcome.gains))
        for when, peaks, drive in (
            ("before", outcome.before, drive_before),
            ("after", outcome.after, outcome.gains),
        ):
            top = float(np.abs(drive).max()) or 1.0
            per_volt = peaks.static / top  # per volt on the most driven channel
            setattr(response, f"static_{when}_nm_per_v", per_volt * 1e9)
            setattr(response, f"stroke_{when}_um", per_volt * self.stroke_span_v * 1e6)
        response.tradeoff_margin_db = [float(m) for m, _ in outcome.tradeoff]
        response.tradeoff_static_ratio = [
            math.nan if r is None else float(r) for _, r in outcome.tradeoff
        ]
        response.drift_shift = [float(x) for x in outcome.drift_shifts]
        response.drift_suppression_db = [float(x) for x in outcome.drift_db]
        response.drift_damping = [float(x) for x in outcome.drift_damping]
        response.drift_damping_db = [float(x) for x in outcome.drift_damping_db]

    def _restore(self, gains: np.ndarray, token: str = "") -> str:
        try:
            self._apply(gains, "retune restore", token=token)
        except TubeModalError as exc:
            return f"; restoring the previous gains failed too: {exc}"
        return "; the previous gains are restored"


class _Progress:
    """Feedback of a retune action: the stage, the sweep running, the figures so far."""

    # stage: (fraction of the retune done when it starts, its share)
    SHARES = {
        "sweep_before": (0.0, 0.3),
        "sweep_sections": (0.3, 0.4),
        "optimise": (0.7, 0.05),
        "apply": (0.75, 0.0),
        "verify": (0.75, 0.25),
        "check": (1.0, 0.0),
    }

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        self.feedback = action.Retune.Feedback(mode2_before_db=math.nan, mode2_after_db=math.nan)
        self.sweeps = 0

    def cancel_requested(self) -> bool:
        return bool(self.handle.is_cancel_requested)

    def _publish(self, stage: str, within: float = 0.0, message: str = "") -> None:
        start, share = self.SHARES[stage]
        self.feedback.stage = stage
        self.feedback.progress = float(start + share * within)
        self.feedback.message = message or stage.replace("_", " ")
        self.handle.publish_feedback(self.feedback)

    def sweep_started(self, per_section: bool, sweep: int) -> None:
        stage = "sweep_sections" if per_section else ("verify" if self.sweeps else "sweep_before")
        self.sweeps += 0 if per_section else 1
        self.feedback.sweep_id = sweep
        self.feedback.sweep_progress = 0.0
        self._publish(stage, 0.0, f"{stage.replace('_', ' ')}: sweep {sweep}")

    def sweep_progress(self, fraction: float) -> None:
        self.feedback.sweep_progress = float(fraction)
        self._publish(
            self.feedback.stage, fraction, f"sweep {self.feedback.sweep_id} {fraction:.0%}"
        )

    def stage(self, stage: str, figures: dict[str, float]) -> None:
        self.feedback.sweep_id = 0
        self.feedback.sweep_progress = 0.0
        self.feedback.modes = int(figures.get("modes", self.feedback.modes))
        self.feedback.mode2_before_db = float(figures.get("peak_before_db", math.nan))
        self.feedback.mode2_after_db = float(figures.get("peak_after_db", math.nan))
        self._publish(stage)


class _Trial:
    """A retune's gains on trial at the amplifier, renewed from a thread until stopped."""

    def __init__(self, node: GainOptimizerNode) -> None:
        self.node = node
        self.done = threading.Event()
        self.thread: threading.Thread | None = None
        self.ended = ""  # why the amplifier ended the trial, if it did
        self.token = ""  # the amplifier's token of the trial: only its owner renews it

    def start(self, gains: np.ndarray) -> None:
        self.token = self.node._apply(gains, "retune", trial_s=self.node.trial_s)
        self.thread = threading.Thread(
            target=self._renew, args=(gains,), name="retune trial", daemon=True
        )
        self.thread.start()

    def _renew(self, gains: np.ndarray) -> None:
        while not self.done.wait(self.node.trial_s / 4):
            if self.node.gains_source.startswith("restored"):
                self.ended = self.node.gains_source
                return
            try:
                self.node._apply(gains, "retune", self.node.trial_s, self.token)
            except TubeModalError as exc:
                self.node.get_logger().warning(f"renewing the retune's trial failed: {exc}")

    def stop(self) -> None:
        self.done.set()
        if self.thread is not None:
            self.thread.join()
        if self.node.gains_source.startswith("restored"):
            self.ended = self.ended or self.node.gains_source


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros gain_optimizer``."""
    return main_for(GainOptimizerNode, args)

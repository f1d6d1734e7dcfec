"""``frf_identifier`` node: flow-controlled sweeps and frequency-response estimates.

``run_sweep`` answers at once with a sweep id; the node then streams the excitation on
``section_command`` (one drive per channel) or ``command`` (one channel, through the
amplifier's gains), never more than ``in_flight`` blocks ahead of ``measured_displacement``,
reports progress on ``sweep_status`` and publishes the estimate on ``frequency_response``.
A sweep without progress for ``timeout_s`` ends FAILED; a second request while one runs is
refused. A fault an instrument reports for the running sweep (``instrument_fault`` in the
``/diagnostics`` of a node of this namespace) ends it FAILED at once, with the fault's text.
A sweep is refused while the ``amplifier`` or the ``sensor`` of this namespace is a managed
node (on an instrument) in a state other than ``active``, naming that state.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from typing import Any

from ..errors import IdentificationError, TubeModalError
from ..identification.kinds import SWEPT, SweepSettings
from ..identification.kinds import kind as excitation_kind
from ..identification.session import SweepSession
from ..messages.convert import block_samples, frequency_response_to_msg, signal_block
from ..runtime import api
from ..runtime.interfaces import action, diagnostic_msgs, lifecycle_msgs, msg, srv
from .common import (
    SuiteNode,
    copy_fields,
    declare,
    declare_block_limit,
    end_goal,
    extra_writers,
    main_for,
    now,
    scanner_parameters,
    serve_action,
    setter,
)
from .streams import SignalWriter

__all__ = ["FrfIdentifierNode", "main"]

_ID_EPOCH_S = 1_767_225_600  # 2026-01-01T00:00:00Z
DEVICES = ("amplifier", "sensor")
# How long a sweep waits for its ends to be matched before its timeout runs (discovery, and
# with SROS2 the authentication of each pair of participants, on a busy PC).
DISCOVERY_S = 30.0
CHECK_S = 0.05
"""The period of the timeout check. A check that comes much later than that found this node
itself descheduled (a busy PC): that time is not the bench's, and the measurements that came
meanwhile may still be queued behind the check, so it is left out of the sweep's idle time."""
STALLED_S = 0.5


class FrfIdentifierNode(SuiteNode):
    """The identification sweeps as a ROS 2 node."""

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("frf_identifier", "frf_identifier", namespace=namespace, context=context)
        scanner = scanner_parameters(self)
        self.channel_names = scanner.channel_names
        self.sample_rate_hz = declare(self, "sample_rate_hz", 1e6, "Hz", low=1e3, high=1e8)
        declare_block_limit(self)
        later = "; used from the next sweep"
        self.excitation = declare(
            self,
            "sweep.excitation",
            "multisine",
            " or ".join(SWEPT) + later,
            apply=setter(self, "excitation", self._check_excitation),
        )
        self.f_min = declare(
            self,
            "sweep.frequency_min_hz",
            1e3,
            "lowest line in Hz" + later,
            low=1.0,
            high=1e7,
            apply=setter(self, "f_min", lambda v: self._check_band(v, self.f_max)),
        )
        self.f_max = declare(
            self,
            "sweep.frequency_max_hz",
            120e3,
            "highest line in Hz" + later,
            low=1.0,
            high=1e7,
            apply=setter(self, "f_max", lambda v: self._check_band(self.f_min, v)),
        )
        numbers = {
            "resolution": ("sweep.resolution_hz", 500.0, "line spacing in Hz", 0.1, 1e6),
            "amplitude": ("sweep.amplitude_v", 5.0, "RMS per channel in V", 1e-6, 100.0),
            "periods": ("sweep.periods", 240, "periods averaged", 1, 100000),
            "transient": ("sweep.transient_periods", 10, "periods discarded", 0, 10000),
            "block": ("sweep.block_samples", 20000, "samples per block", 16, 1_000_000),
            "in_flight": ("sweep.in_flight", 8, "blocks ahead of measurements", 1, 1000),
            "timeout": ("sweep.timeout_s", 5.0, "seconds without progress", 0.01, 3600.0),
            "max_duration": (
                "sweep.max_duration_s",
                60.0,
                "longest sweep a request may ask for, in s of simulated time",
                1e-3,
                3600.0,
            ),
            "start_retry": (
                "sweep.start_retry_s",
                0.5,
                "resend the first blocks after this long without an answer",
                0.01,
                60.0,
            ),
        }
        for attribute, (name, default, text, low, high) in numbers.items():
            setattr(
                self,
                attribute,
                declare(
                    self,
                    name,
                    default,
                    text + later,
                    low=low,
                    high=high,
                    apply=setter(self, attribute),
                ),
            )
        self.last_restart = 0.0
        self.restarted = 0  # the sweep whose start was sent again: its answers come twice
        self.group = api.MutuallyExclusiveCallbackGroup()
        self.lock = threading.RLock()
        self.session: SweepSession | None = None
        self.per_section = True
        # Unique across restarts: count from the start time (0.1 s steps since 2026-01-01).
        self.next_id = max(1, int((time.time() - _ID_EPOCH_S) * 10) % 2**32)
        self.last_progress = self.sweep_started = 0.0
        self.last_check = time.monotonic()
        self.reported = -1.0
        self.section_command = SignalWriter(self, msg.SignalBlock, "section_command")
        self.command = SignalWriter(self, msg.SignalBlock, "command")
        self.status = self.create_publisher(msg.SweepStatus, "sweep_status", 50)
        self.response = self.create_publisher(
            msg.FrequencyResponse, "frequency_response", api.LATCHED
        )
        self.distortion: dict[int, Any] = {}
        self.create_subscription(
            msg.DriveStatus, "drive_status", self.on_drive_status, 50, callback_group=self.group
        )
        # The lifecycle state of the devices that are managed nodes (None: not seen yet).
        self.device_states: dict[str, str | None] = {}
        self.state_clients: dict[str, Any] = {}
        self.state_asked: dict[str, float] = {}
        answers = api.ReentrantCallbackGroup()
        for device in DEVICES:
            self.create_subscription(
                lifecycle_msgs.TransitionEvent,
                f"{device}/transition_event",
                functools.partial(self.on_transition, device),
                10,
                callback_group=self.group,
            )
            self.state_clients[device] = self.create_client(
                lifecycle_msgs.GetState, f"{device}/get_state", callback_group=answers
            )
        self.create_timer(0.5, self.ask_device_states, callback_group=answers)
        self.create_subscription(
            diagnostic_msgs.DiagnosticArray,
            "/diagnostics",
            self.on_diagnostics,
            50,
            callback_group=self.group,
        )
        self.create_subscription(
            msg.SignalBlock,
            "measured_displacement",
            self.on_measured,
            api.SIGNAL,
            callback_group=self.group,
        )
        self.create_service(
            srv.RunSweep, "run_sweep", self.on_run_sweep, callback_group=self.group
        )
        self.create_service(
            srv.AbortSweep, "abort_sweep", self.on_abort_sweep, callback_group=self.group
        )
        self.ended: dict[int, Any] = {}  # sweep id: its last status (the last 16 sweeps)
        self.lines: dict[int, int] = {}  # sweep id: lines of its estimate
        self.changed = threading.Condition(self.lock)
        self.sweep_action = serve_action(
            self, action.Sweep, "sweep", self.execute_sweep, api.ReentrantCallbackGroup()
        )
        self.last_writer_check = 0.0
        self.create_timer(CHECK_S, self.check_timeout, callback_group=self.group)
        self.create_timer(1.0, self.health.publish)
        self.refuse_unknown("sweep.")

    @staticmethod
    def _check_excitation(kind: str) -> None:
        try:
            excitation_kind(kind, swept=True)
        except IdentificationError as exc:
            message = f"sweep.{exc}"
            raise IdentificationError(message) from exc

    @staticmethod
    def _check_band(low: float, high: float) -> None:
        if not low < high:
            message = (
                f"sweep band must have frequency_min_hz < frequency_max_hz, got {low} and {high}"
            )
            raise IdentificationError(message)

    # service ----------------------------------------------------------------------------
    def on_run_sweep(self, request: Any, response: Any) -> Any:
        """Start a sweep, or refuse while one runs."""
        with self.lock:
            if self.session is not None:
                response.success = False
                response.message = f"sweep {self.session.sweep_id} is still running"
                return response
            refused = extra_writers(self, "measured_displacement") or self._inactive_device()
            if refused:
                response.success = False
                response.message = refused
                return response
            try:
                session = self._session(request)
            except TubeModalError as exc:
                response.success = False
                response.message = str(exc)
                return response
            self.session = session
            self.per_section = bool(request.per_section)
            self.next_id += 1
            self.last_progress = time.monotonic()
            self.reported = -1.0
            self.last_restart = self.sweep_started = self.last_progress
            self._status(msg.SweepStatus.RUNNING, 0.0, "started")
            self._send()
            response.success = True
            response.sweep_id = session.sweep_id
            response.message = (
                f"sweep {session.sweep_id}: {session.excitation.kind}, "
                f"{session.excitation.duration_s:g} s"
            )
            return response

    def on_abort_sweep(self, request: Any, response: Any) -> Any:
        """End the running sweep ABORTED (``sweep_id`` 0: whichever runs)."""
        with self.lock:
            session = self.session
            if session is None:
                response.success = False
                response.message = "no sweep is running"
                return response
            if request.sweep_id not in (0, session.sweep_id):
                response.success = False
                response.message = (
                    f"sweep {request.sweep_id} is not running (sweep {session.sweep_id} is)"
                )
                return response
            self._finish(msg.SweepStatus.ABORTED, "aborted on request")
            response.success = True
            response.message = f"sweep {session.sweep_id} aborted at {session.progress:.0%}"
            return response

    def _checked_request(self, request: Any) -> tuple[str, float, float, float]:
        """Excitation, band and amplitude of a request; 0 (or "") takes the parameter.

        Every number must be finite and inside the range its parameter allows.
        """
        kind = request.excitation or self.excitation
        self._check_excitation(kind)
        nyquist = self.sample_rate_hz / 2
        bounds = {
            "frequency_min_hz": (request.frequency_min_hz, 1.0, nyquist),
            "frequency_max_hz": (request.frequency_max_hz, 1.0, nyquist),
            "amplitude_v": (request.amplitude_v, 1e-6, 100.0),
            "duration_s": (request.duration_s, self._shortest_s(), self.max_duration),
        }
        for name, (value, low, high) in bounds.items():
            if value != 0 and not (math.isfinite(value) and low <= value <= high):
                message = f"{name} = {value!r} is outside [{low:g}, {high:g}] (0: the parameter)"
                raise IdentificationError(message)
        low = request.frequency_min_hz or self.f_min
        high = request.frequency_max_hz or self.f_max
        self._check_band(low, high)
        return kind, low, high, request.amplitude_v or self.amplitude

    def _shortest_s(self) -> float:
        """The shortest sweep: the transient periods and one averaged period."""
        return (self.transient + 1) / self.resolution

    def _session(self, request: Any) -> SweepSession:
        kind, low, high, amplitude = self._checked_request(request)
        channels = len(self.channel_names) if request.per_section else 1
        periods = self.periods
        if request.duration_s:
            cycle_s = 1.0 / self.resolution  # one excitation cycle
            periods = max(1, round(request.duration_s / cycle_s) - self.transient)
        generate = excitation_kind(kind, swept=True).generate
        assert generate is not None  # a swept kind has a generator
        excitation = generate(
            SweepSettings(
                channels=channels,
                sample_rate_hz=self.sample_rate_hz,
                frequency_min_hz=low,
                frequency_max_hz=high,
                resolution_hz=self.resolution,
                amplitude_v=amplitude,
                periods=periods,
                transient_periods=self.transient,
                seed=self.next_id,
            )
        )
        names = self.channel_names if request.per_section else ("command",)
        return SweepSession(self.next_id, excitation, self.block, self.in_flight, names)

    # streaming --------------------------------------------------------------------------
    def _send(self) -> None:
        session = self.session
        assert session is not None
        publisher = self.section_command if self.per_section else self.command
        names = session.inputs
        for first, samples in session.next_blocks():
            publisher.publish(
                signal_block(
                    first,
                    samples.T,
                    self.sample_rate_hz,
                    names=names,
                    unit="V",
                    sweep_id=session.sweep_id,
                    frame_id=self.get_name(),
                )
            )

    def on_measured(self, block: Any) -> None:
        """Take a measurement block of the running sweep, send more, finish when done."""
        with self.lock:
            session = self.session
            if session is None or block.sweep_id != session.sweep_id:
                self.health.count("ignored_blocks")
                return
            if self.restarted == session.sweep_id and int(block.first_sample) < session.measured:
                self.health.count("resent_answers")  # the answer to a start sent again
                return
            try:
                data = block_samples(block, 1, self.sample_rate_hz, self.max_block_samples)
                session.accept(block.first_sample, data[:, 0])
            except TubeModalError as exc:
                self.health.reject("measured_displacement", exc)
                return
            self.last_progress = time.monotonic()
            if not session.done:
                self._send()
                if session.progress - self.reported >= 0.05:
                    self.reported = session.progress
                    self._status(msg.SweepStatus.RUNNING, session.progress, "")
                return
            mixed = extra_writers(self, "measured_displacement")
            if mixed:  # a sweep measured by two writers is no measurement of one bench
                self._finish(msg.SweepStatus.FAILED, mixed)
                return
            try:
                estimate = session.result()
            except TubeModalError as exc:
                self._finish(msg.SweepStatus.FAILED, str(exc))
                return
            self.response.publish(
                frequency_response_to_msg(estimate, session.sweep_id, self.get_name(), now(self))
            )
            self.lines[session.sweep_id] = len(estimate.frequency_hz)
            text = f"{len(estimate.frequency_hz)} lines"
            if estimate.odd_distortion_db is not None and estimate.even_distortion_db is not None:
                text += (
                    f"; nonlinear distortion over noise: odd {estimate.odd_distortion_db:+.1f} dB,"
                    f" even {estimate.even_distortion_db:+.1f} dB"
                )
            report = self.distortion.pop(session.sweep_id, None)
            if report is not None:
                self.health.count("distorted_sweeps")
                text += (
                    f"; drive distorted: {report.clipped_samples} samples clipped, "
                    f"{report.slew_limited_samples} slew-limited by the amplifier"
                )
            self._finish(msg.SweepStatus.DONE, text)

    def on_drive_status(self, message: Any) -> None:
        """Keep the amplifier's distortion report of the running sweep."""
        with self.lock:
            session = self.session
            if session is not None and message.sweep_id == session.sweep_id:
                self.distortion[session.sweep_id] = message

    def on_transition(self, device: str, event: Any) -> None:
        """A managed device changed state."""
        self.device_states[device] = str(event.goal_state.label)

    def ask_device_states(self) -> None:
        """Ask a managed device whose state is not known yet (it started before this node)."""
        now = time.monotonic()
        for device, client in self.state_clients.items():
            if self.device_states.get(device) is not None or not client.service_is_ready():
                continue
            if now - self.state_asked.get(device, 0.0) < 2.0:
                continue
            self.state_asked[device] = now

            def answered(future: Any, device: str = device) -> None:
                reply = future.result()
                if reply is not None and self.device_states.get(device) is None:
                    self.device_states[device] = str(reply.current_state.label)

            client.call_async(lifecycle_msgs.GetState.Request()).add_done_callback(answered)

    def _inactive_device(self) -> str:
        """ "" while every managed device is active (or none is managed), else why not."""
        for device, state in self.device_states.items():
            if state is not None and state != "active":
                where = f"{self.get_namespace().rstrip('/')}/{device}"
                return (
                    f"the {device} is {state}, not active: a sweep needs it active "
                    f"(ros2 lifecycle set {where} activate)"
                )
        return ""

    def on_diagnostics(self, array: Any) -> None:
        """End the running sweep FAILED on a fault an instrument of this suite reports."""
        namespace = self.get_namespace().rstrip("/")
        with self.lock:
            session = self.session
            if session is None:
                return
            for status in array.status:
                if status.hardware_id.rpartition("/")[0] != namespace:
                    continue
                values = {pair.key: pair.value for pair in status.values}
                if values.get("instrument_fault_sweep") != str(session.sweep_id):
                    continue
                fault = values.get("instrument_fault", "")
                self._finish(msg.SweepStatus.FAILED, f"{status.hardware_id}: {fault}")
                return

    def _unmatched(self) -> str:
        """What of the sweep's two ends this node has not matched yet ("" when both are):
        discovery, and with SROS2 each pair's authentication, take a while on a busy PC."""
        drive = self.section_command if self.per_section else self.command
        if drive.get_subscription_count() == 0:
            return f"no reader of {drive.topic_name} has matched yet (the amplifier)"
        if self.count_publishers("measured_displacement") == 0:
            return "no writer of measured_displacement is seen yet (the sensor)"
        return ""

    def check_timeout(self) -> None:
        """Restart a sweep whose first blocks found nobody listening yet (discovery still
        under way); end a sweep that made no progress for ``timeout_s``, or, while its ends
        are not matched yet, for up to :data:`DISCOVERY_S` from its start."""
        with self.lock:
            now = time.monotonic()
            late, self.last_check = now - self.last_check, now
            session = self.session
            if session is None:
                return
            if late > STALLED_S:  # this node did not run: not the bench's idle time
                self.health.count("own_stalls")
                lost = late - CHECK_S
                self.last_progress = min(now, self.last_progress + lost)
                self.last_restart = min(now, self.last_restart + lost)
                self.sweep_started = min(now, self.sweep_started + lost)
                return  # queued measurements first
            if now - self.last_writer_check > 0.5:
                self.last_writer_check = now
                mixed = extra_writers(self, "measured_displacement")
                if mixed:
                    self._finish(msg.SweepStatus.FAILED, mixed)
                    return
            idle = now - self.last_progress
            waiting = ""
            if session.measured == 0 and idle > self.timeout:
                waiting = self._unmatched()
                if waiting and now - self.sweep_started <= DISCOVERY_S:
                    idle = 0.0  # still starting: the graph is still being matched
            if (
                session.measured == 0
                and idle <= self.timeout
                and now - self.last_restart > self.start_retry
            ):
                self.last_restart, self.restarted = now, session.sweep_id
                self.health.count("sweep_restarts")
                session.sent = 0
                self._send()
                return
            if idle > self.timeout:
                why = f" ({waiting} after {DISCOVERY_S:g} s)" if waiting else ""
                self._finish(
                    msg.SweepStatus.FAILED,
                    f"no measurement for {self.timeout} s at {session.progress:.0%}{why}",
                )

    def on_stop(self) -> None:
        """A sweep still running ends ABORTED, and its clients hear of it."""
        with self.lock:
            if self.session is None:
                return
            self._finish(msg.SweepStatus.ABORTED, "frf_identifier is shutting down")
        api.wait_for_acknowledgments(self.status, 1.0)

    def _finish(self, state: int, text: str) -> None:
        session = self.session
        assert session is not None
        self.distortion.pop(session.sweep_id, None)
        self._status(state, session.progress, text)
        ended = {msg.SweepStatus.DONE: "sweeps_done", msg.SweepStatus.ABORTED: "sweeps_aborted"}
        self.health.count(ended.get(state, "sweeps_failed"))
        self.session = None
        with self.changed:
            self.changed.notify_all()

    def _status(self, state: int, progress: float, text: str) -> None:
        session = self.session
        assert session is not None
        excitation = session.excitation
        status = msg.SweepStatus(
            sweep_id=session.sweep_id,
            state=state,
            progress=float(progress),
            message=text,
            excitation=excitation.kind,
            channels=excitation.channels,
            cycle_samples=excitation.cycle_samples,
            transient_periods=excitation.transient_periods,
            total_samples=excitation.total_samples,
        )
        status.header.stamp = now(self)
        status.header.frame_id = self.get_name()
        self.status.publish(status)
        with self.changed:
            self.changed.notify_all()
        if state != msg.SweepStatus.RUNNING:
            self.ended[session.sweep_id] = status
            for old in sorted(self.ended)[:-16]:
                self.ended.pop(old, None)
                self.lines.pop(old, None)

    # action -----------------------------------------------------------------------------
    def execute_sweep(self, handle: Any) -> Any:
        """The ``sweep`` action: start as ``run_sweep`` would, feedback while it runs, the
        end as the result; a cancel aborts it."""
        reply = self.on_run_sweep(
            copy_fields(handle.request, srv.RunSweep.Request()), srv.RunSweep.Response()
        )
        if not reply.success:
            handle.abort()
            return action.Sweep.Result(success=False, message=reply.message)
        sweep_id = reply.sweep_id
        cancelling = False
        first = True
        while True:
            with self.changed:
                if not first and sweep_id not in self.ended:
                    self.changed.wait(timeout=0.25)  # woken by every status
                first = False
                ended = self.ended.get(sweep_id)
                session = self.session
            if ended is not None:
                break
            if handle.is_cancel_requested and not cancelling:
                cancelling = True
                self.on_abort_sweep(
                    srv.AbortSweep.Request(sweep_id=sweep_id), srv.AbortSweep.Response()
                )
                continue
            if session is not None and session.sweep_id == sweep_id:
                total = session.excitation.total_samples
                handle.publish_feedback(
                    action.Sweep.Feedback(
                        sweep_id=sweep_id,
                        state=msg.SweepStatus.RUNNING,
                        progress=float(session.progress),
                        samples_done=round(session.progress * total),
                        total_samples=int(total),
                        message=f"{session.excitation.kind}, {session.progress:.0%}",
                    )
                )
        result = action.Sweep.Result(
            success=ended.state == msg.SweepStatus.DONE,
            message=ended.message,
            sweep_id=sweep_id,
            state=ended.state,
            lines=self.lines.get(sweep_id, 0),
        )
        return end_goal(handle, result, cancelled=True)


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros frf_identifier``."""
    return main_for(FrfIdentifierNode, args)

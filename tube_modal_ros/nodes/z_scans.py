"""What the z controller publishes of a scan, and the ``scan`` action on top of it.

:class:`ScanOutputs` is the part of :class:`~.z_controller.ZControllerNode` that turns a scan's
lines, image and status into messages (``scan_line``, ``scan_image``, ``scan_status``) and
serves the ``scan`` action from the status; the helpers fill a ``design_z_loop`` response.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..runtime.interfaces import action, msg, sensor_msgs, srv, std_msgs
from ..zloop.design import Design
from ..zloop.scan import LineResult, ScanSettings
from .common import copy_fields, end_goal, now

__all__ = ["STATE_NAMES", "LatestPublisher", "ScanOutputs", "figures_into", "same_gains"]


class LatestPublisher:
    """Publishes the latest thing it was offered, from a thread of its own, at most once per
    ``period_s`` (a final offer at once): a 1024 x 1024 image takes DDS about 0.4 s to write,
    which must not hold up the loop, nor a cancel, nor the end of a scan."""

    def __init__(self, publish: Callable[[Any], None], period_s: float, name: str) -> None:
        self.publish = publish
        self.period_s = period_s
        self._offer: Any = None
        self._final = False
        self._last = -math.inf
        self._closed = False
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, item: Any, *, final: bool = False) -> None:
        """Publish ``item`` when the period allows (``final``: as soon as possible)."""
        with self._changed:
            self._offer, self._final = item, self._final or final
            self._changed.notify()

    def _run(self) -> None:
        while True:
            with self._changed:
                while True:
                    if self._closed:
                        return
                    if self._offer is None:
                        self._changed.wait()
                        continue
                    due = self._last + self.period_s - time.monotonic()
                    if self._final or due <= 0:
                        break
                    self._changed.wait(due)
                item, self._offer, self._final = self._offer, None, False
                self._last = time.monotonic()
            try:
                self.publish(item)
            except Exception:  # the node reports its own faults; this thread goes on
                continue

    def close(self) -> None:
        """Stop the thread (what was not published yet is dropped)."""
        with self._changed:
            self._closed = True
            self._changed.notify()
        self._thread.join(timeout=5.0)


class ScanOutputs:
    """Scan lines, images and status as messages; the ``scan`` action. A base of the node
    after :class:`~.common.SuiteNode`: it uses the node's ``lines``, ``image`` and ``status``
    publishers and its ``scan_states``."""

    lines: Any
    image: Any
    status: Any
    scan_states: dict[int, Any]
    scan_changed: Any
    cancel: Any

    get_fully_qualified_name: Any  # the node's
    on_run_scan: Any

    def _line(self, scan_id: int, line: LineResult, settings: ScanSettings, sample: Any) -> None:
        self.lines.publish(
            msg.ScanLine(
                header=std_msgs.Header(stamp=now(self), frame_id=self.get_fully_qualified_name()),
                scan_id=scan_id,
                line=line.index,
                lines=settings.lines,
                width_m=float(sample.size_m[0]),
                height_trace=line.height_trace.tolist(),
                height_retrace=line.height_retrace.tolist(),
                error_trace=line.error_trace.tolist(),
                error_retrace=line.error_retrace.tolist(),
                contact_lost=int(line.contact_lost),
                command_limited=int(line.command_limited),
            )
        )

    def _image(self, image: np.ndarray, sample: Any) -> None:
        if self.image is None:
            return
        rows, cols = image.shape
        self.image.publish(
            sensor_msgs.Image(
                header=std_msgs.Header(stamp=now(self), frame_id=self.get_fully_qualified_name()),
                height=rows,
                width=cols,
                encoding="32FC1",
                is_bigendian=0,
                step=4 * cols,
                data=image.astype("<f4").tobytes(),
            )
        )

    def _status(
        self,
        scan_id: int,
        state: int,
        done: int,
        settings: ScanSettings,
        sample: str,
        text: str,
        result: Any = None,
    ) -> None:
        """``result``: the scan's result at its end, or ``(rms, max)`` tracking so far."""
        tracking = (math.nan, math.nan)
        if isinstance(result, tuple):
            tracking, result = result, None
        elif result is not None:
            tracking = (result.tracking_rms_m, result.tracking_max_m)
        status = msg.ScanStatus(
            header=std_msgs.Header(stamp=now(self), frame_id=self.get_fully_qualified_name()),
            scan_id=scan_id,
            state=state,
            lines_done=done,
            lines=settings.lines,
            line_rate_hz=float(result.line_rate_hz if result else settings.line_rate_hz),
            sample=sample,
            message=text,
            tracking_rms_m=float(tracking[0]),
            tracking_max_m=float(tracking[1]),
            retracted_z_m=float(result.retracted_z_m) if result else math.nan,
        )
        self.status.publish(status)
        with self.scan_changed:
            self.scan_states[scan_id] = status
            for old in sorted(self.scan_states)[:-16]:
                del self.scan_states[old]
            self.scan_changed.notify_all()

    def _scan_news(self, handle: Any, scan_id: int, shown: int, cancelling: bool) -> bool:
        """Anything for the scan action to do: a new cancel, another line, the end."""
        status = self.scan_states.get(scan_id)
        return (bool(handle.is_cancel_requested) and not cancelling) or (
            status is not None
            and (status.state != msg.ScanStatus.RUNNING or status.lines_done != shown)
        )

    def execute_scan(self, handle: Any) -> Any:
        """The ``scan`` action: start as ``run_scan``, a line of feedback per scanned line,
        the end as the result; a cancel retracts the tube and holds it."""
        reply = self.on_run_scan(
            copy_fields(handle.request, srv.RunScan.Request()), srv.RunScan.Response()
        )
        if not reply.success:
            handle.abort()
            return action.Scan.Result(success=False, message=reply.message)
        scan_id = reply.scan_id
        shown = -1
        cancelling = False
        while True:
            with self.scan_changed:
                self.scan_changed.wait_for(
                    functools.partial(self._scan_news, handle, scan_id, shown, cancelling),
                    timeout=0.5,
                )
                status = self.scan_states.get(scan_id)
            if handle.is_cancel_requested and not cancelling:
                cancelling = True
                self.cancel.set()
            if status is None:
                continue
            if status.state != msg.ScanStatus.RUNNING:
                break
            if status.lines_done != shown:
                shown = status.lines_done
                handle.publish_feedback(
                    action.Scan.Feedback(
                        scan_id=scan_id,
                        lines_done=status.lines_done,
                        lines=status.lines,
                        progress=status.lines_done / max(status.lines, 1),
                        tracking_rms_m=status.tracking_rms_m,
                        tracking_max_m=status.tracking_max_m,
                    )
                )
        result = copy_fields(status, action.Scan.Result())
        result.success = status.state == msg.ScanStatus.DONE
        return end_goal(handle, result, cancelled=status.state == msg.ScanStatus.CANCELLED)


STATE_NAMES = {
    msg.ScanStatus.DONE: "DONE",
    msg.ScanStatus.FAILED: "FAILED",
    msg.ScanStatus.CANCELLED: "CANCELLED",
}


def same_gains(a: np.ndarray, b: np.ndarray) -> bool:
    """The same gains, to the printed digits of section_gains' float64 (not a tolerance)."""
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-12, atol=0.0))


def figures_into(response: Any, design: Design, measured: Any) -> None:
    """Fill a design_z_loop response's figures: nominal, worst variant, measured."""
    n, w, m = design.nominal, design.worst, measured
    response.controller = design.controller.describe()
    response.crossover_hz, response.minus3_hz = n.crossover_hz, n.minus3_hz
    response.minus6_hz, response.peaking_db = n.minus6_hz, n.peaking_db
    response.gain_margin_db, response.phase_margin_deg = n.gain_margin_db, n.phase_margin_deg
    response.modulus_margin = n.modulus_margin
    response.worst_gain_margin_db = w.gain_margin_db
    response.worst_phase_margin_deg = w.phase_margin_deg
    response.worst_modulus_margin = w.modulus_margin
    response.worst_variant = design.worst_variant
    response.measured_crossover_hz = m.crossover_hz
    response.measured_minus3_hz, response.measured_minus6_hz = m.minus3_hz, m.minus6_hz
    response.measured_peaking_db = m.peaking_db
    response.measured_gain_margin_db = m.gain_margin_db
    response.measured_phase_margin_deg = m.phase_margin_deg
    response.measured_modulus_margin = m.modulus_margin
    response.measured_mode2_loop_gain_db = m.mode2_loop_gain_db

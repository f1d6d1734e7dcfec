"""``amplifier`` node: section gains, per-channel dynamics, hard voltage and slew limits.

Subscribes ``command`` (one channel, multiplied by the section gains) and
``section_command`` (one drive per channel); publishes ``section_voltages`` and the latched
``section_gains``; serves ``set_gains``. With ``gains_file`` set, the gains in force are
kept in that file (written atomically after every change) and a restarted amplifier starts
from them rather than from the ``gains`` parameter. The hard limits and the slew rate are read-only
parameters: no service or parameter can change them once the node runs. A block with
``first_sample`` 0 starts a new stream (the device state is reset).

Gains set with ``trial_s > 0`` (at most 120 s) are on trial (``section_gains`` source
``... (on trial)``, ``gains_on_trial`` in ``/diagnostics``): unless a ``set_gains`` with
``trial_s`` 0 confirms them, or a trial call renews the trial, the amplifier returns to the last
confirmed gains when the trial ends. A retune that dies between applying and verifying its
gains therefore never leaves them in force; only confirmed gains are written to ``gains_file``.
A trial has one owner: the reply that starts it carries a ``trial_token``, and only a request
with that token renews, changes or confirms it; every other change of the gains (another
caller's ``set_gains``, the ``gains`` parameter) is refused until the trial ends.

Every path to the gains in force (``set_gains``, the ``gains`` parameter, a trial, its end) is
one method, :meth:`AmplifierNode.put_gains`, and checks the gains against the hard limits for a
command of ``command_range_v`` (at least 1 V, so the check is never off); the hard limits lie
within the output stage's rails (:data:`RAILS_V`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import secrets
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..devices.amplifier import Amplifier, AmplifierConfig
from ..errors import ParameterError, TubeModalError
from ..runtime import api
from ..runtime.interfaces import msg, srv
from .common import DeviceNode, declare, main_for, now, scanner_parameters
from .frame_io import FrameOutput
from .instrument_io import InstrumentOutput, dac_config, dac_limiter, declare_instrument
from .managed import ManagedDevice
from .streams import SignalWriter

__all__ = ["AmplifierNode", "main"]

MAX_SOURCE = 200  # characters of a set_gains source (it is republished, latched)
MAX_TRIAL_S = 120.0
MIN_COMMAND_RANGE_V = 1.0
"""Least ``command_range_v``: the command amplitude the gains are checked for. The suite's
commands reach +-1 V and more; a smaller range would let gains pass that drive past the limits."""
RAILS_V = (-130.0, 130.0)
"""The output stage's rails: the hard limits (read-only parameters) must lie within them."""


class AmplifierNode(DeviceNode, ManagedDevice):
    """The amplifier as a ROS 2 node."""

    spin_threads = 1  # no callback waits for another: one thread, no hand-offs

    def __init__(self, *, context: Any = None, namespace: str | None = None) -> None:
        super().__init__("amplifier", "amplifier", namespace=namespace, context=context)
        scanner = scanner_parameters(self)
        channels = scanner.n_channels
        config = AmplifierConfig(
            channels=channels,
            sample_rate_hz=self.sample_rate_hz,
            gain_v_per_v=declare(
                self,
                "gain_v_per_v",
                1.0,
                "amplifier gain in V/V",
                low=1e-3,
                high=1e3,
                read_only=True,
            ),
            bandwidth_hz=declare(
                self,
                "bandwidth_hz",
                300e3,
                "bandwidth per channel in Hz",
                low=1.0,
                high=self.sample_rate_hz / 2,
                read_only=True,
            ),
            filter_order=declare(
                self, "filter_order", 1, "Butterworth order", low=1, high=2, read_only=True
            ),
            phase_mismatch_deg=tuple(
                declare(
                    self,
                    "phase_mismatch_deg",
                    [0.0] * channels,
                    "extra phase lag per channel at phase_reference_hz, in degrees",
                    read_only=True,
                )
            ),
            phase_reference_hz=declare(
                self,
                "phase_reference_hz",
                50e3,
                "Hz",
                low=1.0,
                high=self.sample_rate_hz / 2,
                read_only=True,
            ),
            limit_low_v=declare(
                self,
                "limit_low_v",
                -30.0,
                "hard lower output limit in V",
                low=RAILS_V[0],
                high=0.0,
                read_only=True,
            ),
            limit_high_v=declare(
                self,
                "limit_high_v",
                130.0,
                "hard upper output limit in V",
                low=0.0,
                high=RAILS_V[1],
                read_only=True,
            ),
            slew_rate_v_per_us=declare(
                self,
                "slew_rate_v_per_us",
                10.0,
                "slew rate in V/us",
                low=1e-3,
                high=1e4,
                read_only=True,
            ),
            channel_names=scanner.channel_names,
        )
        self.command_range_v = declare(
            self,
            "command_range_v",
            10.0,
            "command amplitude, in V, for which every gain must keep the output within the limits",
            low=MIN_COMMAND_RANGE_V,
            high=1e3,
            apply=self._new_command_range,
        )
        gains = declare(
            self,
            "gains",
            [1.0] * channels,
            "section gains in V/V (checked as set_gains checks them)",
            apply=self._new_gains,
        )
        gains_file = declare(
            self,
            "gains_file",
            "",
            "file that keeps the gains in force across restarts ('' for none)",
            read_only=True,
        )
        self.gains_file = Path(gains_file) if gains_file else None
        self.config = config
        instrument = declare_instrument(self, "ao0:4")
        self.output: InstrumentOutput | FrameOutput | None = None
        if instrument is None:
            self.device: Amplifier = Amplifier(config, gains=np.ones(channels))
        elif instrument.kind == "redpitaya":  # limits before the boards; a period, not slewed
            reach = instrument.output_gain_v_per_v  # the boards' +-1 V at the amplifier
            limits = dac_config(config, reach)
            unslewed = dataclasses.replace(config, slew_rate_v_per_us=1e9)
            self.device = dac_limiter(unslewed, reach)
            self.output = FrameOutput(
                self, instrument, (limits.limit_low_v, limits.limit_high_v), limits.max_step_v
            )
        else:  # the real amplifier has the dynamics: the limits go before the DAC
            self.device = dac_limiter(config, instrument.range_v)
            self.output = InstrumentOutput(self, instrument, self.device.config.max_step_v)
        origin = "parameter"
        if self.gains_file is not None and self.gains_file.exists():
            gains = load_gains_file(self.gains_file)
            origin = "restored"
        try:
            self.device.set_gains(np.asarray(gains, dtype=float), self.command_range_v)
        except TubeModalError as exc:
            where = f"gains in {self.gains_file}" if origin == "restored" else "parameter gains"
            message = f"{where} = {list(gains)!r} refused: {exc}"
            raise ParameterError(message) from exc
        if origin == "restored":
            self.set_parameters([api.Parameter("gains", value=self.device.gains.tolist())])
        self.get_logger().info(
            "gains in force "
            + ", ".join(f"{g:.4f}" for g in self.device.gains)
            + (
                f" (restored from {self.gains_file})"
                if origin == "restored"
                else " (start-up parameter)"
            )
        )
        self.group = api.MutuallyExclusiveCallbackGroup()
        self.voltages = SignalWriter(self, msg.SignalBlock, "section_voltages")
        self.drive_status = self.create_publisher(msg.DriveStatus, "drive_status", 50)
        self._distorted = (0, 0)
        self.gains_publisher = self.create_publisher(
            msg.SectionGains, "section_gains", api.LATCHED
        )
        self.create_subscription(
            msg.SignalBlock, "command", self.on_command, api.SIGNAL, callback_group=self.group
        )
        self.create_subscription(
            msg.SignalBlock,
            "section_command",
            self.on_section_command,
            api.SIGNAL,
            callback_group=self.group,
        )
        self.create_service(
            srv.SetGains, "set_gains", self.on_set_gains, callback_group=self.group
        )
        # The last confirmed gains, and the end of the trial of the gains in force, if any.
        self.confirmed = (self.device.gains.copy(), "default" if origin == "parameter" else origin)
        self.trial_ends: float | None = None
        self.trial_source = ""
        self.trial_token = ""
        self.create_timer(1.0, self.publish_health)
        self.create_timer(0.2, self.check_trial, callback_group=self.group)
        self._publish_gains(self.confirmed[1], 0.0)
        if self.output is not None and instrument is not None:
            self.create_subscription(
                msg.SweepStatus,
                "sweep_status",
                self.on_sweep_status,
                50,
                callback_group=self.group,
            )
            self.create_timer(0.05, self.tick_output, callback_group=self.group)
            self.start_lifecycle(self.output, self.group)
            self.get_logger().info(
                f"outputs on {instrument.channels} of {instrument.where} (DAC limits "
                f"[{self.device.config.limit_low_v:g}, {self.device.config.limit_high_v:g}] V)"
            )

    def _new_gains(self, value: Any) -> Any:
        gains = self.device.check_gains(
            np.asarray(value, dtype=float), self.command_range_v, self.device.command_v
        )
        if np.array_equal(gains, self.device.gains):
            return lambda: None  # the parameter mirrors the gains in force
        self._check_owner("")  # the parameter is a caller without a token

        def put() -> None:
            self.put_gains(gains, "parameter", 0.0, "")

        return put

    def _new_command_range(self, value: Any) -> Any:
        for gains in (self.device.gains, self.confirmed[0]):
            self.device.check_gains(gains, float(value))

        def put() -> None:
            self.command_range_v = float(value)

        return put

    def _check_owner(self, token: str) -> None:
        """Refuse a change by anyone but the owner of the trial in progress."""
        if self.trial_ends is None or secrets.compare_digest(token, self.trial_token):
            return
        left = max(self.trial_ends - time.monotonic(), 0.0)
        message = (
            f"the gains are on trial ({self.trial_source}, {left:.0f} s left): only the caller "
            "that started the trial (with its trial_token) renews, changes or confirms it; "
            "call again when it ends"
        )
        raise ParameterError(message)

    def put_gains(self, gains: Any, source: str, trial_s: float, token: str) -> tuple[str, str]:
        """Put ``gains`` in force (confirmed, or on trial for ``trial_s`` s): the one way
        the gains change. Returns ``(message, trial token)``; refuses (raises, nothing
        changed) gains past the limits, a bad trial, and anyone but a trial's owner."""
        if len(source) > MAX_SOURCE or not source.isprintable():
            message = (
                f"source must be printable and at most {MAX_SOURCE} characters, got "
                f"{len(source)} characters"
            )
            raise ParameterError(message)
        if not 0.0 <= trial_s <= MAX_TRIAL_S:  # also refuses NaN
            message = f"trial_s must be within [0, {MAX_TRIAL_S:g}] s, got {trial_s!r}"
            raise ParameterError(message)
        self._check_owner(token)
        checked = self.device.check_gains(
            np.asarray(gains, dtype=float), self.command_range_v, self.device.command_v
        )
        changed = not np.array_equal(checked, self.device.gains)
        self.device.set_gains(checked, command_range_v=self.command_range_v)
        if trial_s > 0:
            renewed = self.trial_ends is not None and not changed
            if self.trial_ends is None:
                self.trial_token = secrets.token_hex(16)
            self.trial_ends = time.monotonic() + trial_s
            self.trial_source = source
            if not renewed:
                self._publish_gains(f"{source} (on trial)", 0.0)
            text = f"gains on trial for {trial_s:g} s"
        else:
            self.trial_ends = None
            self.trial_token = ""
            self.confirmed = (self.device.gains.copy(), source)
            self._publish_gains(source, 0.0)
            text = "gains set"
        if changed and source != "parameter":
            self.set_parameters([api.Parameter("gains", value=self.device.gains.tolist())])
        return text, self.trial_token

    def _publish_gains(self, source: str, residual: float) -> None:
        if self.gains_file is not None and self.trial_ends is None:  # only confirmed gains
            save_gains_file(self.gains_file, self.device.gains, source)
        gains = msg.SectionGains(
            gains=self.device.gains.tolist(), source=source, residual=float(residual)
        )
        gains.header.stamp = now(self)  # when the gains took effect
        gains.header.frame_id = self.get_name()
        self.gains_publisher.publish(gains)

    def start_stream(self) -> None:
        """Count the last stream's distortion; device at rest."""
        self._keep_counts()
        self.device.reset()
        self._distorted = (0, 0)

    def _run(self, block: Any, topic: str, columns: int, inputs: Any = None) -> None:
        if self.output is not None and not self.output.usable(block):
            return
        out = self.stream(block, topic, columns, inputs)
        if out is None:
            return
        distorted = (
            int(self.device.clipped_samples.sum()),
            int(self.device.slew_limited_samples.sum()),
        )
        if distorted != self._distorted:
            self._distorted = distorted
            status = msg.DriveStatus(
                sweep_id=int(block.sweep_id),
                samples=int(block.first_sample) + out.shape[0],
                clipped_samples=distorted[0],
                slew_limited_samples=distorted[1],
            )
            status.header.stamp = now(self)
            status.header.frame_id = self.get_name()
            self.drive_status.publish(status)
        if self.output is None:
            self.voltages.publish(self.signal_block(block, out, "V"))
            return
        for written in self.output.take(block, out, self.config.gain_v_per_v):
            self.voltages.publish(written)
        self.output.finish_if_done()

    def on_sweep_status(self, status: Any) -> None:
        """A sweep's length (its stream ends with its last sample) or its end."""
        assert self.output is not None
        ended = (msg.SweepStatus.DONE, msg.SweepStatus.FAILED, msg.SweepStatus.ABORTED)
        self.output.on_sweep_status(status, msg.SweepStatus.RUNNING, ended)

    def tick_output(self) -> None:
        """Publish blocks held for the prefill; end an idle stream."""
        assert self.output is not None
        for written in self.output.tick():
            self.voltages.publish(written)

    def on_stop(self) -> None:
        """Outputs ramped to 0 V and the device released before the node goes."""
        part = getattr(self, "output", None)  # None also when the node failed to start
        if part is not None:
            part.cleanup()

    def _keep_counts(self) -> None:
        self.health.count("clipped_samples", int(self.device.clipped_samples.sum()))
        self.health.count("slew_limited_samples", int(self.device.slew_limited_samples.sum()))

    def on_command(self, block: Any) -> None:
        """One command block: every channel gets gain x command."""
        self._run(block, "command", 1, lambda data, first: self.device.drives(data[:, 0], first))

    def on_section_command(self, block: Any) -> None:
        """One block with a drive per channel."""
        self._run(block, "section_command", self.device.n_inputs)

    def on_set_gains(self, request: Any, response: Any) -> Any:
        """Set the gains (confirmed, or on trial), or refuse with a reason and change nothing."""
        try:
            response.message, response.trial_token = self.put_gains(
                request.gains,
                request.source or "set_gains",
                float(request.trial_s),
                str(request.trial_token),
            )
        except TubeModalError as exc:
            response.success = False
            response.message = str(exc)
            self.health.count("refused_set_gains")
        else:
            response.success = True
        response.gains = self.device.gains.tolist()
        return response

    def check_trial(self) -> None:
        """Return to the confirmed gains once a trial ran out unconfirmed."""
        if self.trial_ends is None or time.monotonic() < self.trial_ends:
            return
        gains, source = self.confirmed
        trial = self.trial_source
        self.health.count("trials_expired")
        self.get_logger().warning(
            f"returned to the {source} gains: the {trial} trial was not confirmed"
        )
        text = f"restored {source}: {trial} trial not confirmed"[:MAX_SOURCE]
        try:  # the confirmed gains meet command_range_v: a change of it is checked against them
            self.put_gains(gains, text, 0.0, self.trial_token)
        except TubeModalError as exc:  # never the trial's gains past its end: none at all
            self.health.fault("restoring the confirmed gains", exc)
            self.put_gains(
                np.zeros_like(gains), f"zero: {text}"[:MAX_SOURCE], 0.0, self.trial_token
            )
        self.confirmed = (gains, source)

    def publish_health(self) -> None:
        """Diagnostics: clipping, slew limiting, rejected blocks."""
        self.health.values = {
            "clipped_samples_stream": int(self.device.clipped_samples.sum()),
            "slew_limited_samples_stream": int(self.device.slew_limited_samples.sum()),
            "gains": ",".join(f"{g:.4f}" for g in self.device.gains),
            "gains_on_trial": self.trial_ends is not None,
            "confirmed_gains": ",".join(f"{g:.4f}" for g in self.confirmed[0]),
        }
        if self.output is not None:
            self.health.values["instrument"] = self.output.params.where
            self.health.values["lifecycle_state"] = self.lifecycle_label()
            self.health.values["watchdog"] = self.output.watchdog
        self.health.publish()


def save_gains_file(path: Path, gains: np.ndarray, source: str) -> None:
    """Write the gains in force to ``path`` atomically (a reader never sees half a file)."""
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps({"gains": [float(g) for g in gains], "source": source}))
    os.replace(partial, path)


def load_gains_file(path: Path) -> list[float]:
    """The gains kept in ``path``, or a :class:`ParameterError` naming what is wrong."""
    try:
        data = json.loads(path.read_text())
        gains = data["gains"]
        if not isinstance(gains, list) or not all(
            isinstance(g, (int, float)) and not isinstance(g, bool) for g in gains
        ):
            raise TypeError("'gains' is not a list of numbers")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        message = (
            f"gains_file {str(path)!r} is not a gains file of this amplifier ({exc}); "
            'expected JSON {"gains": [numbers]}; remove it to start from the gains parameter'
        )
        raise ParameterError(message) from exc
    return [float(g) for g in gains]


def main(args: list[str] | None = None) -> int:
    """``ros2 run tube_modal_ros amplifier``."""
    return main_for(AmplifierNode, args)

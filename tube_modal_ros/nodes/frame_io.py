"""The device nodes on a frame instrument: a rack of Red Pitaya boards (``instrument.kind``
``redpitaya``), which plays one period of a periodic signal and captures 16384-sample frames.

The block topics stay as they are; what a frame instrument can do is narrower, and said:

- :class:`FrameOutput` (the amplifier) takes a stream whose sweep is a periodic multisine
  with a period that divides a frame (``sweep.resolution_hz`` = rate / 2^k, 488.28125 Hz at
  1 MS/s), learnt from ``sweep_status``. Once the first period has come, with the section
  gains and the hard limits applied (:func:`.instrument_io.dac_config`), it is loaded into
  the boards (in board volts: divided by ``instrument.output_gain_v_per_v``, the line driver
  between the boards and the amplifier), refused if it is past the limits or steps faster
  than the slew limit, and the blocks are published on ``section_voltages`` as the boards
  play them (the period started at 0 V, see :meth:`.RedPitayaRack.load`). Every later block
  must repeat the period: a block that does not is a fault (the boards cannot play it).
- :class:`FrameInput` (the sensor) owns board 0's inputs and its trigger: for the samples of
  each ``section_voltages`` block it captures the frames that hold them (frame ``c`` holds
  the stream's samples ``16384 c ..``: every frame starts on a whole period, settled), and
  publishes them on ``measured_displacement`` at the stream's index. The signal between two
  frames is not measured: each frame's gap is kept in ``/diagnostics`` (``frames``,
  ``frame_gap_s``), never hidden.

A fault (a refused period, a lost board, a trigger that never fires, a board off the daisy
chain) ends the stream with the outputs off and is reported as for a streaming instrument.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..errors import ParameterError, TubeModalError
from ..instruments.base import InstrumentError, SettingRefusedError
from ..messages.convert import signal_block
from .instrument_io import InstrumentParameters, _Part

__all__ = ["FrameInput", "FrameOutput", "open_redpitaya"]

POLL_S = 0.5  # how often the amplifier asks every board how it is, while a stream plays
STATUS_WAIT_S = 2.0  # how long blocks wait for their sweep's status


def open_redpitaya(
    params: InstrumentParameters,
    *,
    outputs: bool,
    sections: int = 5,
    limits_v: tuple[float, float] = (-1.0, 1.0),
    max_step_v: float | None = None,
) -> Any:
    """The node's part of the rack: every board's outputs, or board 0's inputs."""
    try:
        from ..instruments.redpitaya_driver import RedPitayaRack
    except ImportError as exc:  # pragma: no cover - pyvisa is a dependency
        message = f"instrument.kind redpitaya needs pyvisa ({exc}): pip install pyvisa pyvisa-py"
        raise ParameterError(message) from None
    named = [a for a in params.address.split(",") if a.strip()]
    if len(named) != params.boards:
        message = (
            f"instrument.address {params.address!r} names {len(named)} boards, "
            f"instrument.boards is {params.boards}: give host[:port] of each board"
        )
        raise ParameterError(message)
    try:
        return RedPitayaRack(
            params.address,
            sections=sections,
            decimation=params.decimation,
            settle_s=params.settle_s,
            limits_v=limits_v,
            max_step_v=max_step_v,
            loopback_delay_samples=params.loopback_delay_samples,
            outputs=outputs,
            inputs=not outputs,
        )
    except SettingRefusedError as exc:
        raise ParameterError(str(exc)) from None


class _Frames(_Part):
    """What both sides share: the rack opened at configure, the sweeps' periods."""

    def __init__(self, node: Any, params: InstrumentParameters, rack: Any) -> None:
        super().__init__(node, params, rack)
        self.cycles: dict[int, int] = {}  # sweep id -> its period, from sweep_status
        self.totals: dict[int, int] = {}
        # Blocks of a sweep whose sweep_status has not come yet (two topics: no order)
        self.stash: list[tuple[float, int, tuple[Any, ...]]] = []

    def stashed(self, sweep: int, *args: Any) -> bool:
        """Keep a block for later if its sweep's period is not known yet (or blocks before
        it wait): whether it was kept."""
        if not self.stash and (sweep in self.cycles or sweep == self.sweep_id):
            return False
        self.stash.append((time.monotonic(), sweep, args))
        return True

    def waiting(self, sweep: int) -> bool:
        """Whether blocks of ``sweep`` wait for its sweep_status (its stream starts then)."""
        return any(kept == sweep for _, kept, _ in self.stash)

    def release(self) -> list[tuple[Any, ...]]:
        """The blocks kept for a sweep whose period is now known, in order; a sweep whose
        status has not come within :data:`STATUS_WAIT_S` is a fault."""
        if not self.stash:
            return []
        since, sweep, _ = self.stash[0]
        if sweep in self.cycles:
            out, self.stash = [a for _, _, a in self.stash], []
            return out
        if time.monotonic() - since > STATUS_WAIT_S:
            self.stash = []
            message = (
                f"sweep {sweep} sent blocks but no sweep_status with its period within "
                f"{STATUS_WAIT_S:g} s: a frame instrument plays periodic sweeps only, one "
                "period loaded into the boards"
            )
            self.fault(SettingRefusedError(message), sweep, 0)
        return []

    def configure(self) -> None:
        if self.instrument.configured:
            return
        self.instrument.open()
        rate = self.instrument.rate_hz
        if abs(rate - self.node.sample_rate_hz) > 1e-9 * rate:
            self.instrument.close()
            message = (
                f"the Red Pitaya rack at decimation {self.params.decimation} samples at "
                f"{rate:g} S/s, not the sample_rate_hz {self.node.sample_rate_hz:g}: set "
                "instrument.decimation to 125 MHz / sample_rate_hz"
            )
            raise ParameterError(message)

    def on_sweep_status(self, status: Any, running: int, ended: tuple[int, ...]) -> None:
        """Learn a sweep's period and length; end its stream when it ends."""
        sweep = int(status.sweep_id)
        if int(status.state) == running and int(status.cycle_samples):
            self.cycles[sweep] = int(status.cycle_samples)
            self.totals[sweep] = int(status.total_samples)
            for old in sorted(self.cycles)[:-16]:
                self.cycles.pop(old)
                self.totals.pop(old, None)
        elif int(status.state) in ended and sweep == self.sweep_id:
            self.end(f"the sweep ended: {status.message or 'done'}")

    def period_of(self, sweep: int, excitation: str = "") -> int:
        """The sweep's period, checked to fit a frame."""
        from ..instruments.redpitaya_driver import FRAME

        cycle = self.cycles.get(sweep)
        if cycle is None:
            message = (
                f"sweep {sweep} started before its sweep_status said its period: a frame "
                "instrument plays periodic sweeps only, one period loaded into the boards"
            )
            raise SettingRefusedError(message)
        if cycle > FRAME or FRAME % cycle:
            rate = self.node.sample_rate_hz
            message = (
                f"sweep {sweep} has a period of {cycle} samples{excitation}: a Red Pitaya "
                f"plays a period that divides its {FRAME}-sample buffer; set "
                f"sweep.resolution_hz to {rate / 2048:g} Hz ({rate:g} / 2048) or another "
                f"{rate:g} / 2^k"
            )
            raise SettingRefusedError(message)
        return cycle


class FrameOutput(_Frames):
    """The amplifier's outputs on the rack (see the module documentation)."""

    def __init__(
        self,
        node: Any,
        params: InstrumentParameters,
        limits_v: tuple[float, float],
        max_step_v: float,
    ) -> None:
        gain = params.output_gain_v_per_v
        rack = open_redpitaya(
            params,
            outputs=True,
            sections=node.device.n_inputs,
            limits_v=(max(limits_v[0] / gain, -1.0), min(limits_v[1] / gain, 1.0)),
            max_step_v=max_step_v / gain,
        )
        super().__init__(node, params, rack)
        self.pending: list[tuple[int, np.ndarray]] = []  # blocks before the period is whole
        self.period: np.ndarray | None = None  # (sections, P) amplifier volts, as asked
        self.played: np.ndarray | None = None  # (sections, P) amplifier volts, as played
        self.written = 0
        self.cycle = 0
        self.polled = 0.0
        self.watchdog = "none: a Red Pitaya has no watchdog timer (outputs off on every fault)"

    def take(self, block: Any, dac_v: np.ndarray, gain_v_per_v: float) -> list[Any]:
        """One block of amplifier-input volts; the ``section_voltages`` blocks to publish."""
        first, sweep = int(block.first_sample), int(block.sweep_id)
        if self.stashed(sweep, block, dac_v, gain_v_per_v):
            return []
        again = first == 0 and sweep == self.sweep_id and self.period is not None
        self.last_block = time.monotonic()  # also while the first period is still coming
        try:
            if first == 0 and not again:  # (the first blocks sent again: the boards play on)
                self.end("a new stream starts")
                self.configure()
                self.cycle = self.period_of(sweep, f" ({block.header.frame_id or 'a sweep'})")
                self.pending, self.period, self.played = [], None, None
                self.sweep_id, self.failed_sweep = sweep, None
                self.node.health.clear_error()
            if self.period is None:
                self.pending.append((first, dac_v))
                if sum(d.shape[0] for _, d in self.pending) < self.cycle:
                    return []
                stacked = np.concatenate([d for _, d in self.pending])
                self.period = np.ascontiguousarray(stacked[: self.cycle].T)
                gain = self.params.output_gain_v_per_v
                self.played = self.instrument.load(self.period / gain) * gain
                blocks, self.pending = self.pending, []
            else:
                blocks = [(first, dac_v)]
            for start, data in blocks:
                self._check_periodic(start, data)
        except TubeModalError as exc:
            self.fault(exc, sweep, first)
            self.pending = []
            return []
        self.last_block = time.monotonic()
        out = []
        for start, data in blocks:
            self.written = start + data.shape[0]
            out.append(
                signal_block(
                    start,
                    self._played(start, data.shape[0]) * gain_v_per_v,
                    self.node.sample_rate_hz,
                    names=self.node.device.output_names,
                    unit="V",
                    sweep_id=sweep,
                    frame_id=self.node.get_name(),
                )
            )
        return out

    def _played(self, first: int, count: int) -> np.ndarray:
        assert self.played is not None
        index = (first + np.arange(count)) % self.played.shape[1]
        return np.ascontiguousarray(self.played[:, index].T)

    def _check_periodic(self, first: int, data: np.ndarray) -> None:
        assert self.period is not None
        index = (first + np.arange(data.shape[0])) % self.period.shape[1]
        off = np.abs(data - self.period[:, index].T)
        worst = float(off.max(initial=0.0))
        if worst > 1e-9 * max(1.0, float(np.abs(self.period).max())):
            at = first + int(np.argmax(off.max(axis=1)))
            message = (
                f"the block at sample {first} does not repeat the period loaded ({worst:.3g} V "
                f"off at sample {at}): a frame instrument plays one period, over and over"
            )
            raise InstrumentError(message, 0, at)

    def finish_if_done(self) -> None:
        """Nothing: the boards play on after the last block is written, until the sensor
        has captured the last frame (the stream ends with its sweep, or when idle)."""

    def tick(self) -> list[Any]:
        """Poll every board while a stream plays (a board gone is a fault of the stream,
        named); end an idle stream (outputs off)."""
        out = [b for args in self.release() for b in self.take(*args)]
        if self.sweep_id is None:
            return out
        now = time.monotonic()
        if now - self.polled >= POLL_S:
            self.polled = now
            try:
                self.instrument.check()
            except TubeModalError as exc:
                self.fault(exc, self.sweep_id, self.written)
                return out
        if now - self.last_block > self.params.idle_s:
            self.end_idle()
        return out

    def report_watchdog(self) -> None:
        """A rack has no watchdog."""


class FrameInput(_Frames):
    """The sensor's input and the trigger on board 0 (see the module documentation)."""

    def __init__(self, node: Any, params: InstrumentParameters, m_per_v: float) -> None:
        super().__init__(node, params, open_redpitaya(params, outputs=False))
        self.m_per_v = m_per_v
        self.frames: dict[int, np.ndarray] = {}
        self.drive: list[np.ndarray] = []  # the first period's drive, as played
        self.early: list[tuple[int, int]] = []  # blocks before the first period was whole
        self.cycle = 0
        self.gaps: list[float] = []

    def take(self, block: Any) -> list[Any]:
        """The measurements to publish for one ``section_voltages`` block: none after a
        fault, or while the drive's first period is still coming (the blocks wait, then go
        out together, in order)."""
        from ..instruments.redpitaya_driver import FRAME, frame_phase

        first, sweep = int(block.first_sample), int(block.sweep_id)
        if self.stashed(sweep, block):
            return []
        count = len(block.data) // max(int(block.channels), 1)
        again = first == 0 and sweep == self.sweep_id and self.instrument.expecting
        self.last_block = time.monotonic()  # also while the first period is still coming
        try:
            if first == 0 and not again:  # (the first blocks sent again: captured again)
                self.end("a new stream starts")
                self.configure()
                self.instrument.stop()  # the last stream's period forgotten
                self.cycle = self.period_of(sweep)
                self.frames, self.drive, self.gaps, self.early = {}, [], [], []
                self.sweep_id, self.failed_sweep = sweep, None
                self.node.health.clear_error()
            if not self.instrument.expecting:
                self.drive.append(np.asarray(block.data, dtype=float).reshape(count, -1))
                self.early.append((first, count))
                stacked = np.concatenate(self.drive)
                if stacked.shape[0] < self.cycle:  # (at most a period: a frame's worth)
                    return []
                self.instrument.expect(self.cycle, frame_phase(stacked[: self.cycle].T))
                wanted, self.early, self.drive = self.early, [], []
            else:
                wanted = [(first, count)]
            measured = [(f, self._samples(f, n, FRAME)) for f, n in wanted]
        except TubeModalError as exc:
            self.fault(exc, sweep, first)
            return []
        self.last_block = time.monotonic()
        return [
            signal_block(
                f,
                samples.reshape(-1, 1) * self.m_per_v,
                self.node.sample_rate_hz,
                names=("measured_displacement",),
                unit="m",
                sweep_id=sweep,
                frame_id=self.node.get_name(),
            )
            for f, samples in measured
        ]

    def _samples(self, first: int, count: int, frame: int) -> np.ndarray:
        """The stream's samples ``first ..`` from the frames that hold them (captured as
        needed; the last two kept)."""
        out = np.empty(count)
        done = 0
        while done < count:
            index = (first + done) // frame
            if index not in self.frames:  # (a block sent again may need an old one again)
                captured = self.instrument.capture()
                for old in sorted(self.frames)[:-1]:
                    self.frames.pop(old)
                self.frames[index] = captured.sensor_v
                if math.isfinite(captured.gap_s):
                    self.gaps.append(captured.gap_s)
            offset = (first + done) - index * frame
            take = min(count - done, frame - offset)
            out[done : done + take] = self.frames[index][offset : offset + take]
            done += take
        return out

    def health(self) -> dict[str, Any]:
        """The frames of the stream and their gaps, for ``/diagnostics``."""
        if not self.gaps:
            return {"frames": len(self.frames)}
        return {
            "frames": len(self.gaps) + 1,
            "frame_gap_s": round(float(np.median(self.gaps)), 4),
            "frames_note": "the signal between frames is not measured",
        }

    def tick(self) -> list[Any]:
        """The measurements of blocks that waited for their sweep's status; end an idle
        stream."""
        out = [m for args in self.release() for m in self.take(*args)]
        if self.sweep_id is not None and time.monotonic() - self.last_block > self.params.idle_s:
            self.end_idle()
        return out

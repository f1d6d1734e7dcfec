"""A virtual NI-DAQmx device that is the bench, served over NI's gRPC Device Server protocol.

It implements the subset of ``nidaqmx_grpc.NiDAQmx`` (the stubs that ship in ``nidaqmx``) that
the real ``nidaqmx`` client issues for continuous, hardware-timed AO with regeneration off and
continuous AI on one sample clock with a shared start trigger. Device ``Dev1`` has
``Dev1/ao0:4`` (+-10 V, into the five amplifier channels of the bench) and ``Dev1/ai0``
(+-10 V, from the sensor: :data:`SENSOR_V_PER_M` volts per metre of measured displacement),
a watchdog timer (its AO expiration states; ``watchdog=False``: a device without one), a
sample clock up to :data:`MAX_RATE_HZ`, the terminals ``/Dev1/ai/StartTrigger`` and
``/Dev1/ao/StartTrigger``, output buffers and the sample counters NI-DAQmx keeps.

Time: with ``clock="virtual"`` the device advances as AI is read (AI sample k is made when it
is read, from AO samples up to k: deterministic, for tests); with ``"wall"`` it follows real
time from the start, so a host that writes too late underruns and one that reads too late
overruns. Sample k of AO and of AI are the same instant. The AO and the AI task may belong to
two sessions (two processes): AO armed on ``/Dev1/ai/StartTrigger`` starts with AI. A stopped
AO holds its last value; with the virtual clock, stopping it means "once what was written has
played" (its outputs then hold the last sample written, and AI still reads the samples up to
there), as a host that waits for the end of its output before it stops sees it. A task
started again counts from 0; a stopped AO's buffer empties when a new stream is written.

Errors travel as NI's server sends them: gRPC status UNKNOWN with trailing metadata
``ni-error: <code>`` (and ``ni-samps-per-chan-read``/``-written`` where NI sends them):
:data:`OUTPUT_UNDERRUN` (-200290), :data:`INPUT_OVERRUN` (-200279), :data:`NO_SUCH_CHANNEL`
(-200170), :data:`BAD_VALUE` (-200077) for a range or rate the device lacks,
:data:`EMPTY_BUFFER` (-200462) for AO started with nothing written, and :data:`NOT_MODELLED`
for a call or setting this device does not model (an RPC it lacks is UNIMPLEMENTED, as from
an older NI server).
"""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "BAD_VALUE",
    "EMPTY_BUFFER",
    "INPUT_OVERRUN",
    "MAX_RATE_HZ",
    "NOT_MODELLED",
    "NO_SUCH_CHANNEL",
    "OUTPUT_UNDERRUN",
    "SENSOR_V_PER_M",
    "VirtualDaq",
]

OUTPUT_UNDERRUN = -200290
INPUT_OVERRUN = -200279
NO_SUCH_CHANNEL = -200170
BAD_VALUE = -200077
EMPTY_BUFFER = -200462
NOT_MODELLED = -200197  # DAQmx: "the property or operation is not supported by this device"
WATCHDOG_EXPIRED = -201434  # DAQmx: a configuration failed because the watchdog timer expired
MAX_RATE_HZ = 2e6
RANGE_V = 10.0
AO_CHANNELS = 5
AI_CHANNELS = 1
SENSOR_V_PER_M = 10.0 / 50e-6
"""The sensor's output: +-10 V over its +-50 um range."""
DRIVER_VERSION = (2025, 3, 0)
_CHANNEL = re.compile(r"^/?(?P<dev>\w+)/(?P<kind>ao|ai)(?P<first>\d+)(?::(?P<last>\d+))?$")


class DaqmxError(Exception):
    """An NI-DAQmx error code with its message, sent as NI's server sends it."""

    def __init__(self, code: int, message: str, **metadata: int) -> None:
        super().__init__(message)
        self.code = code
        self.metadata = metadata


@dataclass
class _Task:
    name: str
    kind: str = ""  # "ao" or "ai" once a channel is added
    channels: list[str] = field(default_factory=list)
    rate_hz: float = 1000.0
    continuous: bool = False
    timed: bool = False  # a sample clock configured (else on demand: a write is output at once)
    buffer: int = 0
    clock_source: str = ""
    trigger: str = ""
    regenerate: bool = True
    state: str = "created"  # created, armed, running, stopped
    written: list[np.ndarray] = field(default_factory=list)  # (n, channels) blocks
    written_total: int = 0
    done_total: int = 0  # samples generated (AO) or acquired (AI)
    error: int = 0
    started_at: float = 0.0


class VirtualDaq:
    """The device: tasks, buffers and counters over ``bench`` (one AO per bench input)."""

    def __init__(self, bench: Any, *, clock: str = "virtual", watchdog: bool = True) -> None:
        if clock not in ("virtual", "wall"):
            raise ValueError(f"clock must be virtual or wall, got {clock!r}")
        self.bench = bench
        self.clock = clock
        self.tasks: dict[str, _Task] = {}
        self.lock = threading.RLock()
        self.last_ao = np.zeros(AO_CHANNELS)  # the outputs now: a stopped AO holds its value
        self.stopped_at_v: np.ndarray | None = None  # the outputs when AO last stopped
        # Watchdog timers: task -> [timeout s, expiration states, last fed (monotonic) or None]
        self.watchdogs: dict[str, list[Any]] = {}
        self.watchdog_expired = False
        self.has_watchdog = watchdog

    @classmethod
    def for_parameters(
        cls, path: str, *, clock: str = "virtual", watchdog: bool = True
    ) -> VirtualDaq:
        """The device whose analogue side is the bench the parameter file ``path``
        describes (as its plant_sim, amplifier and sensor would simulate it)."""
        from ..devices.bench import truth_from_file
        from ..physics.scanner import Scanner

        scanner = Scanner.from_file(path)
        truth = truth_from_file(path)
        return cls(truth.bench(scanner, truth.model(scanner)), clock=clock, watchdog=watchdog)

    # tasks ------------------------------------------------------------------------------
    def task(self, name: str) -> _Task:
        try:
            return self.tasks[name]
        except KeyError:
            raise DaqmxError(-200088, f"task {name!r} does not exist") from None

    def create(self, name: str) -> _Task:
        with self.lock:
            return self.tasks.setdefault(name, _Task(name))

    def add_channels(self, name: str, physical: str, low: float, high: float) -> None:
        with self.lock:
            task = self.task(name)
            channels = []
            for part in physical.split(","):
                found = _CHANNEL.match(part.strip())
                if found is None or found["dev"] != "Dev1":
                    raise DaqmxError(NO_SUCH_CHANNEL, f"physical channel {part!r} does not exist")
                first = int(found["first"])
                last = int(found["last"] or first)
                count = AO_CHANNELS if found["kind"] == "ao" else AI_CHANNELS
                if not 0 <= first <= last < count:
                    message = (
                        f"physical channel {part!r} does not exist: Dev1 has "
                        f"{found['kind']}0:{count - 1}"
                    )
                    raise DaqmxError(NO_SUCH_CHANNEL, message)
                if task.kind and task.kind != found["kind"]:
                    raise DaqmxError(NOT_MODELLED, "AO and AI channels in one task")
                task.kind = found["kind"]
                channels += [f"Dev1/{found['kind']}{k}" for k in range(first, last + 1)]
            if not (-RANGE_V <= low < high <= RANGE_V):
                message = f"range [{low:g}, {high:g}] V is not within the device's +-{RANGE_V:g} V"
                raise DaqmxError(BAD_VALUE, message)
            task.channels += channels

    def timing(self, name: str, source: str, rate: float, continuous: bool, buffer: int) -> None:
        with self.lock:
            task = self.task(name)
            if not 0 < rate <= MAX_RATE_HZ:
                message = (
                    f"sample clock rate {rate:g} S/s: the device allows up to {MAX_RATE_HZ:g}"
                )
                raise DaqmxError(BAD_VALUE, message)
            task.rate_hz, task.continuous, task.buffer = float(rate), continuous, int(buffer)
            task.timed = True
            task.clock_source = source

    def start(self, name: str) -> None:
        with self.lock:
            task = self.task(name)
            if task.kind == "watchdog":
                self.watchdogs[name][2] = time.monotonic()
                task.state = "running"
                return
            self._check_watchdogs()
            if self.watchdog_expired and task.kind == "ao":
                raise DaqmxError(WATCHDOG_EXPIRED, _MESSAGES[WATCHDOG_EXPIRED])
            if task.kind == "ao" and not task.regenerate and not task.written_total:
                raise DaqmxError(EMPTY_BUFFER, "AO cannot start: nothing written to its buffer")
            if task.trigger.endswith("/ai/StartTrigger"):
                task.state = "armed"
                return
            task.state = "running"
            task.started_at = time.monotonic()
            task.error = 0
            if task.kind == "ai":  # a new stream: the tube at rest, counting from 0
                task.done_total = 0
                self.bench.reset()
                for other in self.tasks.values():
                    if other.state == "armed" and other.trigger.endswith("/ai/StartTrigger"):
                        other.state, other.started_at = "running", task.started_at

    def stop(self, name: str) -> None:
        with self.lock:
            task = self.tasks.get(name)
            if task is None:
                return
            if name in self.watchdogs:  # a stopped watchdog timer never expires
                self.watchdogs[name][2] = None
            if task.kind == "ao" and task.state == "running":
                if self.clock == "wall":  # the samples generated by now, the rest never
                    _truncate(task.written, self._due(task) - task.done_total)
                self.stopped_at_v = task.written[-1][-1].copy() if task.written else self.last_ao
                self.last_ao = self.stopped_at_v.copy()
            task.state = "stopped"

    def clear(self, name: str) -> None:
        with self.lock:
            self.stop(name)
            self.tasks.pop(name, None)
            if self.watchdogs.pop(name, None) is not None:
                self.watchdog_expired = False  # clearing the task clears its expiration

    # streaming --------------------------------------------------------------------------
    def _ao(self) -> _Task | None:
        """The AO task the device generates from: armed or running, else the last stopped
        one with samples still to play (virtual clock)."""
        tasks = [t for t in self.tasks.values() if t.kind == "ao"]
        live = [t for t in tasks if t.state in ("armed", "running")]
        if live:
            return live[0]
        return next((t for t in tasks if t.written), tasks[0] if tasks else None)

    def _due(self, task: _Task) -> int:
        """Samples the device has clocked since AI started (wall clock)."""
        running = (t for t in self.tasks.values() if t.kind == "ai" and t.state == "running")
        ai = next(running, None)
        if ai is None:
            return task.done_total
        return int((time.monotonic() - ai.started_at) * ai.rate_hz)

    # the watchdog timer -----------------------------------------------------------------
    def create_watchdog(self, name: str, device: str, timeout_s: float) -> None:
        with self.lock:
            if device != "Dev1":
                raise DaqmxError(-200220, f"device {device!r} does not exist")
            if not self.has_watchdog:
                raise DaqmxError(NOT_MODELLED, "Dev1 has no watchdog timer")
            self.tasks.setdefault(name, _Task(name, kind="watchdog"))
            self.watchdogs[name] = [float(timeout_s), np.zeros(AO_CHANNELS), None]

    def watchdog_states(self, name: str, channels: str, states: np.ndarray) -> None:
        with self.lock:
            entry = self.watchdogs[name]
            for part, value in zip(channels.split(","), states, strict=False):
                found = _CHANNEL.match(part.strip())
                if found is None or found["kind"] != "ao" or int(found["first"]) >= AO_CHANNELS:
                    raise DaqmxError(NO_SUCH_CHANNEL, f"physical channel {part!r} does not exist")
                entry[1][int(found["first"])] = float(value)

    def feed_watchdog(self, name: str) -> None:
        with self.lock:
            self._check_watchdogs()
            if self.watchdog_expired:
                raise DaqmxError(WATCHDOG_EXPIRED, _MESSAGES[WATCHDOG_EXPIRED])
            self.watchdogs[name][2] = time.monotonic()

    def _check_watchdogs(self) -> None:
        """A watchdog not fed within its timeout expires: every output to its expiration
        state, every AO task in error."""
        now = time.monotonic()
        for timeout, states, fed in self.watchdogs.values():
            if fed is None or timeout < 0 or now - fed <= timeout or self.watchdog_expired:
                continue
            self.watchdog_expired = True
            self.last_ao = self.stopped_at_v = states.copy()
            for task in self.tasks.values():
                if task.kind == "ao":
                    task.written.clear()
                    task.state = "stopped"
                    task.error = WATCHDOG_EXPIRED

    def outputs_v(self) -> np.ndarray:
        """The five outputs' values now (read back from the device)."""
        with self.lock:
            self._check_watchdogs()
            ao = self._ao()
            if ao is not None and ao.state == "stopped" and ao.written:
                return ao.written[-1][-1].copy()
            return self.last_ao.copy()

    def write(self, name: str, data: np.ndarray) -> int:
        """Append ``data`` (n, channels) to an AO task's buffer."""
        with self.lock:
            task = self.task(name)
            self._advance_wall()
            self._check_watchdogs()
            if task.state == "stopped" and task.error != WATCHDOG_EXPIRED:  # a new stream
                task.written.clear()
                task.written_total = task.done_total = 0
                task.error = 0
            if task.error:
                raise DaqmxError(task.error, _MESSAGES[task.error], samps_per_chan_written=0)
            if np.abs(data).max(initial=0.0) > RANGE_V:
                message = f"a value of {np.abs(data).max():g} V is past the channel's range"
                raise DaqmxError(-200561, message, samps_per_chan_written=0)
            if task.kind == "ao" and not task.timed:  # on demand: out now
                self.last_ao = self.stopped_at_v = np.array(data[-1], dtype=float)
                return int(data.shape[0])
            task.written.append(np.array(data, dtype=float))
            task.written_total += data.shape[0]
            return int(data.shape[0])

    def _take_ao(self, ao: _Task | None, count: int) -> np.ndarray:
        """The next ``count`` AO samples the device generates (held on an underrun)."""
        out = np.empty((count, AO_CHANNELS))
        got = 0
        playing = ao is not None and ao.state in ("running", "stopped")
        while ao is not None and playing and got < count and ao.written:
            block = ao.written[0]
            take = min(count - got, block.shape[0])
            out[got : got + take, : block.shape[1]] = block[:take]
            ao.written[0] = block[take:]
            if not ao.written[0].shape[0]:
                ao.written.pop(0)
            got += take
        if ao is not None and playing:
            ao.done_total += got
        if ao is not None and ao.state == "running":
            if got < count and not ao.regenerate:
                ao.error = ao.error or OUTPUT_UNDERRUN
        if got:
            self.last_ao = out[got - 1].copy()
        out[got:] = self.last_ao
        return out

    def _advance_wall(self) -> None:
        """With the wall clock: the AO generated since the start (an underrun if short)."""
        ai = next((t for t in self.tasks.values() if t.kind == "ai"), None)
        ao = self._ao()
        if self.clock != "wall" or ai is None or ai.state != "running" or ao is None:
            return
        due = int((time.monotonic() - ai.started_at) * ai.rate_hz)
        if due > ao.done_total and ao.state == "running" and ao.written_total < due:
            ao.error = ao.error or OUTPUT_UNDERRUN

    def read(self, name: str, count: int, timeout_s: float) -> np.ndarray:
        """The next ``count`` AI samples (n, 1) in volts, made from the AO samples."""
        with self.lock:
            task = self.task(name)
            if task.state != "running":
                raise DaqmxError(-200473, "the AI task is not running")
            if task.error:
                raise DaqmxError(task.error, _MESSAGES[task.error], samps_per_chan_read=0)
        if self.clock == "wall":
            due = task.started_at + (task.done_total + count) / task.rate_hz
            wait = due - time.monotonic()
            if wait > timeout_s:
                raise DaqmxError(-200284, "the samples were not acquired within the timeout")
            if wait > 0:
                time.sleep(wait)
            behind = (time.monotonic() - task.started_at) * task.rate_hz - task.done_total
            if task.buffer and behind > task.buffer:
                task.error = INPUT_OVERRUN
                raise DaqmxError(INPUT_OVERRUN, _MESSAGES[INPUT_OVERRUN], samps_per_chan_read=0)
        with self.lock:
            self._advance_wall()
            drive = self._take_ao(self._ao(), count)
            _, _, measured = self.bench.step(task.done_total, drive)
            task.done_total += count
            volts = np.clip(measured.reshape(-1) * SENSOR_V_PER_M, -RANGE_V, RANGE_V)
            return volts.reshape(-1, 1)

    def counter(self, name: str, which: str) -> int:
        with self.lock:
            task = self.task(name)
            if which == "written":
                return task.written_total
            if task.kind == "ao" and task.state == "running" and self.clock == "wall":
                return max(task.done_total, min(self._due(task), task.written_total))
            return task.done_total

    def is_done(self, name: str) -> bool:
        with self.lock:
            task = self.task(name)
            self._advance_wall()
            if task.error:
                raise DaqmxError(task.error, _MESSAGES[task.error])
            return task.state == "stopped"


def _truncate(blocks: list[np.ndarray], keep: int) -> None:
    """Keep the first ``keep`` samples of a queue of blocks."""
    kept = 0
    for k, block in enumerate(blocks):
        if kept + block.shape[0] >= keep:
            blocks[k] = block[: max(keep - kept, 0)]
            del blocks[k + 1 :]
            break
        kept += block.shape[0]
    while blocks and not blocks[-1].shape[0]:
        blocks.pop()


_MESSAGES = {
    WATCHDOG_EXPIRED: "the watchdog timer expired: the outputs are at their expiration states",
    OUTPUT_UNDERRUN: "the application is not able to keep up with the hardware: output underrun",
    INPUT_OVERRUN: "the application is not able to keep up with the hardware acquisition: the "
    "samples were overwritten before they were read (input overrun)",
}

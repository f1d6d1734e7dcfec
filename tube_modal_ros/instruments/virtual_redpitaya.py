"""A virtual rack of Red Pitaya boards that is the bench: the boards' generators,
acquisitions and daisy chain, and their analogue side. :mod:`.redpitaya_scpi` serves it over
the stock SCPI server's protocol (TCP, one port per board, one thread per connection).

Each board has two fast outputs (an arbitrary waveform of up to :data:`BUFFER` values in
+-1 V, played periodically at ``SOUR#:FREQ:FIX``, times ``SOUR#:VOLT``) and two fast inputs
(:data:`BUFFER`-sample capture buffers at 125 MHz / decimation, +-1 V on LV, +-20 V on HV,
14-bit). The analogue side is the bench of a parameter file: output ``k`` of board ``b``
drives amplifier input ``2 b + k`` (through a line driver of :attr:`VirtualRack.output_gain`
volts per volt), the sensor (:data:`SENSOR_V_PER_M`) reaches input 1 of board 0 through an
attenuator of :attr:`VirtualRack.input_gain`, and the one output left over (the last of the
last board) is wired to input 2 of board 0 (a loopback that shows board-to-board skew).

What the server does, as the real one does: commands end with CRLF only (a bare LF ends
nothing); a query that fails sends no reply and a command that fails leaves an entry in the
error queue (``SYST:ERR:NEXT?``) and bit 0x4 in ``*STB?``; waveform values past +-1 V are
clipped silently; ``ACQ:DEC`` takes powers of two, ``ACQ:DEC:F`` 1, 2, 4, 8 and 16..65536;
``SOUR#:FREQ:FIX`` is parsed as a C float; the buffer holds the samples from ``DLY - 8192``
to ``DLY + 8192`` after the trigger (``ACQ:TRig:DLY``); ``ACQ:TRig:STAT?`` is ``TD`` once the
trigger source is disabled (after the trigger, and after a reset) and ``WAIT`` while armed;
``ACQ:TRig:FILL?`` is 1 once the buffer has filled in real time; data read before that is
the stale buffer, without an error. Slaves take the master's clock only with
``DAISY:SYNC:CLK ON`` (else their clock is off by :attr:`VirtualRack.clock_ppm`) and its
trigger only with ``DAISY:SYNC:TRig ON`` on them and ``DAISY:TRig:Out:ENable ON`` on every
board before them (their generators on ``EXT_PE``).

Time: each trigger starts the generators from the start of their waveform, on a tube at
rest (what rang before decays within the settling periods a capture skips). Misuses the
real server lets pass silently are kept in :attr:`VirtualRack.violations` (data read
before the buffer filled, values clipped, a waveform loaded while a capture was filling);
every command each board received is in :attr:`VirtualRack.transcript`, and every line as it
came over the wire, terminator and all, in :attr:`VirtualRack.wire`.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..arrays import Array

__all__ = [
    "ADC_HZ",
    "BUFFER",
    "SENSOR_V_PER_M",
    "Connection",
    "ScpiError",
    "VirtualRack",
]

ADC_HZ = 125e6
BUFFER = 16384
BITS = 14
SENSOR_V_PER_M = 10.0 / 50e-6
"""The sensor's output: +-10 V over its +-50 um range (as on the virtual NI device)."""
IDN = "REDPITAYA,INSTR2020,2.07-48,tube_modal_ros-virtual"
KEPT_LINES = 4096  # of the transcript: a rack served for hours keeps the last ones
MAX_LINE = 1 << 20  # bytes without a CRLF after which a connection is dropped
DEC_POWERS = tuple(2**k for k in range(17))
INPUT_RANGE = {"LV": 1.0, "HV": 20.0}
TRIGGERS = (
    "DISABLED",
    "NOW",
    "CH1_PE",
    "CH1_NE",
    "CH2_PE",
    "CH2_NE",
    "EXT_PE",
    "EXT_NE",
    "AWG_PE",
    "AWG_NE",
)
GEN_TRIGGERS = ("INT", "EXT_PE", "EXT_NE", "GATED")
FUNCTIONS = ("SINE", "SQUARE", "TRIANGLE", "SAWU", "SAWD", "PWM", "ARBITRARY", "DC", "DC_NEG")
# SCPI errors (the scpi-parser's codes)
UNDEFINED_HEADER = -113
MISSING_PARAMETER = -109
DATA_OUT_OF_RANGE = -222
EXECUTION_ERROR = -200
_ERRORS = {
    UNDEFINED_HEADER: "Undefined header",
    MISSING_PARAMETER: "Missing parameter",
    DATA_OUT_OF_RANGE: "Data out of range",
    EXECUTION_ERROR: "Execution error",
}


class ScpiError(Exception):
    """A command that fails: the code goes into the connection's error queue."""

    def __init__(self, code: int, detail: str = "") -> None:
        super().__init__(detail or _ERRORS.get(code, "Error"))
        self.code = code


def _dac(values: Array) -> Array:
    """Values as the 14-bit DAC plays them: clipped to +-1 V, on its grid."""
    step = 2.0 ** (1 - BITS)
    return np.clip(np.round(np.clip(values, -1.0, 1.0) / step) * step, -1.0, 1.0 - step)


def _adc(volts: Array, full_scale: float) -> Array:
    """Volts as a 14-bit ADC of +-``full_scale`` reads them (clipped at its range)."""
    step = full_scale * 2.0 ** (1 - BITS)
    return np.clip(np.round(volts / step), -(2 ** (BITS - 1)), 2 ** (BITS - 1) - 1) * step


@dataclass
class Generator:
    function: str = "SINE"
    data: Array = field(default_factory=lambda: np.zeros(BUFFER))
    frequency_hz: float = 1000.0
    amplitude_v: float = 1.0
    offset_v: float = 0.0
    on: bool = False
    trigger: str = "INT"
    started: bool = False  # triggered since the last reset
    burst: bool = False  # else continuous
    cycles: int = 1  # periods per burst
    repetitions: int = 1
    init_v: float = 0.0  # before a burst
    last_v: float = 0.0  # after it


@dataclass
class Acquisition:
    decimation: int = 1
    units: str = "VOLTS"
    trigger: str = "DISABLED"
    delay: int = 0
    running: bool = False
    gain: list[str] = field(default_factory=lambda: ["LV", "LV"])
    buffers: Array = field(default_factory=lambda: np.zeros((2, BUFFER)))
    triggered_at: float = 0.0  # monotonic time of the last trigger
    fill_s: float = 0.0  # how long the buffer takes to fill after it
    filling: bool = False


@dataclass
class Board:
    index: int
    generators: list[Generator] = field(default_factory=lambda: [Generator(), Generator()])
    acquisition: Acquisition = field(default_factory=Acquisition)
    sync_clock: bool = False
    sync_trigger: bool = False
    trigger_out: bool = False
    trigger_out_source: str = "DAC"
    present: bool = True


class Connection:
    """One client's context: its error queue and data format (the server keeps them per
    connection), and what it has received but not parsed yet."""

    def __init__(self, board: int = 0, request: socket.socket | None = None) -> None:
        self.errors: deque[tuple[int, str]] = deque(maxlen=64)
        self.binary = False
        self.board = board
        self.request = request
        self.unparsed = b""  # received, not yet through the parser

    def waiting(self) -> bytes:
        """What was received or waits in the socket, not yet parsed."""
        waiting = self.unparsed
        if self.request is not None:
            try:
                ready, _, _ = select.select([self.request], [], [], 0)
                if ready:
                    waiting += self.request.recv(1 << 16, socket.MSG_PEEK)
            except (OSError, ValueError):
                pass
        return waiting


def _changes_state(waiting: bytes) -> bool:
    """Whether unparsed input holds more than whole queries (a query changes nothing)."""
    *lines, rest = waiting.split(b"\r\n")
    return bool(rest) or any(not line.strip().endswith(b"?") for line in lines if line.strip())


class VirtualRack:
    """``boards`` boards over ``bench`` (one amplifier input per output, in order).

    Parameters
    ----------
    bench_for_rate
        Sample rate -> the bench at that rate (the analogue side is simulated at the ADC's
        rate).
    output_gain
        Volts at the amplifier input per volt of a board's output (the line driver).
    input_gain
        Volts at board 0's input 1 per volt of the sensor's output (the attenuator).
    clock_ppm
        Each board's own clock error; a board synchronised to the master's clock has none.
    fill_scale
        The real time a buffer takes to fill, over the time its samples span.
    noise_seed
        With the sensor's seed and the capture's number, the sensor noise of a capture.
    loopback_delay_samples, loopback_gain
        The loopback's delay (DAC and ADC; a fraction of a sample is a band-limited delay
        over the buffer) and gain, as
        ``bench/hil_redpitaya.py`` measures them on boards.
    """

    def __init__(
        self,
        bench_for_rate: Callable[[float], Any],
        *,
        boards: int = 3,
        sections: int = 5,
        output_gain: float = 10.0,
        input_gain: float = 1.0,
        clock_ppm: tuple[float, ...] = (0.0, 40.0, -60.0),
        fill_scale: float = 1.0,
        noise_seed: int = 0,
        loopback_delay_samples: float = 0.0,
        loopback_gain: float = 1.0,
    ) -> None:
        if not 1 <= boards <= 3:
            message = f"a rack has 1 to 3 boards, got {boards}"
            raise ValueError(message)
        self.bench_for_rate = bench_for_rate
        self.boards = [Board(k) for k in range(boards)]
        self.sections = min(sections, 2 * boards)
        self.output_gain = float(output_gain)
        self.input_gain = float(input_gain)
        self.clock_ppm = tuple(clock_ppm) + (0.0,) * boards
        self.fill_scale = float(fill_scale)
        self.lock = threading.RLock()
        self.violations: list[str] = []
        # the last commands each board received, and the lines as they came (with CRLF)
        self.transcript: deque[tuple[int, str]] = deque(maxlen=KEPT_LINES)
        self.wire: deque[tuple[int, bytes]] = deque(maxlen=KEPT_LINES)
        self._benches: dict[float, Any] = {}
        self.captures = 0
        self.noise_seed = int(noise_seed)
        self.loopback_delay_samples = float(loopback_delay_samples)
        self.loopback_gain = float(loopback_gain)
        self.connections: set[Connection] = set()

    @classmethod
    def for_parameters(cls, path: str, **options: Any) -> VirtualRack:
        """The rack whose analogue side is the bench of the parameter file ``path``."""
        from ..devices.bench import truth_from_file
        from ..physics.scanner import Scanner

        scanner = Scanner.from_file(path)
        truth = truth_from_file(path)
        model = truth.model(scanner)

        def bench(rate_hz: float) -> Any:
            from dataclasses import replace

            amplifier = {**dict(truth.amplifier), "sample_rate_hz": rate_hz}
            return replace(truth, amplifier=amplifier).bench(scanner, model)

        options.setdefault("sections", scanner.n_sections)
        return cls(bench, **options)

    # the analogue side -------------------------------------------------------------------
    def _bench(self, rate_hz: float) -> Any:
        if rate_hz not in self._benches:
            self._benches[rate_hz] = self.bench_for_rate(rate_hz)
        return self._benches[rate_hz]

    def _reaches(self, board: int, what: str) -> bool:
        """Whether the master's trigger (or clock) reaches ``board`` over the daisy chain."""
        for k in range(1, board + 1):
            this = self.boards[k]
            if what == "trigger" and not (this.sync_trigger and self.boards[k - 1].trigger_out):
                return False
            if what == "clock" and not this.sync_clock:
                return False
        return True

    def _output(self, board: int, channel: int, n: NDArray[Any], rate_hz: float) -> Array:
        """What output ``channel`` of ``board`` plays at the ADC samples ``n`` after the
        trigger: 0 V where it is off or its board is gone; before the trigger and where the
        generator did not start, its initial value; after a burst, its last value."""
        gen = self.boards[board].generators[channel]
        if not (gen.on and self.boards[board].present):
            return np.zeros(n.shape)
        if not gen.started:
            return np.full(n.shape, _dac(np.asarray(gen.init_v)))
        ppm = 0.0 if self._reaches(board, "clock") else self.clock_ppm[board]
        time_s = n * (1 + ppm * 1e-6) / rate_hz
        step = np.floor(time_s * float(gen.frequency_hz) * BUFFER + 1e-9).astype(np.int64)
        if gen.function == "DC":
            wave = np.ones(n.shape)
        elif gen.function == "ARBITRARY":
            wave = gen.data[step % BUFFER]
        else:
            wave = np.sin(2 * math.pi * (step % BUFFER) / BUFFER)
        out = _dac(wave * gen.amplitude_v + gen.offset_v)
        out = np.where(n >= 0, out, _dac(np.asarray(gen.init_v)))
        if gen.burst:
            out = np.where(
                step >= gen.cycles * gen.repetitions * BUFFER, _dac(np.asarray(gen.last_v)), out
            )
        return out

    def _capture(self, delay: int, rate_hz: float) -> Array:
        """Board 0's two inputs over the samples ``delay - 8192 .. + BUFFER`` after the
        trigger (2, BUFFER) in volts, before the ADC."""
        first = delay - BUFFER // 2
        start = min(first, 0)
        n = np.arange(start, first + BUFFER)
        drive = np.zeros((n.size, self.sections))
        for j in range(self.sections):
            drive[:, j] = self._output(j // 2, j % 2, n, rate_hz) * self.output_gain
        bench = self._bench(rate_hz)
        bench.reset()
        self.captures += 1
        bench.sensor.reseed(self.noise_seed, self.captures)
        measured = np.concatenate(
            [
                bench.step(int(k), drive[k : k + 65536])[2].reshape(-1)
                for k in range(0, n.size, 65536)
            ]
        )
        keep = slice(first - start, first - start + BUFFER)
        sensor = measured[keep] * SENSOR_V_PER_M * self.input_gain
        spare = 2 * len(self.boards) - 1
        if spare >= self.sections:
            whole = math.floor(self.loopback_delay_samples)
            loop = self._output(spare // 2, spare % 2, n[keep] - whole, rate_hz)
            part = self.loopback_delay_samples - whole
            if part:  # the analogue path's fraction of a sample, as a band-limited delay
                omega = 2 * math.pi * np.fft.rfftfreq(BUFFER)
                loop = np.fft.irfft(np.fft.rfft(loop) * np.exp(-1j * omega * part), BUFFER)
            loop = loop * self.loopback_gain
        else:
            loop = np.zeros(BUFFER)
        return np.vstack([sensor, loop])

    def trigger(self, board: int, channels: tuple[int, ...]) -> None:
        """``SOUR#:TRig:INT`` on ``board``: its generators on INT start, the slaves' on
        EXT_PE where the trigger reaches them, and the acquisitions armed on them fire."""
        with self.lock:
            started = []
            for k in channels:
                gen = self.boards[board].generators[k]
                if gen.trigger == "INT":
                    gen.started = True
                    started.append(board)
            if board == 0 and started and self.boards[0].trigger_out:
                for b in range(1, len(self.boards)):
                    if self._reaches(b, "trigger") and self.boards[b].present:
                        for gen in self.boards[b].generators:
                            if gen.trigger == "EXT_PE":
                                gen.started = True
                        self._fire(b, "EXT_PE")
            if started:
                self._fire(board, "AWG_PE")

    def _fire(self, board: int, source: str) -> None:
        acq = self.boards[board].acquisition
        if not acq.running or acq.trigger != source:
            return
        rate = ADC_HZ / acq.decimation
        if board == 0:
            volts = self._capture(acq.delay, rate)
            for c in range(2):
                acq.buffers[c] = _adc(volts[c], INPUT_RANGE[acq.gain[c]])
        acq.trigger = "DISABLED"
        acq.triggered_at = time.monotonic()
        acq.fill_s = self.fill_scale * (max(acq.delay, 0) + BUFFER // 2) / rate
        acq.filling = True

    def now(self, board: int) -> None:
        """``ACQ:TRig NOW``: a capture at once (of the outputs as they are, on board 0)."""
        with self.lock:
            acq = self.boards[board].acquisition
            acq.trigger = "NOW"
            self._fire(board, "NOW")

    def unparsed(self, current: Connection) -> list[tuple[int, int]]:
        """(board, bytes) of every other connection with commands not yet parsed (whole
        queries aside: they change nothing)."""
        found = []
        for connection in list(self.connections):
            if connection is not current:
                waiting = connection.waiting()
                if _changes_state(waiting):
                    found.append((connection.board, len(waiting)))
        return found

    def filled(self, board: int) -> bool:
        acq = self.boards[board].acquisition
        if acq.filling and time.monotonic() - acq.triggered_at >= acq.fill_s:
            acq.filling = False
        return acq.trigger == "DISABLED" and acq.triggered_at > 0 and not acq.filling

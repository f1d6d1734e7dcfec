"""A virtual rack of Red Pitaya boards that is the bench, served over the stock SCPI server's
protocol (TCP, one port per board, one thread per connection).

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
every command each board received is in :attr:`VirtualRack.transcript`.
"""

from __future__ import annotations

import math
import re
import select
import socket
import socketserver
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
    "VirtualRack",
    "serve_rack",
]

ADC_HZ = 125e6
BUFFER = 16384
BITS = 14
SENSOR_V_PER_M = 10.0 / 50e-6
"""The sensor's output: +-10 V over its +-50 um range (as on the virtual NI device)."""
IDN = "REDPITAYA,INSTR2020,2.07-48,tube_modal_ros-virtual"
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
class _Generator:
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
class _Acquisition:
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
class _Board:
    index: int
    generators: list[_Generator] = field(default_factory=lambda: [_Generator(), _Generator()])
    acquisition: _Acquisition = field(default_factory=_Acquisition)
    sync_clock: bool = False
    sync_trigger: bool = False
    trigger_out: bool = False
    trigger_out_source: str = "DAC"
    present: bool = True


class _Connection:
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
        self.boards = [_Board(k) for k in range(boards)]
        self.sections = min(sections, 2 * boards)
        self.output_gain = float(output_gain)
        self.input_gain = float(input_gain)
        self.clock_ppm = tuple(clock_ppm) + (0.0,) * boards
        self.fill_scale = float(fill_scale)
        self.lock = threading.RLock()
        self.violations: list[str] = []
        self.transcript: list[tuple[int, str]] = []
        self._benches: dict[float, Any] = {}
        self.captures = 0
        self.noise_seed = int(noise_seed)
        self.loopback_delay_samples = float(loopback_delay_samples)
        self.loopback_gain = float(loopback_gain)
        self.connections: set[_Connection] = set()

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

    def unparsed(self, current: _Connection) -> list[tuple[int, int]]:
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

    # SCPI ---------------------------------------------------------------------------------
    def handle(self, board: int, connection: _Connection, line: str) -> bytes | None:
        """One command line (``;``-separated commands): the reply bytes, or ``None``."""
        replies: list[bytes] = []
        for command in (c.strip() for c in line.split(";")):
            if not command:
                continue
            with self.lock:
                self.transcript.append((board, command))
            try:
                reply = self._command(board, connection, command.lstrip(":"))
            except ScpiError as fault:
                connection.errors.append((fault.code, str(fault)))
                continue
            if reply is not None:
                replies.append(reply)
        if not replies:
            return None
        return b";".join(replies) + b"\r\n"

    def _command(self, board: int, connection: _Connection, text: str) -> bytes | None:
        header, _, argument = text.partition(" ")
        argument = argument.strip()
        key = header.upper()
        for pattern, method in _TABLE:
            match = pattern.fullmatch(key)
            if match:
                return method(self, board, connection, match, argument)
        raise ScpiError(UNDEFINED_HEADER, f"Undefined header;{header}")


def _on_off(argument: str) -> bool:
    value = argument.upper()
    if value in ("ON", "1"):
        return True
    if value in ("OFF", "0"):
        return False
    raise ScpiError(MISSING_PARAMETER, f"expected ON or OFF, got {argument!r}")


def _int(argument: str) -> int:
    try:
        return int(argument)
    except ValueError:
        raise ScpiError(MISSING_PARAMETER, f"expected an integer, got {argument!r}") from None


def _float32(argument: str) -> float:
    try:
        return float(np.float32(float(argument)))
    except ValueError:
        raise ScpiError(MISSING_PARAMETER, f"expected a number, got {argument!r}") from None


def _choice(argument: str, allowed: tuple[str, ...]) -> str:
    value = argument.upper()
    if value not in allowed:
        raise ScpiError(MISSING_PARAMETER, f"{argument!r} is not one of {', '.join(allowed)}")
    return value


def _channel(match: re.Match[str]) -> int:
    number = int(match.group("ch"))
    if number not in (1, 2):
        raise ScpiError(UNDEFINED_HEADER, f"no channel {number}")
    return number - 1


def _channels(match: re.Match[str]) -> tuple[int, ...]:
    return (0, 1) if not match.groupdict().get("ch") else (_channel(match),)


def _text(value: object) -> bytes:
    return str(value).encode()


Handler = Callable[[VirtualRack, int, _Connection, "re.Match[str]", str], "bytes | None"]
_TABLE: list[tuple[re.Pattern[str], Handler]] = []


def _scpi(*patterns: str) -> Callable[[Handler], Handler]:
    """Register a handler for SCPI headers written with short and long forms:
    ``SOUR(CE)?(?P<ch>\\d)`` and the like (matched on the upper-cased header)."""

    def register(method: Handler) -> Handler:
        for pattern in patterns:
            _TABLE.append((re.compile(pattern), method))
        return method

    return register


_SOUR = r"SOUR(?:CE)?(?P<ch>\d)"
_SOURS = r"SOUR(?:CE)?(?P<ch>\d)?"
_TRIG = r"TR(?:IG(?:GER)?)?"


@_scpi(r"\*IDN\?")
def _idn(rack: VirtualRack, board: int, *_: Any) -> bytes:
    return _text(f"{IDN}-board-{board}")


@_scpi(r"\*STB\?")
def _stb(rack: VirtualRack, board: int, connection: _Connection, *_: Any) -> bytes:
    return _text(4 if connection.errors else 0)


@_scpi(r"\*OPC\?")
def _opc(*_: Any) -> bytes:
    return b"1"


@_scpi(r"\*CLS")
def _cls(rack: VirtualRack, board: int, connection: _Connection, *_: Any) -> None:
    connection.errors.clear()


@_scpi(r"SYST(?:EM)?:ERR(?:OR)?(?::NEXT)?\?")
def _error(rack: VirtualRack, board: int, connection: _Connection, *_: Any) -> bytes:
    if not connection.errors:
        return b'0,"No error"'
    code, text = connection.errors.popleft()
    return _text(f'{code},"{text}"')


@_scpi(r"\*RST")
def _reset(rack: VirtualRack, board: int, *_: Any) -> None:
    with rack.lock:
        present = rack.boards[board].present
        rack.boards[board] = _Board(board, present=present)


@_scpi(r"GEN:RST")
def _gen_reset(rack: VirtualRack, board: int, *_: Any) -> None:
    with rack.lock:
        rack.boards[board].generators = [_Generator(), _Generator()]


@_scpi(_SOUR + r":FUNC")
def _function(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    rack.boards[board].generators[_channel(match)].function = _choice(argument, FUNCTIONS)


@_scpi(_SOUR + r":TRAC(?:E)?:DATA:DATA")
def _trace(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    try:
        values = np.array([float(v) for v in argument.split(",")], dtype=np.float32)
    except ValueError:
        raise ScpiError(MISSING_PARAMETER, "waveform values must be numbers") from None
    if not 0 < values.size <= BUFFER:
        raise ScpiError(DATA_OUT_OF_RANGE, f"{values.size} values, at most {BUFFER}")
    with rack.lock:
        if np.abs(values).max() > 1.0:
            rack.violations.append(
                f"board {board}: output {_channel(match) + 1} waveform past +-1 V "
                f"(up to {np.abs(values).max():.4g}), clipped"
            )
        acq = rack.boards[0].acquisition
        if acq.filling and not rack.filled(0):
            rack.violations.append(f"board {board}: a waveform loaded while a capture was filling")
        data = np.interp(
            np.arange(BUFFER) * values.size / BUFFER, np.arange(values.size), values
        )  # the server stretches a shorter waveform over the buffer
        rack.boards[board].generators[_channel(match)].data = np.clip(data, -1.0, 1.0)


@_scpi(_SOUR + r":FREQ(?:UENCY)?:FIX")
def _frequency(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _float32(argument)
    if not 0 < value <= 62.5e6:
        raise ScpiError(DATA_OUT_OF_RANGE, f"frequency {argument}")
    rack.boards[board].generators[_channel(match)].frequency_hz = value


@_scpi(_SOUR + r":VOLT(?:AGE)?(?::IMM(?:EDIATE)?)?(?::AMPL(?:ITUDE)?)?")
def _amplitude(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _float32(argument)
    if not 0 <= value <= 1.0:
        raise ScpiError(DATA_OUT_OF_RANGE, f"amplitude {argument}")
    rack.boards[board].generators[_channel(match)].amplitude_v = value


@_scpi(_SOUR + r":VOLT(?:AGE)?:OFFS(?:ET)?")
def _offset(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _float32(argument)
    if not -1.0 <= value <= 1.0:
        raise ScpiError(DATA_OUT_OF_RANGE, f"offset {argument}")
    rack.boards[board].generators[_channel(match)].offset_v = value


@_scpi(_SOUR + r":BURS(?:T)?:STAT(?:E)?")
def _burst_state(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _choice(argument, ("BURST", "CONTINUOUS"))
    rack.boards[board].generators[_channel(match)].burst = value == "BURST"


@_scpi(_SOUR + r":BURS(?:T)?:NCYC")
def _burst_cycles(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _int(argument)
    if not 1 <= value <= 50000:
        raise ScpiError(DATA_OUT_OF_RANGE, f"burst cycles {value}, 1..50000")
    rack.boards[board].generators[_channel(match)].cycles = value


@_scpi(_SOUR + r":BURS(?:T)?:NOR")
def _burst_repetitions(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _int(argument)
    if not 1 <= value <= 50000:
        raise ScpiError(DATA_OUT_OF_RANGE, f"burst repetitions {value}, 1..50000")
    rack.boards[board].generators[_channel(match)].repetitions = value


@_scpi(_SOUR + r":(?:BURS(?:T)?:)?INITV(?:ALUE)?")
def _init_value(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _float32(argument)
    if not -1.0 <= value <= 1.0:
        raise ScpiError(DATA_OUT_OF_RANGE, f"initial value {argument}")
    rack.boards[board].generators[_channel(match)].init_v = value


@_scpi(_SOUR + r":BURS(?:T)?:LASTV(?:ALUE)?")
def _last_value(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _float32(argument)
    if not -1.0 <= value <= 1.0:
        raise ScpiError(DATA_OUT_OF_RANGE, f"last value {argument}")
    rack.boards[board].generators[_channel(match)].last_v = value


@_scpi(r"OUTPUT(?P<ch>\d)?:STATE")
def _output_state(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    on = _on_off(argument)
    for k in _channels(match):
        gen = rack.boards[board].generators[k]
        gen.on = on
        if not on:
            gen.started = False


@_scpi(_SOURS + r":" + _TRIG + r":SOUR(?:CE)?")
def _gen_trigger(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    value = _choice(argument, GEN_TRIGGERS)
    for k in _channels(match):
        rack.boards[board].generators[k].trigger = value


@_scpi(_SOURS + r":" + _TRIG + r":INT")
def _gen_fire(rack: VirtualRack, board: int, conn: _Connection, match: Any, _a: str) -> None:
    for other, unread in rack.unparsed(conn):
        rack.violations.append(
            f"board {other}: {unread} bytes not yet parsed when board {board} triggered "
            "(a write raced the trigger: no query barrier)"
        )
    rack.trigger(board, _channels(match))


@_scpi(r"ACQ:RST")
def _acq_reset(rack: VirtualRack, board: int, connection: _Connection, *_: Any) -> None:
    with rack.lock:
        rack.boards[board].acquisition = _Acquisition()
    connection.binary = False


@_scpi(r"ACQ:DEC")
def _decimation(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    value = _int(argument)
    if value not in DEC_POWERS:
        raise ScpiError(MISSING_PARAMETER, f"decimation {value} is not a power of two")
    rack.boards[board].acquisition.decimation = value


@_scpi(r"ACQ:DEC:F(?:ACTOR)?")
def _decimation_factor(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    value = _int(argument)
    if value not in (1, 2, 4, 8) and not 16 <= value <= 65536:
        raise ScpiError(EXECUTION_ERROR, f"decimation factor {value}")
    rack.boards[board].acquisition.decimation = value


@_scpi(r"ACQ:DEC(?::F(?:ACTOR)?)?\?")
def _decimation_query(rack: VirtualRack, board: int, *_: Any) -> bytes:
    return _text(rack.boards[board].acquisition.decimation)


@_scpi(r"ACQ:DATA:UNITS")
def _units(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    rack.boards[board].acquisition.units = _choice(argument, ("VOLTS", "RAW"))


@_scpi(r"ACQ:DATA:FORMAT")
def _format(rack: VirtualRack, board: int, conn: _Connection, _m: Any, argument: str) -> None:
    conn.binary = _choice(argument, ("BIN", "ASCII")) == "BIN"


@_scpi(r"ACQ:SOUR(?P<ch>\d):GAIN")
def _gain(rack: VirtualRack, board: int, _c: Any, match: Any, argument: str) -> None:
    rack.boards[board].acquisition.gain[_channel(match)] = _choice(argument, ("LV", "HV"))


@_scpi(r"ACQ:" + _TRIG + r":DLY")
def _delay(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    rack.boards[board].acquisition.delay = _int(argument) if argument else 0


@_scpi(r"ACQ:" + _TRIG + r":DLY\?")
def _delay_query(rack: VirtualRack, board: int, *_: Any) -> bytes:
    return _text(rack.boards[board].acquisition.delay)


@_scpi(r"ACQ:START")
def _start(rack: VirtualRack, board: int, *_: Any) -> None:
    rack.boards[board].acquisition.running = True


@_scpi(r"ACQ:STOP")
def _stop(rack: VirtualRack, board: int, *_: Any) -> None:
    rack.boards[board].acquisition.running = False


@_scpi(r"ACQ:" + _TRIG)
def _acq_trigger(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    value = _choice(argument, TRIGGERS)
    if value == "NOW":
        rack.now(board)
        return
    with rack.lock:
        acq = rack.boards[board].acquisition
        acq.trigger = value
        acq.triggered_at = 0.0
        acq.filling = False


@_scpi(r"ACQ:" + _TRIG + r":STAT\?")
def _trigger_state(rack: VirtualRack, board: int, *_: Any) -> bytes:
    return b"TD" if rack.boards[board].acquisition.trigger == "DISABLED" else b"WAIT"


@_scpi(r"ACQ:" + _TRIG + r":FILL\?")
def _fill(rack: VirtualRack, board: int, *_: Any) -> bytes:
    with rack.lock:
        return b"1" if rack.filled(board) else b"0"


@_scpi(r"ACQ:BUF:SIZE\?")
def _size(*_: Any) -> bytes:
    return _text(BUFFER)


@_scpi(r"ACQ:SOUR(?P<ch>\d):DATA\?")
def _data(rack: VirtualRack, board: int, connection: _Connection, match: Any, _a: str) -> bytes:
    channel = _channel(match)
    with rack.lock:
        acq = rack.boards[board].acquisition
        if not rack.filled(board):
            rack.violations.append(
                f"board {board}: ACQ:SOUR{channel + 1}:DATA? before the buffer filled "
                "(stale data returned)"
            )
        volts = acq.buffers[channel].copy()
        full_scale = INPUT_RANGE[acq.gain[channel]]
        raw = acq.units == "RAW"
    values = np.round(volts / full_scale * 2 ** (BITS - 1)) if raw else volts
    if connection.binary:
        payload = (values.astype(">i2") if raw else values.astype(">f4")).tobytes()
        size = str(len(payload)).encode()
        return b"#" + str(len(size)).encode() + size + payload
    text = ",".join(f"{int(v)}" if raw else f"{v:.7g}" for v in values)
    return ("{" + text + "}").encode()


@_scpi(r"DAISY:SYNC:TR(?:IG)?")
def _sync_trigger(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    rack.boards[board].sync_trigger = _on_off(argument)


@_scpi(r"DAISY:SYNC:CLK")
def _sync_clock(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    rack.boards[board].sync_clock = _on_off(argument)


@_scpi(r"DAISY:TR(?:IG)?:O(?:UT)?:EN(?:ABLE)?")
def _trigger_out(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    rack.boards[board].trigger_out = _on_off(argument)


@_scpi(r"DAISY:TR(?:IG)?:O(?:UT)?:SOUR(?:CE)?")
def _trigger_out_source(rack: VirtualRack, board: int, _c: Any, _m: Any, argument: str) -> None:
    rack.boards[board].trigger_out_source = _choice(argument, ("ADC", "DAC"))


@_scpi(r"DAISY:SYNC:TR(?:IG)?\?", r"DAISY:SYNC:CLK\?", r"DAISY:TR(?:IG)?:O(?:UT)?:EN(?:ABLE)?\?")
def _daisy_query(rack: VirtualRack, board: int, _c: Any, match: Any, _a: str) -> bytes:
    this = rack.boards[board]
    text = match.group(0)
    value = (
        this.sync_clock
        if "CLK" in text
        else this.sync_trigger
        if "SYNC" in text
        else this.trigger_out
    )
    return b"ON" if value else b"OFF"


class _Handler(socketserver.BaseRequestHandler):
    """One connection: CRLF-terminated lines in, replies out."""

    server: _BoardServer

    def handle(self) -> None:
        self.server.open_requests.add(self.request)
        connection = _Connection(self.server.board, self.request)
        self.server.rack.connections.add(connection)
        try:
            self._serve(connection)
        finally:
            self.server.rack.connections.discard(connection)
            self.server.open_requests.discard(self.request)

    def _serve(self, connection: _Connection) -> None:
        pending = b""
        self.request.settimeout(0.5)
        while not self.server.closing.is_set():
            try:
                chunk = self.request.recv(1 << 16)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return
            pending += chunk
            connection.unparsed = pending
            while b"\r\n" in pending:
                line, _, pending = pending.partition(b"\r\n")
                connection.unparsed = line + b"\r\n" + pending
                reply = self.server.rack.handle(
                    self.server.board, connection, line.decode(errors="replace")
                )
                connection.unparsed = pending
                if self.server.closing.is_set():
                    return
                if reply is not None:
                    try:
                        self.request.sendall(reply)
                    except OSError:
                        return


class _BoardServer(socketserver.ThreadingTCPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], rack: VirtualRack, board: int) -> None:
        self.rack = rack
        self.board = board
        self.closing = threading.Event()
        self.open_requests: set[socket.socket] = set()
        super().__init__(address, _Handler)

    def drop_connections(self) -> None:
        """Reset every open connection (as a board that loses power or its cable)."""
        for request in list(self.open_requests):
            try:
                request.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


class RackServer:
    """The rack's boards served on TCP, one port each (:attr:`addresses`)."""

    def __init__(self, rack: VirtualRack, host: str = "127.0.0.1", ports: tuple[int, ...] = ()):
        self.rack = rack
        self.servers: list[_BoardServer] = []
        wanted = tuple(ports) + (0,) * len(rack.boards)
        try:
            for k in range(len(rack.boards)):
                self.servers.append(_BoardServer((host, wanted[k]), rack, k))
        except OSError:
            self.close()
            raise
        self.threads = [
            threading.Thread(target=s.serve_forever, args=(0.1,), daemon=True)
            for s in self.servers
        ]
        for thread in self.threads:
            thread.start()

    @property
    def addresses(self) -> list[str]:
        return [f"{s.server_address[0]!s}:{s.server_address[1]!s}" for s in self.servers]

    def remove(self, board: int, *, power: bool = False) -> None:
        """Take ``board`` off the network: its connections drop and it no longer listens.
        It plays on as it was (the FPGA does not need the network), unless ``power``: then
        its outputs are dead too."""
        if power:
            with self.rack.lock:
                self.rack.boards[board].present = False
        server = self.servers[board]
        server.closing.set()
        server.drop_connections()
        server.shutdown()
        server.server_close()

    def close(self) -> None:
        for server in self.servers:
            server.closing.set()
            try:
                server.shutdown()
            except Exception:
                pass
            server.server_close()
        self.servers = []


def serve_rack(
    path: str, *, boards: int = 3, address: str = "127.0.0.1:0", **options: Any
) -> RackServer:
    """The virtual rack of the parameter file ``path`` served at ``address`` (``host:port``:
    the boards on consecutive ports from ``port``, or on free ports for port 0)."""
    host, _, port_text = address.rpartition(":")
    port = int(port_text or 0)
    ports = tuple(port + k for k in range(boards)) if port else ()
    rack = VirtualRack.for_parameters(path, boards=boards, **options)
    return RackServer(rack, host or "127.0.0.1", ports)


def wait_listening(address: str, timeout_s: float = 5.0) -> None:
    """Until a TCP connect to ``host:port`` succeeds (a test's helper for a spawned rack)."""
    host, _, port = address.rpartition(":")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)

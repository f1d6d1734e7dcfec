"""The stock Red Pitaya SCPI server's protocol over :class:`.virtual_redpitaya.VirtualRack`:
the command table (short and long forms, ``#`` a channel number), :func:`handle` for one
CRLF-terminated line, and :class:`RackServer`: one TCP port per board, one thread per
connection (an error queue and a data format each, as the real server keeps them).
"""

from __future__ import annotations

import re
import socket
import socketserver
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .virtual_redpitaya import (
    BITS,
    BUFFER,
    DATA_OUT_OF_RANGE,
    DEC_POWERS,
    EXECUTION_ERROR,
    FUNCTIONS,
    GEN_TRIGGERS,
    IDN,
    INPUT_RANGE,
    MAX_LINE,
    MISSING_PARAMETER,
    TRIGGERS,
    UNDEFINED_HEADER,
    Acquisition,
    Board,
    Connection,
    Generator,
    ScpiError,
    VirtualRack,
)

__all__ = ["RackServer", "handle", "serve_rack", "wait_listening"]


def handle(rack: VirtualRack, board: int, connection: Connection, line: str) -> bytes | None:
    """One command line (``;``-separated commands): the reply bytes, or ``None``."""
    replies: list[bytes] = []
    for command in (c.strip() for c in line.split(";")):
        if not command:
            continue
        with rack.lock:
            rack.transcript.append((board, command))
        try:
            reply = _command(rack, board, connection, command.lstrip(":"))
        except ScpiError as fault:
            connection.errors.append((fault.code, str(fault)))
            continue
        if reply is not None:
            replies.append(reply)
    if not replies:
        return None
    return b";".join(replies) + b"\r\n"


def _command(rack: VirtualRack, board: int, connection: Connection, text: str) -> bytes | None:
    header, _, argument = text.partition(" ")
    argument = argument.strip()
    key = header.upper()
    for pattern, method in _TABLE:
        match = pattern.fullmatch(key)
        if match:
            return method(rack, board, connection, match, argument)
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


Handler = Callable[[VirtualRack, int, Connection, "re.Match[str]", str], "bytes | None"]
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
def _stb(rack: VirtualRack, board: int, connection: Connection, *_: Any) -> bytes:
    return _text(4 if connection.errors else 0)


@_scpi(r"\*OPC\?")
def _opc(*_: Any) -> bytes:
    return b"1"


@_scpi(r"\*CLS")
def _cls(rack: VirtualRack, board: int, connection: Connection, *_: Any) -> None:
    connection.errors.clear()


@_scpi(r"SYST(?:EM)?:ERR(?:OR)?(?::NEXT)?\?")
def _error(rack: VirtualRack, board: int, connection: Connection, *_: Any) -> bytes:
    if not connection.errors:
        return b'0,"No error"'
    code, text = connection.errors.popleft()
    return _text(f'{code},"{text}"')


@_scpi(r"\*RST")
def _reset(rack: VirtualRack, board: int, *_: Any) -> None:
    with rack.lock:
        present = rack.boards[board].present
        rack.boards[board] = Board(board, present=present)


@_scpi(r"GEN:RST")
def _gen_reset(rack: VirtualRack, board: int, *_: Any) -> None:
    with rack.lock:
        rack.boards[board].generators = [Generator(), Generator()]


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
def _gen_fire(rack: VirtualRack, board: int, conn: Connection, match: Any, _a: str) -> None:
    for other, unread in rack.unparsed(conn):
        rack.violations.append(
            f"board {other}: {unread} bytes not yet parsed when board {board} triggered "
            "(a write raced the trigger: no query barrier)"
        )
    rack.trigger(board, _channels(match))


@_scpi(r"ACQ:RST")
def _acq_reset(rack: VirtualRack, board: int, connection: Connection, *_: Any) -> None:
    with rack.lock:
        rack.boards[board].acquisition = Acquisition()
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
def _format(rack: VirtualRack, board: int, conn: Connection, _m: Any, argument: str) -> None:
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
def _data(rack: VirtualRack, board: int, connection: Connection, match: Any, _a: str) -> bytes:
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
        connection = Connection(self.server.board, self.request)
        self.server.rack.connections.add(connection)
        try:
            self._serve(connection)
        finally:
            self.server.rack.connections.discard(connection)
            self.server.open_requests.discard(self.request)

    def _serve(self, connection: Connection) -> None:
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
            if len(pending) > MAX_LINE and b"\r\n" not in pending:
                self.server.rack.violations.append(
                    f"board {self.server.board}: {len(pending)} bytes without a CRLF: "
                    "the connection is dropped"
                )
                return
            connection.unparsed = pending
            while b"\r\n" in pending:
                line, _, pending = pending.partition(b"\r\n")
                with self.server.rack.lock:
                    self.server.rack.wire.append((self.server.board, line + b"\r\n"))
                connection.unparsed = line + b"\r\n" + pending
                reply = handle(
                    self.server.rack, self.server.board, connection, line.decode(errors="replace")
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

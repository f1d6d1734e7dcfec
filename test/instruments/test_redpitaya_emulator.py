"""The virtual Red Pitaya rack answers a plain ``pyvisa`` client (``pyvisa-py``, a
``TCPIP::host::port::SOCKET`` resource) as the stock SCPI server does: its identity, CRLF
framing, 16384-sample big-endian float32 blocks after a triggered capture, silent clipping at
+-1 V, the error queue and the status byte, no reply to a failing query, the trigger state
machine and the daisy chain."""

from __future__ import annotations

import socket
import time
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("pyvisa")
pytest.importorskip("pyvisa_py")
import pyvisa

from tube_modal_ros.config import default_config
from tube_modal_ros.instruments.redpitaya_scpi import RackServer, serve_rack
from tube_modal_ros.instruments.virtual_redpitaya import BUFFER
from tube_modal_ros.physics.scanner import ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
FREQUENCY = 125e6 / (125 * BUFFER)  # one buffer per 16384 ADC samples at 1 MS/s


@pytest.fixture(scope="module")
def server() -> Iterator[RackServer]:
    served = serve_rack(str(default_config("pt130")), boards=3)
    yield served
    served.close()


@pytest.fixture
def boards(server: RackServer) -> Iterator[list[Any]]:
    manager = pyvisa.ResourceManager("@py")
    opened: list[Any] = []
    for address in server.addresses:
        host, port = address.split(":")
        opened.append(
            manager.open_resource(
                f"TCPIP::{host}::{port}::SOCKET",
                read_termination="\r\n",
                write_termination="\r\n",
                timeout=2000,
            )
        )
    for board in opened:
        board.write("*RST")
        board.write("*CLS")
        assert board.query("*STB?") == "0"
    server.rack.violations.clear()
    yield opened
    for board in opened:
        board.close()
    manager.close()


def _load(board: Any, channel: int, values: np.ndarray, source: str = "INT") -> None:
    board.write(f"SOUR{channel}:FUNC ARBITRARY")
    board.write(f"SOUR{channel}:TRAC:DATA:DATA " + ",".join(repr(float(v)) for v in values))
    board.write(f"SOUR{channel}:FREQ:FIX {FREQUENCY!r}")
    board.write(f"SOUR{channel}:VOLT 1")
    board.write(f"SOUR{channel}:TRig:SOUR {source}")
    board.write(f"OUTPUT{channel}:STATE ON")


def _arm(board: Any, delay: int = BUFFER // 2) -> None:
    for command in ("ACQ:RST", "ACQ:DEC:F 125", "ACQ:DATA:FORMAT BIN", "ACQ:DATA:UNITS VOLTS"):
        board.write(command)
    board.write(f"ACQ:TRig:DLY {delay}")
    board.write("ACQ:START")
    board.write("ACQ:TRig AWG_PE")


def _wait_full(board: Any) -> None:
    deadline = time.monotonic() + 5
    while board.query("ACQ:TRig:FILL?") != "1":
        assert time.monotonic() < deadline, "the buffer never filled"
        time.sleep(0.005)


def _block(board: Any, channel: int) -> np.ndarray:
    return board.query_binary_values(
        f"ACQ:SOUR{channel}:DATA?", datatype="f", is_big_endian=True, container=np.array
    )


def _barrier(boards: list[Any]) -> None:
    """A query on every board: everything written before has been parsed."""
    for board in boards:
        assert board.query("*OPC?") == "1"


def _chain(boards: list[Any]) -> None:
    boards[0].write("DAISY:TRig:Out:ENable ON")
    for board in boards[1:]:
        for command in ("DAISY:SYNC:CLK ON", "DAISY:SYNC:TRig ON", "DAISY:TRig:Out:ENable ON"):
            board.write(command)


def test_idn_names_a_red_pitaya_per_board(boards: list[Any]) -> None:
    names = [b.query("*IDN?") for b in boards]
    assert all(n.startswith("REDPITAYA,") for n in names), names
    assert len(set(names)) == len(boards)
    assert boards[0].query("ACQ:BUF:SIZE?") == str(BUFFER)


def test_a_bare_line_feed_ends_no_command(server: RackServer) -> None:
    host, port = server.addresses[0].split(":")
    with socket.create_connection((host, int(port)), timeout=2) as raw:
        raw.settimeout(0.5)
        raw.sendall(b"*IDN?\n")
        with pytest.raises(TimeoutError):
            raw.recv(100)
        raw.sendall(b"\r\n*IDN?\r\n")  # the first line is poisoned: "*IDN?\n" is no header
        raw.settimeout(2)
        reply = b""
        while not reply.endswith(b"\r\n"):
            reply += raw.recv(100)
    assert reply.startswith(b"REDPITAYA")


def test_a_triggered_capture_is_a_16384_sample_float32_block(
    server: RackServer, boards: list[Any]
) -> None:
    master = boards[0]
    wave = 0.5 * np.sin(2 * np.pi * 40 * np.arange(BUFFER) / BUFFER)
    _load(master, 1, wave)
    _arm(master, BUFFER // 2 + 2 * BUFFER)
    assert master.query("ACQ:TRig:STAT?") == "WAIT"
    master.write("SOUR1:TRig:INT")
    assert master.query("ACQ:TRig:STAT?") == "TD"
    _wait_full(master)
    data = _block(master, 1)
    assert data.shape == (BUFFER,) and data.dtype == np.dtype(">f4")
    spectrum = np.abs(np.fft.rfft(data))
    assert int(np.argmax(spectrum[1:])) + 1 == 40  # the tube answers at the drive's line
    assert master.query("*STB?") == "0"
    assert server.rack.violations == []


def test_values_past_one_volt_are_clipped_silently(server: RackServer, boards: list[Any]) -> None:
    _chain(boards)
    _load(boards[2], 2, np.full(BUFFER, 1.5), source="EXT_PE")  # looped back into input 2
    assert boards[2].query("*STB?") == "0"  # the server says nothing
    _load(boards[0], 1, np.zeros(BUFFER))
    _arm(boards[0], 0)  # the trigger in the middle of the buffer
    _barrier(boards)
    boards[0].write("SOUR:TRig:INT")
    _wait_full(boards[0])
    loop = _block(boards[0], 2)
    assert np.allclose(loop[BUFFER // 2 + 10 :], 1.0, atol=3e-4)  # clipped at +1 V
    assert np.allclose(loop[: BUFFER // 2 - 10], 0.0, atol=3e-4)  # before the trigger
    assert any("clipped" in v for v in server.rack.violations)


def test_the_error_queue_and_the_status_byte(boards: list[Any]) -> None:
    board = boards[0]
    board.write("ACQ:DEC 125")  # ACQ:DEC takes powers of two only
    board.write("ACQ:DEC:F 12")  # ACQ:DEC:F takes 1, 2, 4, 8, 16..65536
    assert int(board.query("*STB?")) & 0x4
    first, second = board.query("SYST:ERR:NEXT?"), board.query("SYST:ERR:NEXT?")
    assert first.startswith("-109,") and "125" in first
    assert second.startswith("-200,") and "12" in second
    assert board.query("SYST:ERR:NEXT?") == '0,"No error"'
    assert board.query("*STB?") == "0"
    board.write("ACQ:DEC:F 125")
    assert board.query("ACQ:DEC:F?") == "125"


def test_a_failing_query_sends_no_reply(boards: list[Any]) -> None:
    board = boards[0]
    board.timeout = 300
    with pytest.raises(pyvisa.errors.VisaIOError):
        board.query("ACQ:SOUR3:DATA?")
    board.timeout = 2000
    assert int(board.query("*STB?")) & 0x4
    assert board.query("SYST:ERR:NEXT?").startswith("-113,")
    assert board.query("*IDN?").startswith("REDPITAYA")  # the connection still works


def test_data_read_before_the_buffer_filled_is_stale_and_recorded(
    server: RackServer, boards: list[Any]
) -> None:
    master = boards[0]
    _load(master, 1, 0.5 * np.sin(2 * np.pi * 7 * np.arange(BUFFER) / BUFFER))
    _arm(master, BUFFER // 2 + 40 * BUFFER)  # 0.67 s to fill at 1 MS/s
    master.write("SOUR1:TRig:INT")
    assert master.query("ACQ:TRig:STAT?") == "TD"
    assert master.query("ACQ:TRig:FILL?") == "0"
    _block(master, 1)  # the real server returns old memory here, without an error
    assert master.query("*STB?") == "0"
    assert any("before the buffer filled" in v for v in server.rack.violations)


def test_after_a_reset_the_trigger_state_reads_td(boards: list[Any]) -> None:
    """The trap: ACQ:TRig:STAT? says TD when no trigger is armed, so a capture polls FILL?."""
    boards[0].write("ACQ:RST")
    assert boards[0].query("ACQ:TRig:STAT?") == "TD"


@pytest.mark.parametrize("missing", ["clock", "trigger"])
def test_a_slave_off_the_chain_plays_off_board_0(boards: list[Any], missing: str) -> None:
    _chain(boards)
    if missing == "trigger":
        boards[2].write("DAISY:SYNC:TRig OFF")
    else:
        boards[1].write("DAISY:SYNC:CLK OFF")  # board 2 takes its clock through board 1
    reference = 0.5 * np.sin(2 * np.pi * 300 * np.arange(BUFFER) / BUFFER)
    _load(boards[2], 2, reference, source="EXT_PE")
    _load(boards[0], 1, np.zeros(BUFFER))
    delay = BUFFER // 2 + 8 * BUFFER
    _arm(boards[0], delay)
    _barrier(boards)
    boards[0].write("SOUR:TRig:INT")
    _wait_full(boards[0])
    loop = _block(boards[0], 2)
    if missing == "trigger":
        assert np.abs(loop).max() < 1e-3  # its generator never started
    else:
        got = np.fft.rfft(loop)[300]
        expected = np.fft.rfft(reference)[300]
        drift = -np.angle(got / expected) / (2 * np.pi * 300 / BUFFER)
        # 60 ppm (its own crystal) over 8.5 frames: about 8 samples
        assert 6 < abs(drift) < 10, drift


def test_a_write_not_yet_parsed_when_the_master_triggers_is_recorded(
    server: RackServer, boards: list[Any]
) -> None:
    """Writes are not acknowledged: a slave may still be parsing its waveform when the
    master triggers. The rack records it (the real boards would play the old waveform)."""
    host, port = server.addresses[2].split(":")
    with socket.create_connection((host, int(port)), timeout=2) as raw:
        raw.sendall(b"SOUR2:TRAC:DATA:DATA " + b",".join([b"0.5"] * 1000))  # no CRLF yet
        time.sleep(0.2)
        boards[0].write("SOUR:TRig:INT")
        assert boards[0].query("*OPC?") == "1"
        raw.sendall(b"\r\n*OPC?\r\n")
        assert raw.recv(10).startswith(b"1")
    assert any("not yet parsed when board 0 triggered" in v for v in server.rack.violations)


def test_the_readme_emulate_line_serves_a_rack_until_sigterm() -> None:
    """The README's line verbatim: the first line names every board's address, a plain
    pyvisa client gets each board's identity, SIGTERM ends it with status 0."""
    import re
    import shlex
    import signal
    import subprocess
    import sys
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    (line,) = [x for x in readme.splitlines() if x.startswith("tube-modal emulate redpitaya")]
    child = subprocess.Popen(
        [sys.executable, "-m", "tube_modal_ros.cli", *shlex.split(line)[1:]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        first = child.stdout.readline().strip()
        found = re.fullmatch(r"Red Pitaya SCPI on (.+)", first)
        assert found is not None, first
        addresses = found[1].split(", ")
        assert len(addresses) == 3 and all(a.startswith("127.0.0.1:") for a in addresses)
        manager = pyvisa.ResourceManager("@py")
        for address in addresses:
            host, port = address.split(":")
            board = manager.open_resource(
                f"TCPIP::{host}::{port}::SOCKET",
                read_termination="\r\n",
                write_termination="\r\n",
                timeout=5000,
            )
            assert board.query("*IDN?").startswith("REDPITAYA")
            board.close()
        manager.close()
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=10) == 0, child.stderr.read() if child.stderr else ""
    finally:
        if child.poll() is None:
            child.kill()


def test_a_line_without_end_is_bounded(server: RackServer) -> None:
    """More than a megabyte without a CRLF: the connection is dropped, not buffered on."""
    host, port = server.addresses[1].split(":")
    with socket.create_connection((host, int(port)), timeout=5) as raw:
        try:
            raw.sendall(b"SOUR1:TRAC:DATA:DATA " + b"0.1," * 300_000)
        except OSError:
            pass  # the rack may drop it while it is still sending
        raw.settimeout(5)
        try:
            assert raw.recv(10) == b""  # closed by the rack
        except ConnectionResetError:
            pass
    assert any("without a CRLF" in v for v in server.rack.violations)

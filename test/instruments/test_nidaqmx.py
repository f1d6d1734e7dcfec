"""The NI-DAQmx driver on the real ``nidaqmx`` client against the virtual NI device that is
the bench, over gRPC on loopback: contiguous hardware sample indices, the RPCs the client
issues, the bench's response in the AI samples, outputs ramped to 0 V on stop, and every
refused setting and fault as a typed error with NI's code."""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("nidaqmx")
pytest.importorskip("grpc")

from tube_modal_ros.config import default_config
from tube_modal_ros.devices.bench import truth_from_file
from tube_modal_ros.instruments import DiscontinuityError, SettingRefusedError, UnderrunError
from tube_modal_ros.instruments.nidaqmx_driver import NiDaqmxInstrument
from tube_modal_ros.instruments.nidaqmx_server import serve
from tube_modal_ros.instruments.virtual_nidaqmx import SENSOR_V_PER_M, VirtualDaq
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
RATE = 1e6
BLOCK = 2000

# What nidaqmx 1.x issues for this pattern (HARDWARE.md): a client upgrade that changes it
# shows here first.
SET_UP_RPCS = [
    *["GetSystemInfoAttributeUInt32"] * 3,  # the driver's version, once per task
    "CreateTask",
    "GetTaskAttributeString",
    "CreateAOVoltageChan",
    "GetTaskAttributeString",  # the AO channels' names: five are needed
    *["GetSystemInfoAttributeUInt32"] * 3,
    "CreateTask",
    "GetTaskAttributeString",
    "CreateAIVoltageChan",
    "CfgSampClkTiming",
    "CfgSampClkTiming",
    "CfgDigEdgeStartTrig",
    "SetWriteAttributeInt32",
    "GetTimingAttributeDouble",
]
PER_BLOCK_RPCS = Counter(
    {
        "GetWriteAttributeUInt64": 1,  # the write position: the block's index
        "GetWriteAttributeUInt32": 1,  # the stream writer's channel count
        "WriteAnalogF64": 1,
        "GetReadAttributeUInt64": 1,  # the read position: the block's index
        "GetReadAttributeUInt32": 1,  # the stream reader's channel count
        "ReadAnalogF64": 1,
    }
)


def _bench() -> Any:
    path = default_config("pt130")
    scanner = Scanner.from_file(path)
    truth = truth_from_file(path)
    return truth.bench(scanner, truth.model(scanner))


@pytest.fixture
def device() -> Iterator[tuple[VirtualDaq, str, list[str]]]:
    daq = VirtualDaq(_bench())
    server, port, calls = serve(daq)
    try:
        yield daq, f"127.0.0.1:{port}", calls
    finally:
        server.stop(0)


def _drive(k: int) -> np.ndarray:
    t = (np.arange(BLOCK) + k * BLOCK) / RATE
    return 2.0 * np.sin(2 * np.pi * 5e3 * t)[:, None] * np.array([1.0, 0.5, 1.0, 0.5, 1.0])


def test_blocks_round_trip_with_contiguous_hardware_indices(device) -> None:
    daq, address, calls = device
    instrument = NiDaqmxInstrument(address)
    settings = instrument.configure(RATE, 100_000)
    assert settings.rate_hz == RATE and len(settings.outputs) == 5
    assert calls == SET_UP_RPCS
    instrument.start(_drive(0))
    firsts, inputs = [], []
    for k in range(1, 11):
        before = len(calls)
        instrument.write(k * BLOCK, _drive(k))
        first, samples = instrument.read(BLOCK)
        firsts.append(first)
        inputs.append(samples[:, 0])
        assert Counter(calls[before:]) == PER_BLOCK_RPCS, calls[before:]
    instrument.close()
    assert firsts == [k * BLOCK for k in range(10)]  # from the device's read position
    # The AI samples are the bench's response to the AO samples, sample for sample.
    reference = _bench()
    drive = np.vstack([_drive(k) for k in range(10)])
    _, _, measured = reference.step(0, drive)
    expected = np.clip(measured.reshape(-1) * SENSOR_V_PER_M, -10, 10)
    assert np.array_equal(np.concatenate(inputs), expected)
    assert np.abs(expected).max() > 1e-3  # a response well above the sensor's noise
    # stop ramped the outputs to 0 V before the task stopped (a stopped AO holds its value)
    assert daq.stopped_at_v is not None and np.abs(daq.stopped_at_v).max() < 1e-9
    assert "StopTask" in calls and "ClearTask" in calls


def test_a_block_out_of_sequence_is_refused_by_the_device_counter(device) -> None:
    _, address, _ = device
    with NiDaqmxInstrument(address) as instrument:
        instrument.configure(RATE, 100_000)
        instrument.start(_drive(0))
        with pytest.raises(DiscontinuityError, match="device's write position is 2000"):
            instrument.write(3 * BLOCK, _drive(3))


@pytest.mark.parametrize(
    ("options", "rate", "named"),
    [
        ({"ao": "ao0:5", "outputs": 6}, RATE, r"NI-DAQmx error -200170: .*'Dev1/ao0:5'"),
        ({}, 5e6, r"NI-DAQmx error -200077: sample clock rate 5e\+06 S/s"),
        ({"range_v": 20.0}, RATE, r"NI-DAQmx error -200077: range \[-20, 20\] V"),
        ({"ai": "ai3"}, RATE, r"NI-DAQmx error -200170: .*'Dev1/ai3'"),
    ],
)
def test_settings_the_device_lacks_are_refused_before_start(device, options, rate, named) -> None:
    daq, address, calls = device
    instrument = NiDaqmxInstrument(address, **options)
    with pytest.raises(SettingRefusedError, match=named):
        instrument.configure(rate, 100_000)
    assert "StartTask" not in calls and "WriteAnalogF64" not in calls
    assert not daq.tasks  # nothing left on the device


def test_values_past_the_range_are_never_written(device) -> None:
    _, address, calls = device
    with NiDaqmxInstrument(address) as instrument:
        instrument.configure(RATE, 100_000)
        with pytest.raises(SettingRefusedError, match=r"past the device's range \[-10, 10\] V"):
            instrument.start(_drive(0) * 6.0)
        assert "WriteAnalogF64" not in calls and "StartTask" not in calls
        instrument.start(_drive(0))
        bad = _drive(1)
        bad[7, 2] = float("nan")
        with pytest.raises(SettingRefusedError, match="not finite"):
            instrument.write(BLOCK, bad)
        assert calls.count("WriteAnalogF64") == 1


def test_an_output_underrun_is_a_typed_error_with_nis_code(device) -> None:
    _, address, _ = device
    with NiDaqmxInstrument(address) as instrument:
        instrument.configure(RATE, 100_000)
        instrument.start(_drive(0))
        instrument.read(BLOCK)
        instrument.read(BLOCK)  # the device ran past what the host wrote
        with pytest.raises(UnderrunError, match="NI-DAQmx error -200290") as raised:
            instrument.write(BLOCK, _drive(1))
        assert raised.value.code == -200290


def test_tube_modal_emulate_serves_the_bench_until_sigterm() -> None:
    """The command a user runs: its first line names the address; the real client streams
    through it; SIGTERM ends it at once with status 0."""
    import signal
    import subprocess
    import sys
    import time

    child = subprocess.Popen(
        [sys.executable, "-m", "tube_modal_ros.cli", "emulate", "nidaqmx"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        line = child.stdout.readline().strip()
        assert line.startswith("nidaqmx gRPC device server on 127.0.0.1:"), line
        address = line.rsplit(" ", 1)[1]
        with NiDaqmxInstrument(address) as instrument:
            instrument.configure(RATE, 100_000)
            instrument.start(_drive(0))
            firsts = []
            for k in range(1, 9):
                instrument.write(k * BLOCK, _drive(k))
                firsts.append(instrument.read(BLOCK)[0])
        assert firsts == [k * BLOCK for k in range(8)]
        asked = time.monotonic()
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=10) == 0, child.stderr.read() if child.stderr else ""
        assert time.monotonic() - asked < 5
    finally:
        if child.poll() is None:
            child.kill()


def test_on_the_wall_clock_a_late_reader_overruns_and_a_late_writer_underruns() -> None:
    """With the device on real time: AI not read for longer than its buffer is an input
    overrun (-200279); AO not written for long is an output underrun (-200290)."""
    import time

    from tube_modal_ros.instruments import OverrunError

    daq = VirtualDaq(_bench(), clock="wall")
    server, port, _ = serve(daq)
    try:
        with NiDaqmxInstrument(f"127.0.0.1:{port}") as instrument:
            instrument.configure(100e3, 5000)  # 50 ms of buffer
            instrument.start(np.zeros((20_000, 5)))
            time.sleep(0.15)  # 15 000 samples made, 5 000 kept
            with pytest.raises(OverrunError, match="NI-DAQmx error -200279") as raised:
                instrument.read(1000)
            assert raised.value.code == -200279
        with NiDaqmxInstrument(f"127.0.0.1:{port}") as instrument:
            instrument.configure(100e3, 100_000)
            instrument.start(np.zeros((1000, 5)))  # 10 ms written
            time.sleep(0.1)
            with pytest.raises(UnderrunError, match="NI-DAQmx error -200290"):
                instrument.write(1000, np.zeros((1000, 5)))
    finally:
        server.stop(0)


def test_a_device_lost_mid_stream_is_a_typed_error_and_stop_does_not_hang() -> None:
    """The virtual device's server goes away while blocks stream: the next write or read is
    a DeviceLostError, and stop and close return (there is nothing left to reach)."""
    import time

    from tube_modal_ros.instruments import DeviceLostError

    daq = VirtualDaq(_bench())
    server, port, _ = serve(daq)
    instrument = NiDaqmxInstrument(f"127.0.0.1:{port}")
    instrument.configure(RATE, 100_000)
    instrument.start(_drive(0))
    instrument.write(BLOCK, _drive(1))
    instrument.read(BLOCK)
    server.stop(0).wait()
    with pytest.raises(DeviceLostError) as raised:
        instrument.write(2 * BLOCK, _drive(2))
        instrument.read(BLOCK)
    assert "Failed to connect to server" in str(raised.value) or "RPC" in str(raised.value)
    asked = time.monotonic()
    instrument.close()
    assert time.monotonic() - asked < 30


def test_without_the_driver_and_without_an_address_one_line_says_what_to_do() -> None:
    """No NI-DAQmx on this machine and no gRPC address: not a traceback, one sentence."""
    import nidaqmx.errors

    try:
        nidaqmx.Task("probe").close()
    except nidaqmx.errors.DaqNotFoundError:
        pass
    else:  # pragma: no cover - a machine with NI's driver
        pytest.skip("NI-DAQmx is installed here")
    with pytest.raises(SettingRefusedError) as raised:
        NiDaqmxInstrument("").configure(RATE, 100_000)
    text = str(raised.value)
    assert "\n" not in text
    assert "install NI's driver here, or set instrument.address" in text

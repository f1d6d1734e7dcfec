"""The Red Pitaya frame-mode driver (``pyvisa`` + ``pyvisa-py``) against the virtual rack of
three boards that is the bench, over TCP on loopback: a zippered multisine gives every
section's response from frames, within 1 % median and 5 % maximum of the bench's exact
response on the lines of coherence >= 0.99, on several noise seeds; the protocol of one
capture; values refused before anything is sent; and every fault as a typed error with the
outputs off."""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator

import numpy as np
import pytest
import yaml

pytest.importorskip("pyvisa")
pytest.importorskip("pyvisa_py")

from tube_modal_ros.config import default_config
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.identification.frf import per_line
from tube_modal_ros.instruments import DeviceLostError, SettingRefusedError
from tube_modal_ros.instruments.redpitaya_driver import (
    FRAME,
    RedPitayaRack,
    SynchronisationError,
    TriggerTimeoutError,
    frame_phase,
    parse_addresses,
)
from tube_modal_ros.instruments.redpitaya_scpi import RackServer, serve_rack
from tube_modal_ros.instruments.virtual_redpitaya import SENSOR_V_PER_M
from tube_modal_ros.physics.scanner import ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
RATE = 1e6
OUTPUT_GAIN = 10.0  # the virtual rack's line driver: amplifier volts per board volt


@pytest.fixture
def served(request: pytest.FixtureRequest) -> Iterator[RackServer]:
    seed = getattr(request, "param", 0)
    server = serve_rack(str(default_config("pt130")), boards=3, noise_seed=seed)
    yield server
    server.close()


def _excitation(period: int, frames: int) -> tuple[object, np.ndarray]:
    """A zippered multisine of ``period`` samples, peak 0.75 V (room to start it at 0 V),
    over ``frames`` frames."""
    per_frame = FRAME // period
    excitation = multisine(
        5,
        sample_rate_hz=RATE,
        resolution_hz=RATE / period,
        rms_v=1.0,
        periods=frames * per_frame,
        transient_periods=0,
    )
    volts = excitation.period * (0.75 / np.abs(excitation.period).max())
    return excitation, volts


def _outputs_off(server: RackServer) -> bool:
    return not any(g.on for b in server.rack.boards for g in b.generators)


@pytest.mark.parametrize("served", [0, 1, 2], indirect=True)
def test_frames_identify_every_section_against_the_bench(served: RackServer) -> None:
    frames = 24
    excitation, volts = _excitation(FRAME, frames)
    with RedPitayaRack(served.addresses, timeout_s=5.0) as rack:
        played = rack.load(volts)
        captured = [rack.capture() for _ in range(frames)]
    assert _outputs_off(served)
    assert [f.index for f in captured] == list(range(frames))
    assert all(f.first_period == 2 for f in captured)  # 20 ms of settling: 2 frames
    assert np.isnan(captured[0].gap_s) and all(f.gap_s > 0 for f in captured[1:])
    assert all(abs(f.skew_samples) < 0.01 for f in captured)
    measured_m = np.concatenate([f.sensor_v for f in captured]) / SENSOR_V_PER_M
    drive = np.tile(played * OUTPUT_GAIN, (1, frames))
    response = per_line(excitation, measured_m[None, :], drive=drive)
    exact = served.rack._bench(RATE).frequency_response(response.frequency_hz)[0]
    good = response.excited[0] & (response.coherence[0] >= 0.99)
    assert good.sum(axis=1).min() > 300  # every section, most of its lines
    error = np.abs(response.h[0][good] / exact[good] - 1)
    assert np.median(error) < 0.01 and error.max() < 0.05, (np.median(error), error.max())
    assert served.rack.violations == []


def test_a_short_period_repeats_within_each_frame(served: RackServer) -> None:
    """A 2048-sample period (488 Hz lines, as the suite's sweeps use): eight per frame."""
    frames = 4
    excitation, volts = _excitation(2048, frames)
    with RedPitayaRack(served.addresses) as rack:
        played = rack.load(volts)
        captured = [rack.capture() for _ in range(frames)]
    assert captured[0].first_period == 10  # 20 ms of settling: ten 2.048 ms periods
    measured_m = np.concatenate([f.sensor_v for f in captured]) / SENSOR_V_PER_M
    drive = np.tile(played * OUTPUT_GAIN, (1, frames * FRAME // 2048))
    response = per_line(excitation, measured_m[None, :], drive=drive)
    exact = served.rack._bench(RATE).frequency_response(response.frequency_hz)[0]
    good = response.excited[0] & (response.coherence[0] >= 0.99)
    error = np.abs(response.h[0][good] / exact[good] - 1)
    assert good.sum() > 150 and np.median(error) < 0.01, (good.sum(), np.median(error))


def test_the_protocol_of_one_capture(served: RackServer) -> None:
    _, volts = _excitation(FRAME, 1)
    with RedPitayaRack(served.addresses) as rack:
        served.rack.transcript.clear()
        rack.load(volts)
        loading = list(served.rack.transcript)
        served.rack.transcript.clear()
        served.rack.wire.clear()
        frame = rack.capture()
        capture = list(served.rack.transcript)
        wire = list(served.rack.wire)
    # every command ends with CRLF, and nothing else (a bare LF would end nothing)
    assert [(b, line.decode()) for b, line in wire] == [(b, c + "\r\n") for b, c in capture]
    assert not any(b"\n" in line[:-2] or b"\r" in line[:-2] for _, line in wire)
    phase = frame_phase(volts)  # the burst starts there; the frame at the period's sample 0
    assert frame.trigger_to_frame == 2 * FRAME + (FRAME - phase) % FRAME
    # the frequency is sent exactly, one period of 16384 samples at 1 MS/s
    assert (0, "SOUR1:FREQ:FIX 61.03515625") in loading
    sources = [c for c in loading if ":TRig:SOUR" in c[1]]
    assert sources == [
        (0, "SOUR1:TRig:SOUR INT"),
        (0, "SOUR2:TRig:SOUR INT"),
        (1, "SOUR1:TRig:SOUR EXT_PE"),
        (1, "SOUR2:TRig:SOUR EXT_PE"),
        (2, "SOUR1:TRig:SOUR EXT_PE"),
        (2, "SOUR2:TRig:SOUR EXT_PE"),  # the loopback's reference
    ]
    polls = {"ACQ:TRig:STAT?", "ACQ:TRig:FILL?"}
    kept = [c for c in capture if c[1] not in polls]
    assert kept == [
        (0, f"ACQ:TRig:DLY {FRAME // 2 + frame.trigger_to_frame}"),  # settled, then sample 0
        (0, "ACQ:START"),
        (0, "ACQ:TRig AWG_PE"),
        (0, "*STB?"),  # the barrier: every board has parsed all it was sent
        (1, "*STB?"),
        (2, "*STB?"),
        (0, "SOUR:TRig:INT"),
        (0, "ACQ:SOUR1:DATA?"),
        (0, "ACQ:SOUR2:DATA?"),
    ]
    between = capture[capture.index((0, "SOUR:TRig:INT")) + 1 : -2]
    assert between and between[-1] == (0, "ACQ:TRig:FILL?")  # read only once full


@pytest.mark.parametrize(
    ("period", "said"),
    [
        (np.tile(np.linspace(-1.2, 1.2, FRAME), (5, 1)), "past the outputs' limits"),
        (np.zeros((5, 2 * FRAME)), "a period of 32768 samples"),
        (np.zeros((5, 3000)), "a period of 3000 samples"),
        (np.zeros((4, FRAME)), "(5, samples)"),
        (np.full((5, FRAME), np.nan), "not finite"),
    ],
)
def test_bad_periods_are_refused_before_anything_is_sent(
    served: RackServer, period: np.ndarray, said: str
) -> None:
    with RedPitayaRack(served.addresses) as rack:
        served.rack.transcript.clear()
        with pytest.raises(SettingRefusedError, match=re.escape(said)):
            rack.load(period)
        assert not any("TRAC:DATA" in c for _, c in served.rack.transcript)
    assert served.rack.violations == []


def test_settings_the_boards_lack_are_refused() -> None:
    with pytest.raises(SettingRefusedError, match="decimation 12"):
        RedPitayaRack("127.0.0.1:1,127.0.0.1:2,127.0.0.1:3", decimation=12)
    with pytest.raises(SettingRefusedError, match="5 sections need 3 boards"):
        RedPitayaRack("127.0.0.1:1,127.0.0.1:2")
    with pytest.raises(SettingRefusedError, match="1 to 3 boards"):
        parse_addresses("a,b,c,d")
    assert parse_addresses("rp-1, rp-2:5001") == [("rp-1", 5000), ("rp-2", 5001)]


def test_a_trigger_that_never_fires_times_out_with_the_outputs_off(served: RackServer) -> None:
    _, volts = _excitation(FRAME, 1)
    with RedPitayaRack(served.addresses, timeout_s=1.0) as rack:
        rack.load(volts)
        for generator in served.rack.boards[0].generators:  # a master that ignores SOUR:TRig:INT
            generator.trigger = "EXT_PE"
        with pytest.raises(TriggerTimeoutError, match="never fired within 1 s; the outputs are"):
            rack.capture()
        assert _outputs_off(served)


def test_a_board_that_goes_away_fails_the_capture_naming_it(served: RackServer) -> None:
    _, volts = _excitation(FRAME, 1)
    with RedPitayaRack(served.addresses, timeout_s=1.0) as rack:
        rack.load(volts)
        rack.capture()
        served.remove(1)
        with pytest.raises(DeviceLostError, match=rf"board 1 \({served.addresses[1]}\)"):
            rack.capture()
    assert not any(g.on for g in served.rack.boards[0].generators)


@pytest.mark.parametrize(
    ("unplug", "said"),
    [
        ("sync_clock", "samples off board 0"),
        ("sync_trigger", "did not play its reference"),
    ],
)
def test_a_board_off_the_daisy_chain_is_caught_by_the_loopback(
    served: RackServer, unplug: str, said: str
) -> None:
    _, volts = _excitation(FRAME, 1)
    with RedPitayaRack(served.addresses) as rack:
        rack.load(volts)
        setattr(served.rack.boards[2], unplug, False)  # the cable, not a command
        with pytest.raises(SynchronisationError, match=said):
            rack.capture()
        assert _outputs_off(served)


def test_every_burst_leaves_0_v_and_comes_back_to_it(served: RackServer) -> None:
    """Each trigger plays whole periods from the sample where every section is nearest 0 V,
    shifted to 0 V there: no step at the start or the end of a burst, 0 V between."""
    _, volts = _excitation(2048, 1)
    with RedPitayaRack(served.addresses) as rack:
        played = rack.load(volts)
        rack.capture()
        end = rack.burst_periods * 2048
        phase = frame_phase(volts)
        for j in range(5):
            board, channel = divmod(j, 2)
            n = np.arange(-3, end + 3)
            out = served.rack._output(board, channel, n, RATE)
            assert np.all(out[:3] == 0) and np.all(out[-3:] == 0)
            assert out[3] == 0.0  # the period at its phase, shifted there to 0 V
            assert np.array_equal(out[3 : 3 + 2048], np.roll(played[j], -phase))
            steps = np.abs(np.diff(out))
            assert steps.max() <= np.abs(np.diff(played[j], append=played[j, :1])).max() + 1e-12
    assert _outputs_off(served)


def test_a_period_steeper_than_the_slew_limit_is_refused(served: RackServer) -> None:
    _, volts = _excitation(2048, 1)
    largest = float(np.abs(np.diff(volts, axis=1)).max())
    with RedPitayaRack(served.addresses, max_step_v=largest / 2) as rack:
        with pytest.raises(SettingRefusedError, match="past the slew limit"):
            rack.load(volts)
    with RedPitayaRack(served.addresses, max_step_v=largest * 1.01) as rack:
        rack.load(volts)


def test_the_lab_script_measures_the_loopback_in_the_racks_terms() -> None:
    """bench/hil_redpitaya.py on a virtual rack whose loopback is calibrated (a delay of 1.3
    samples, a gain of 0.97): it prints them back, in the keys the rack takes; the driver
    told that delay takes frames its skew check refused without it."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "bench" / "hil_redpitaya.py"
    calibration = {"loopback_delay_samples": 1.3, "loopback_gain": 0.97}
    served = serve_rack(str(default_config("pt130")), boards=3, **calibration)
    try:
        done = subprocess.run(
            [sys.executable, str(script), ",".join(served.addresses), "--frames", "2"],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        printed = yaml.safe_load(done.stdout)
        assert len(printed["boards"]) == 3
        for key, value in calibration.items():
            assert abs(printed[key] - value) < 1e-3, (key, printed[key])
        assert abs(printed["loopback_latency_us"] - 1.3) < 1e-3
        _, volts = _excitation(FRAME, 1)
        with RedPitayaRack(served.addresses) as rack:
            rack.load(volts)
            with pytest.raises(SynchronisationError, match="samples off board 0"):
                rack.capture()
        with RedPitayaRack(served.addresses, loopback_delay_samples=1.3) as rack:
            rack.load(volts)
            assert abs(rack.capture().skew_samples) < 0.01
    finally:
        served.close()

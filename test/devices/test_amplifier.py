"""Amplifier: hard limits and slew rate for any input, clear errors, block-split invariance."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tube_modal_ros.devices.amplifier import Amplifier, AmplifierConfig
from tube_modal_ros.errors import DeviceError

CONFIG = AmplifierConfig(
    channels=3,
    bandwidth_hz=(300e3, 250e3, 200e3),
    filter_order=2,
    phase_mismatch_deg=(0.0, 2.0, 5.0),
    slew_rate_v_per_us=10.0,
)

signals = arrays(
    np.float64,
    st.tuples(st.integers(1, 400), st.just(3)),
    elements=st.one_of(
        st.floats(-1e9, 1e9, allow_nan=False, allow_infinity=False),
        st.sampled_from([0.0, 130.0, -30.0, 1e6, -1e6]),
    ),
)


def _check_bounds(amp: Amplifier, before: np.ndarray, out: np.ndarray) -> None:
    cfg = amp.config
    assert np.all(out >= cfg.limit_low_v) and np.all(out <= cfg.limit_high_v)
    steps = np.diff(np.concatenate([before[None, :], out], axis=0), axis=0)
    assert np.all(np.abs(steps) <= cfg.max_step_v * (1 + 1e-12))


@settings(max_examples=60, deadline=None)
@given(blocks=st.lists(signals, min_size=1, max_size=4))
def test_no_input_leaves_the_limits_or_exceeds_the_slew_rate(blocks) -> None:
    amp = Amplifier(CONFIG)
    first = 0
    for block in blocks:
        before = amp.output_v.copy()
        out = amp.process(first, block)
        _check_bounds(amp, before, out)
        first += block.shape[0]


@settings(max_examples=30, deadline=None)
@given(
    command=arrays(
        np.float64, st.integers(1, 300), elements=st.floats(-1e12, 1e12, allow_nan=False)
    ),
    gains=arrays(np.float64, 3, elements=st.floats(-50, 50, allow_nan=False)),
)
def test_command_mode_keeps_the_bounds_too(command, gains) -> None:
    amp = Amplifier(CONFIG, gains=gains)
    before = amp.output_v.copy()
    _check_bounds(amp, before, amp.process(0, amp.drives(command)))


def test_steps_are_slew_limited_and_counted() -> None:
    amp = Amplifier(AmplifierConfig(channels=1, bandwidth_hz=400e3, slew_rate_v_per_us=5.0))
    out = amp.process(0, np.full(200, 100.0))[:, 0]
    assert np.diff(out).max() == pytest.approx(5.0)  # 5 V/us at 1 MHz: 5 V per sample
    assert amp.slew_limited_samples[0] >= 19 and out[-1] == pytest.approx(100.0)
    amp.process(200, np.full(50, 1e4))
    assert amp.clipped_samples[0] > 0 and amp.output_v[0] == 130.0


def test_a_wide_slow_signal_is_not_limited() -> None:
    """Spanning more than one slew step is not a step larger than one: a slow ramp over
    most of the range passes unchanged, and one fast sample in it is limited."""
    config = AmplifierConfig(channels=2, bandwidth_hz=400e3, slew_rate_v_per_us=5.0)
    ramp = np.column_stack([np.linspace(0.0, 120.0, 4000), np.linspace(0.0, -25.0, 4000)])
    slow = Amplifier(config)
    out = slow.process(0, ramp)
    unlimited = Amplifier(
        AmplifierConfig(channels=2, bandwidth_hz=400e3, slew_rate_v_per_us=1e6)
    ).process(0, ramp)
    assert np.array_equal(out, unlimited)
    assert slow.slew_limited_samples.tolist() == [0, 0] and slow.clipped_samples.tolist() == [0, 0]
    fast = ramp.copy()
    fast[2000, 1] += 60.0
    limited = Amplifier(config)
    out_fast = limited.process(0, fast)
    assert limited.slew_limited_samples[0] == 0 and limited.slew_limited_samples[1] > 0
    assert np.array_equal(out_fast[:, 0], out[:, 0])
    assert np.abs(np.diff(out_fast[:, 1])).max() <= 5.0 * (1 + 1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_names_channel_and_sample(bad: float) -> None:
    amp = Amplifier(CONFIG)
    x = np.zeros((10, 3))
    x[7, 2] = bad
    with pytest.raises(DeviceError, match=r"input channel_3 sample 1007 is"):
        amp.process(1000, x)
    assert amp.next_sample is None  # nothing was taken
    with pytest.raises(DeviceError, match=r"input command sample 4 is (nan|inf|-inf)"):
        amp.drives([0, 0, 0, 0, bad])
    with pytest.raises(DeviceError, match=r"expected samples of shape \(n, 3\), got \(10, 2\)"):
        amp.process(0, np.zeros((10, 2)))


def test_block_split_invariance() -> None:
    rng = np.random.default_rng(3)
    x = 20 * rng.standard_normal((5000, 3))
    whole = Amplifier(CONFIG).process(0, x)
    amp = Amplifier(CONFIG)
    cuts = [0, 1, 17, 1000, 1001, 4999, 5000]
    parts = np.vstack([amp.process(a, x[a:b]) for a, b in itertools.pairwise(cuts)])
    assert np.abs(parts - whole).max() <= 1e-12 * np.abs(whole).max()


def test_non_contiguous_blocks_are_refused() -> None:
    amp = Amplifier(CONFIG)
    amp.process(0, np.zeros((100, 3)))
    with pytest.raises(DeviceError, match="gap.*expected first_sample 100, got 150"):
        amp.process(150, np.zeros((10, 3)))
    with pytest.raises(DeviceError, match="overlap.*expected first_sample 100, got 90"):
        amp.process(90, np.zeros((10, 3)))
    amp.process(100, np.zeros((10, 3)))


def test_small_signal_response_and_phase_mismatch() -> None:
    amp = Amplifier(CONFIG)
    f = 50e3
    full = amp.frequency_response([f])[:, :, 0]
    assert np.array_equal(full, np.diag(np.diag(full)))  # a channel drives its own output
    h = np.diag(full)
    # Channel 3 lags channel 1 by its 5 degree all-pass plus its lower bandwidth.
    base = (
        Amplifier(AmplifierConfig(channels=3, bandwidth_hz=(300e3, 250e3, 200e3), filter_order=2))
        .frequency_response([f])[:, :, 0]
        .diagonal()
    )
    lag = np.degrees(np.angle(h / base))
    assert lag == pytest.approx([0.0, -2.0, -5.0], abs=1e-9)
    assert np.abs(h / base) == pytest.approx(1.0, abs=1e-9)
    t = np.arange(4000) / 1e6
    out = amp.process(0, np.column_stack([np.sin(2 * np.pi * f * t)] * 3))
    steady = out[2000:].T
    probe = np.exp(-2j * np.pi * f * t[2000:])
    measured = steady @ probe * 2 / steady.shape[1]
    expected = h * np.exp(-2j * np.pi * f * 0) / 1j
    assert np.abs(measured - expected).max() < 1e-3


def test_gain_checks_refuse_and_change_nothing() -> None:
    amp = Amplifier(CONFIG, gains=[1.0, 1.0, 1.0])
    with pytest.raises(DeviceError, match="gains must have 3 entries, got 2"):
        amp.set_gains([1.0, 2.0])
    with pytest.raises(DeviceError, match="gain of channel_2 is nan"):
        amp.set_gains([1.0, math.nan, 1.0])
    with pytest.raises(DeviceError, match="past the hard limits"):
        amp.set_gains([1.0, 1.0, 20.0], command_range_v=10.0)
    assert list(amp.gains) == [1.0, 1.0, 1.0]


@pytest.mark.parametrize(
    ("changes", "text"),
    [
        ({"limit_low_v": 200.0}, "limit_low_v"),
        ({"slew_rate_v_per_us": 0.0}, "slew_rate"),
        ({"bandwidth_hz": 600e3}, "below Nyquist"),
        ({"phase_mismatch_deg": 95.0}, "[0, 90)"),
        ({"channels": 0}, "channels"),
    ],
)
def test_bad_settings(changes: dict[str, object], text: str) -> None:
    with pytest.raises(DeviceError, match=text.replace("[", r"\[").replace(")", r"\)")):
        AmplifierConfig(**changes)  # type: ignore[arg-type]

"""Odd random-phase multisine: its line layout, and its distortion estimate on the bench.

A static nonlinearity of odd degree (the amplifier's symmetric slew limit) puts power on
odd bins only; one of even degree (clipping at the asymmetric -30 V / +130 V limits) on even
bins. The free odd bins and the even bins must see each apart, and a linear bench neither,
for every seed of the phases and of the sensor noise.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tube_modal_ros.devices.amplifier import AmplifierConfig
from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.devices.sensor import SensorConfig
from tube_modal_ros.errors import IdentificationError
from tube_modal_ros.identification.excitation import odd_multisine
from tube_modal_ros.identification.frf import per_line
from tube_modal_ros.identification.kinds import KINDS, SWEPT, SweepSettings, kind
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
MODEL = modal_model(Scanner.pt130(), n_modes=20, channels=True)
SEEDS = range(6)


@pytest.mark.parametrize("channels", [1, 2, 5])
def test_only_odd_bins_are_excited_and_each_group_leaves_one_free(channels: int) -> None:
    ex = odd_multisine(channels, resolution_hz=500.0, frequency_max_hz=120e3, seed=4)
    excited = np.concatenate(ex.lines)
    assert len(set(excited.tolist())) == excited.size  # channels disjoint
    assert np.all(excited % 2 == 1)
    odd = np.arange(3, 241, 2)  # odd bins of 1 .. 120 kHz in 500 Hz bins
    per_group = channels * -(-3 // channels)
    free = np.setdiff1d(odd, excited)
    groups = odd[: odd.size - odd.size % (per_group + 1)].reshape(-1, per_group + 1)
    assert all(np.intersect1d(group, free).size == 1 for group in groups)
    inside = (free > excited.min()) & (free < excited.max())
    assert np.array_equal(ex.detection[ex.detection % 2 == 1], free[inside])
    even = np.arange(excited.min() + 1, excited.max(), 2)
    assert np.array_equal(ex.detection[ex.detection % 2 == 0], even)
    spectrum = np.fft.rfft(ex.period, axis=1)
    for j, own in enumerate(ex.lines):
        active = np.nonzero(np.abs(spectrum[j]) > 1e-9 * np.abs(spectrum[j]).max())[0]
        assert np.array_equal(active, own)
    assert np.sqrt(np.mean(ex.period**2, axis=1)) == pytest.approx([5.0] * channels)
    again = odd_multisine(channels, resolution_hz=500.0, frequency_max_hz=120e3, seed=4)
    other = odd_multisine(channels, resolution_hz=500.0, frequency_max_hz=120e3, seed=5)
    assert np.array_equal(again.period, ex.period)
    assert not np.array_equal(other.period, ex.period)


def test_a_band_too_narrow_for_one_group_is_refused() -> None:
    with pytest.raises(IdentificationError, match="holds 2 odd lines, fewer than the 6"):
        odd_multisine(5, resolution_hz=1000.0, frequency_min_hz=1e3, frequency_max_hz=4e3)


def _levels(bench: Bench, seed: int, rms_v: float) -> tuple[float, float]:
    ex = odd_multisine(
        5, resolution_hz=500.0, rms_v=rms_v, periods=24, transient_periods=10, seed=seed
    )
    run = bench.run(ex.sample_major(0, ex.total_samples))
    fr = per_line(ex, run.measured_m[:, 0])
    assert fr.odd_distortion_db is not None and fr.even_distortion_db is not None
    return fr.odd_distortion_db, fr.even_distortion_db


def _bench(seed: int, **amplifier: float) -> Bench:
    config = AmplifierConfig(channels=5, **amplifier)  # type: ignore[arg-type]
    return Bench(MODEL, config, SensorConfig(seed=seed))


def test_a_linear_bench_shows_neither_odd_nor_even_distortion() -> None:
    levels = np.array([_levels(_bench(seed), seed, 5.0) for seed in SEEDS])
    print("linear bench, odd / even dB over noise:", levels.round(1).tolist())
    assert np.all(np.abs(levels) < 3.0)


def test_the_slew_limit_shows_on_the_odd_bins_only() -> None:
    levels = np.array([_levels(_bench(s, slew_rate_v_per_us=2.0), s, 5.0) for s in SEEDS])
    print("slew-limited bench, odd / even dB over noise:", levels.round(1).tolist())
    assert np.all(levels[:, 0] > 20.0)
    assert np.all(levels[:, 1] < 3.0)


def test_clipping_at_the_asymmetric_limits_shows_on_the_even_bins() -> None:
    levels = np.array([_levels(_bench(s), s, 25.0) for s in SEEDS])  # peaks reach -30 V
    print("clipping bench, odd / even dB over noise:", levels.round(1).tolist())
    assert np.all(levels[:, 1] > 20.0)


def test_the_table_generates_and_estimates_every_swept_kind() -> None:
    assert SWEPT == ("multisine", "odd_multisine", "chirp")
    settings = SweepSettings(
        channels=2,
        sample_rate_hz=1e6,
        frequency_min_hz=1e3,
        frequency_max_hz=50e3,
        resolution_hz=1000.0,
        amplitude_v=1.0,
        periods=4,
        transient_periods=1,
    )
    for name in SWEPT:
        entry = KINDS[name]
        assert entry.generate is not None
        ex = entry.generate(settings)
        assert ex.kind == name and ex.channels == 2
        fr = entry.estimate(ex, np.zeros(ex.total_samples) + 1e-12, ("a", "b"))
        assert fr.inputs == ("a", "b")
    with pytest.raises(IdentificationError, match="not one a sweep plays: multisine, odd_mult"):
        kind("stepped_sine", swept=True)
    with pytest.raises(IdentificationError, match="offline analysis handles: multisine, odd_"):
        kind("chirp", offline=True)

"""Excitation signals: interleaved lines, crest factor, periodicity, streaming by index."""

from __future__ import annotations

import numpy as np
import pytest

from tube_modal_ros.errors import IdentificationError
from tube_modal_ros.identification.excitation import chirp, multisine, stepped_sine


def test_multisine_lines_are_interleaved_and_cover_the_band() -> None:
    ex = multisine(
        5, resolution_hz=500.0, frequency_min_hz=1e3, frequency_max_hz=120e3, detection_lines=True
    )
    every = np.concatenate([*ex.lines, ex.detection])
    assert len(every) == len(set(every.tolist()))  # disjoint
    assert sorted(every) == list(range(2, 241))  # 1 kHz .. 120 kHz in 500 Hz bins
    spectrum = np.fft.rfft(ex.period, axis=1)
    for j, own in enumerate(ex.lines):
        active = np.nonzero(np.abs(spectrum[j]) > 1e-9 * np.abs(spectrum[j]).max())[0]
        assert np.array_equal(active, own)
    assert np.all(np.abs(spectrum[:, ex.detection]) < 1e-9 * np.abs(spectrum).max())


def test_schroeder_phases_keep_the_crest_factor_low() -> None:
    low = multisine(5, resolution_hz=100.0).crest_factor()
    random = multisine(5, resolution_hz=100.0, phases="random", seed=3).crest_factor()
    assert np.all(low < 2.0)
    assert np.mean(low) < np.mean(random)
    rms = np.sqrt(np.mean(multisine(5, rms_v=7.0).period ** 2, axis=1))
    assert rms == pytest.approx([7.0] * 5)


def test_samples_by_index_are_periodic_and_blockable() -> None:
    ex = multisine(2, resolution_hz=1000.0, periods=3, transient_periods=1)
    whole = ex.samples(0, ex.total_samples)
    assert whole.shape == (2, 4000)
    assert np.array_equal(whole[:, :1000], whole[:, 3000:])
    assert np.array_equal(np.hstack([ex.samples(0, 1234), ex.samples(1234, 2766)]), whole)
    with pytest.raises(IdentificationError, match="outside the excitation"):
        ex.samples(3990, 20)


def test_chirp_slots_and_stepped_sine_layout() -> None:
    ex = chirp(3, resolution_hz=1000.0, periods=2, transient_periods=1, method="logarithmic")
    assert ex.total_samples == 3 * 3 * 1000
    for channel, start, length in ex.slots:
        active = np.nonzero(np.any(ex.period != 0, axis=1))[0]
        assert channel in active
        others = np.delete(ex.period[:, start : start + length], channel, axis=0)
        assert not others.any()
    steps = stepped_sine(1, 3, [1e3, 2e3], cycles=10, settle_s=1e-3)
    assert [s[0] for s in steps.steps] == [1e3, 2e3]
    assert not steps.period[[0, 2]].any()


@pytest.mark.parametrize(
    ("call", "text"),
    [
        (lambda: multisine(5, frequency_min_hz=200e3, frequency_max_hz=100e3), "0 < low < high"),
        (lambda: multisine(5, frequency_max_hz=600e3), "Nyquist"),
        (lambda: multisine(5, resolution_hz=333.0), "whole number of samples"),
        (lambda: multisine(5, rms_v=-1.0), "rms_v must be > 0"),
        (lambda: multisine(5, phases="clever"), "schroeder or random"),
        (lambda: chirp(2, method="quadratic"), "linear or logarithmic"),
        (lambda: stepped_sine(4, 3, [1e3]), "outside"),
    ],
)
def test_bad_excitation_requests(call, text: str) -> None:
    with pytest.raises(IdentificationError, match=text):
        call()


@pytest.mark.parametrize(
    ("first", "count"),
    [(0, 1), (5, 12), (1990, 10), (1999, 2), (12345, 20000), (0, 4000), (2000, 6000), (7, 0)],
)
def test_sample_ranges_equal_the_period_indexed_sample_by_sample(first: int, count: int) -> None:
    ex = multisine(5, resolution_hz=500.0, periods=20, transient_periods=1)  # 2000 per period
    reference = ex.period[:, np.arange(first, first + count) % ex.period_samples]
    assert np.array_equal(ex.samples(first, count), reference)
    rows = ex.sample_major(first, count)
    assert rows.shape == (count, 5) and rows.flags.c_contiguous
    assert np.array_equal(rows, reference.T)
    with pytest.raises(ValueError, match="read-only"):
        ex.sample_major(0, 10)[0, 0] = 1.0  # a view of the period: nobody may change it

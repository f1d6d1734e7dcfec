"""Identification of the simulated PT130 bench against its exact composite response."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.signal

from tube_modal_ros.devices.amplifier import AmplifierConfig
from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.errors import IdentificationError
from tube_modal_ros.identification.excitation import chirp, multisine, stepped_sine
from tube_modal_ros.identification.fit import modal_fit
from tube_modal_ros.identification.frf import (
    FrequencyResponse,
    chirp_response,
    per_line,
    stepped_sine_response,
    welch_h1,
    welch_h2,
)
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
MODEL = modal_model(Scanner.pt130(), n_modes=30, channels=True)
SWEEP = {"resolution_hz": 500.0, "rms_v": 5.0, "periods": 240, "transient_periods": 10}


@pytest.fixture(scope="module")
def identified() -> tuple[Bench, FrequencyResponse]:
    bench = Bench(MODEL)  # sensor noise on (1e-12 m/sqrt(Hz)), 1 MHz
    ex = multisine(5, detection_lines=False, **SWEEP)
    assert ex.duration_s <= 0.5
    run = bench.run(ex.sample_major(0, ex.total_samples))
    return bench, per_line(ex, run.measured_m[:, 0], inputs=MODEL.input_names)


def test_bench_identification_within_1_percent_and_1_degree(identified) -> None:
    bench, fr = identified
    exact = bench.frequency_response(fr.frequency_hz)[0]
    band = (fr.frequency_hz >= 1e3) & (fr.frequency_hz <= 120e3)
    good = fr.excited[0] & (fr.coherence[0] >= 0.99) & band[None, :]
    ratio = fr.h[0][good] / exact[good]
    magnitude = np.abs(np.abs(ratio) - 1).max()
    phase = np.degrees(np.abs(np.angle(ratio))).max()
    print(
        f"{good.sum()} of {fr.excited[0].sum()} lines with coherence >= 0.99: "
        f"max |H| error {magnitude:.2%}, max phase error {phase:.3f} deg"
    )
    assert good.sum() > 0.9 * fr.excited[0].sum()
    assert magnitude <= 0.01
    assert phase <= 1.0
    # Every error is within what the estimator says about itself.
    noise = fr.noise[0][good] / np.abs(fr.h[0][good])
    assert (np.abs(ratio - 1) / noise).max() < 5


def test_modal_fit_recovers_modes_1_and_2(identified) -> None:
    _, fr = identified
    fit = modal_fit(fr, 2)
    truth_f, truth_z = MODEL.natural_frequency_hz[:2], MODEL.damping_ratio[:2]
    print("fitted", fit.natural_frequency_hz, fit.damping_ratio, "true", truth_f, truth_z)
    assert fit.natural_frequency_hz == pytest.approx(truth_f, rel=1e-3)
    assert fit.damping_ratio == pytest.approx(truth_z, rel=0.05)


def test_chirp_h1_and_multisine_agree_where_both_are_coherent(identified) -> None:
    _, fr = identified
    bench = Bench(MODEL)
    ex = chirp(5, resolution_hz=500.0, amplitude_v=5.0, periods=60, transient_periods=10)
    run = bench.run(ex.sample_major(0, ex.total_samples))
    ch = chirp_response(ex, run.measured_m[:, 0])
    compared = 0
    for j in range(5):
        f_ms, h_ms, c_ms = fr.for_input(j)
        where = np.searchsorted(ch.frequency_hz, f_ms)
        h_ch, c_ch = ch.h[0, j, where], ch.coherence[0, j, where]
        both = (c_ms >= 0.99) & (c_ch >= 0.99)
        ratio = h_ch[both] / h_ms[both]
        compared += both.sum()
        assert np.abs(np.abs(ratio) - 1).max() < 0.03, j
        assert np.degrees(np.abs(np.angle(ratio))).max() < 2.0, j
    assert compared > 150


def test_h1_h2_and_coherence_on_a_known_system() -> None:
    rng = np.random.default_rng(7)
    b, a = scipy.signal.butter(2, 0.2)
    u = rng.standard_normal(200_000)
    y = scipy.signal.lfilter(b, a, u)
    noisy = y + 0.05 * rng.standard_normal(y.size)
    h1 = welch_h1(u, noisy, 1.0, nperseg=1024)
    h2 = welch_h2(u, noisy, 1.0, nperseg=1024)
    _, exact = scipy.signal.freqz(b, a, worN=2 * np.pi * h1.frequency_hz)
    inband = h1.frequency_hz < 0.08
    assert np.abs(h1.h[0, 0, inband] / exact[inband] - 1).max() < 0.02
    # Output noise biases H2 up and leaves H1 unbiased: |H2| >= |H1| where noise matters.
    stop = h1.frequency_hz > 0.3
    assert np.median(np.abs(h2.h[0, 0, stop]) / np.abs(h1.h[0, 0, stop])) > 1.5
    assert h1.coherence[0, 0, inband].min() > 0.9 and h1.coherence[0, 0, stop].max() < 0.9


def test_two_inputs_at_once_with_h1() -> None:
    rng = np.random.default_rng(2)
    u = rng.standard_normal((2, 100_000))
    b1, a1 = scipy.signal.butter(1, 0.3)
    b2, a2 = scipy.signal.butter(2, 0.1)
    y = scipy.signal.lfilter(b1, a1, u[0]) + 0.5 * scipy.signal.lfilter(b2, a2, u[1])
    est = welch_h1(u, y, 1.0, nperseg=512, window="hann")
    _, e1 = scipy.signal.freqz(b1, a1, worN=2 * np.pi * est.frequency_hz)
    _, e2 = scipy.signal.freqz(b2, a2, worN=2 * np.pi * est.frequency_hz)
    assert np.abs(est.h[0, 0] - e1).max() < 0.03 and np.abs(est.h[0, 1] - 0.5 * e2).max() < 0.03


def test_stepped_sine_hits_the_exact_response() -> None:
    bench = Bench(MODEL)
    freqs = [5e3, 19e3, 30e3]
    ex = stepped_sine(0, 5, freqs, amplitude_v=5.0, cycles=200, settle_s=10e-3)
    run = bench.run(ex.sample_major(0, ex.total_samples))
    est = stepped_sine_response(ex, run.measured_m[:, 0])
    exact = bench.frequency_response(est.frequency_hz)[0, 0]
    assert np.abs(est.h[0, 0] / exact - 1).max() < 0.01


def test_detection_lines_reveal_slew_distortion() -> None:
    quiet = Bench(MODEL)
    loud = Bench(MODEL, AmplifierConfig(channels=5, slew_rate_v_per_us=2.0))
    ex = multisine(
        5, resolution_hz=1000.0, rms_v=5.0, periods=40, transient_periods=5, detection_lines=True
    )
    levels = []
    for bench in (quiet, loud):
        run = bench.run(ex.sample_major(0, ex.total_samples))
        levels.append(per_line(ex, run.measured_m[:, 0]).distortion_to_noise_db)
    assert levels[0] < 6.0
    assert levels[1] > 20.0


def test_bad_estimation_input() -> None:
    ex = multisine(2, resolution_hz=1000.0, periods=2)
    with pytest.raises(IdentificationError, match="output has 10 samples"):
        per_line(ex, np.zeros(10))
    with pytest.raises(IdentificationError, match="NaN or Inf"):
        per_line(ex, np.full(ex.total_samples, np.nan))
    with pytest.raises(IdentificationError, match="needs a periodic multisine"):
        per_line(chirp(2, resolution_hz=1000.0), np.zeros(10))
    with pytest.raises(IdentificationError, match="H2 is defined for one input"):
        welch_h2(np.zeros((2, 100)), np.zeros(100), 1.0, nperseg=16)
    with pytest.raises(IdentificationError, match="nperseg"):
        welch_h1(np.zeros(100), np.zeros(100), 1.0, nperseg=1000)

"""Sensor and plant: exact discretisation, block-split invariance, noise statistics, faults."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
import scipy.signal

from tube_modal_ros.devices.plant import Plant
from tube_modal_ros.devices.sensor import Sensor, SensorConfig
from tube_modal_ros.errors import DeviceError
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
MODEL = modal_model(Scanner.pt130(), n_modes=30)
RNG = np.random.default_rng(11)
DRIVE = RNG.standard_normal((6000, 5))


@pytest.fixture(scope="module")
def reference() -> np.ndarray:
    ss = MODEL.state_space()
    a, b, c, d, _ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1e-6, "foh")
    x = np.zeros(a.shape[0])
    out = np.empty(DRIVE.shape[0])
    for k in range(DRIVE.shape[0]):
        out[k] = (c @ x + d @ DRIVE[k])[0]
        x = a @ x + b @ DRIVE[k]
    return out


def test_plant_equals_the_foh_discretised_state_space(reference: np.ndarray) -> None:
    for chunk in (1, 7, 32, 64):
        y = Plant(MODEL, chunk=chunk).process(0, DRIVE)[:, 0]
        assert np.abs(y - reference).max() <= 1e-12 * np.abs(reference).max(), chunk


def test_plant_block_split_invariance() -> None:
    whole = Plant(MODEL).process(0, DRIVE)
    plant = Plant(MODEL)
    cuts = [0, 1, 31, 32, 33, 2000, 2001, 5999, 6000]
    parts = np.concatenate([plant.process(a, DRIVE[a:b]) for a, b in itertools.pairwise(cuts)])
    assert np.abs(parts - whole).max() <= 1e-12 * np.abs(whole).max()


def test_long_blocks_agree_with_blocks_of_a_few_chunks() -> None:
    """The chunk-state scan over 1250 chunks (50 000 samples in one block) agrees with
    blocks of a few chunks, a partial chunk and blocks of other lengths."""
    drive = np.random.default_rng(5).standard_normal((50_000, 5))
    whole = Plant(MODEL).process(0, drive)
    plant = Plant(MODEL)
    first, parts = 0, []
    for size in (7, 20, 333, 4000, 45_640):
        parts.append(plant.process(first, drive[first : first + size]))
        first += size
    assert np.abs(np.concatenate(parts) - whole).max() <= 1e-12 * np.abs(whole).max()


def test_plant_refuses_gaps_and_keeps_its_state() -> None:
    plant = Plant(MODEL)
    plant.process(0, DRIVE[:100])
    state = plant.state.copy()
    with pytest.raises(DeviceError, match="expected first_sample 100, got 101"):
        plant.process(101, DRIVE[100:200])
    with pytest.raises(DeviceError, match=r"input section_2 sample 150 is nan"):
        bad = DRIVE[100:200].copy()
        bad[50, 1] = math.nan
        plant.process(100, bad)
    assert np.array_equal(plant.state, state)
    plant.reset()
    assert plant.next_sample is None and not plant.state.any()


def test_plant_frequency_response_is_the_discrete_one() -> None:
    plant = Plant(MODEL)
    f = np.array([1e3, 19.4e3, 46e3, 110e3])
    ss = MODEL.state_space()
    a, b, c, d, _ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1e-6, "foh")
    z = np.exp(2j * np.pi * f * 1e-6)
    expected = np.stack(
        [(c @ np.linalg.solve(zk * np.eye(a.shape[0]) - a, b) + d)[0] for zk in z], axis=-1
    )
    assert np.abs(plant.frequency_response(f)[0] - expected).max() <= 1e-9 * np.abs(expected).max()
    # The input is linear between samples (a sampled continuous voltage): no lag, and the
    # triangle hold's sinc^2 (fT) attenuation against the continuous model.
    for f0 in (1e3, 58e3):
        ratio = plant.frequency_response([f0])[0, :, 0] / MODEL.frequency_response([f0])[0, :, 0]
        assert np.abs(np.angle(ratio)).max() < 1e-3, f0
        assert np.abs(ratio) == pytest.approx(np.sinc(f0 * 1e-6) ** 2, rel=2e-3), f0


def test_sensor_noise_is_reproducible_and_split_invariant() -> None:
    x = 1e-9 * np.sin(np.arange(20000) * 0.01)
    config = SensorConfig(noise_density_m_rthz=1e-12, resolution_m=0.0, seed=5)
    whole = Sensor(config).process(0, x)
    sensor = Sensor(config)
    cuts = [0, 3, 999, 1000, 15000, 20000]
    parts = np.concatenate([sensor.process(a, x[a:b]) for a, b in itertools.pairwise(cuts)])
    assert np.abs(parts - whole).max() <= 1e-12 * np.abs(whole).max()
    assert np.array_equal(Sensor(config).process(0, x), whole)


def test_sensor_noise_level_matches_its_density() -> None:
    config = SensorConfig(noise_density_m_rthz=2e-12, resolution_m=0.0, seed=1)
    sensor = Sensor(config)
    y = sensor.process(0, np.zeros(400_000))[1000:, 0]
    # White noise of std sigma through the discrete filter: variance sigma^2 sum h[k]^2.
    impulse = scipy.signal.lfilter(sensor.filter.b, sensor.filter.a, np.r_[1.0, np.zeros(4000)])
    expected = config.noise_std_m * math.sqrt(np.sum(impulse**2))
    assert y.std() == pytest.approx(expected, rel=0.02)
    # In band the density is the configured one: about 2e-12 m/sqrt(Hz) at 10 kHz.
    f, psd = scipy.signal.welch(y, fs=1e6, nperseg=8192)
    band = (f > 5e3) & (f < 20e3)
    assert math.sqrt(np.mean(psd[band]) / 2) == pytest.approx(2e-12, rel=0.1)


def test_sensor_range_resolution_and_bandwidth() -> None:
    config = SensorConfig(noise_density_m_rthz=0.0, range_m=1e-6, resolution_m=1e-9)
    sensor = Sensor(config)
    measured = sensor.process(0, np.full(3000, 5e-6))
    assert sensor.last_saturated_samples == sensor.saturated_samples > 0
    assert np.max(np.abs(measured)) <= 1e-6
    steps = np.unique(np.round(measured / 1e-9, 6))
    assert np.allclose(steps, np.round(steps))
    h = Sensor(SensorConfig()).frequency_response([100e3])[0, 0, 0]
    assert abs(h) == pytest.approx(1 / math.sqrt(2), rel=0.05)  # -3 dB at 100 kHz (ZOH aside)

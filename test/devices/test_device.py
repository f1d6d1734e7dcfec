"""One device interface: amplifier, plant, sensor and the bench take and give sample-major
blocks through ``process``, keep state across any split, refuse what does not continue the
stream, and report ``h[output, input, frequency]`` that a measured sine agrees with."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from tube_modal_ros.devices.amplifier import Amplifier, AmplifierConfig
from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.devices.device import Chain, Device
from tube_modal_ros.devices.plant import Plant
from tube_modal_ros.devices.sensor import Sensor, SensorConfig
from tube_modal_ros.errors import DeviceError
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
MODEL = modal_model(Scanner.pt130(), n_modes=20, channels=True)
QUIET = SensorConfig(noise_density_m_rthz=0.0, resolution_m=0.0)


def _devices() -> dict[str, Device]:
    return {
        "amplifier": Amplifier(AmplifierConfig(channels=5, phase_mismatch_deg=(0, 1, 2, 3, 4))),
        "plant": Plant(MODEL),
        "sensor": Sensor(QUIET),
        "bench": Bench(MODEL, sensor=QUIET),
    }


def _scale(device: Device) -> float:
    return 1e-8 if isinstance(device, Sensor) else 1.0  # the sensor takes metres


@pytest.mark.parametrize("name", list(_devices()))
def test_every_device_streams_sample_major_blocks_split_invariant(name: str) -> None:
    device = _devices()[name]
    rng = np.random.default_rng(2)
    x = _scale(device) * rng.standard_normal((3000, device.n_inputs))
    whole = device.process(0, x)
    assert whole.shape == (3000, device.n_outputs)
    device.reset()
    assert device.next_sample is None
    cuts = [0, 1, 40, 41, 2000, 3000]
    parts = np.vstack([device.process(a, x[a:b]) for a, b in itertools.pairwise(cuts)])
    assert np.abs(parts - whole).max() <= 1e-12 * np.abs(whole).max()
    assert device.next_sample == 3000


@pytest.mark.parametrize("name", list(_devices()))
def test_every_device_refuses_what_does_not_continue_the_stream(name: str) -> None:
    device = _devices()[name]
    n = device.n_inputs
    device.process(0, np.zeros((10, n)))
    with pytest.raises(DeviceError, match=f"{device.name}: .*expected first_sample 10, got 11"):
        device.process(11, np.zeros((5, n)))
    with pytest.raises(DeviceError, match=rf"expected samples of shape \(n, {n}\)"):
        device.process(10, np.zeros((5, n + 1)))
    bad = np.zeros((5, n))
    bad[3, n - 1] = math.nan
    name_of_last = device.input_names[-1]
    with pytest.raises(DeviceError, match=f"input {name_of_last} sample 13 is nan"):
        device.process(10, bad)
    assert device.next_sample == 10  # nothing was taken
    device.process(10, np.zeros((5, n)))


@pytest.mark.parametrize("name", list(_devices()))
def test_every_response_is_what_a_sine_measures(name: str) -> None:
    """The response ``h[output, input, f]`` against a sine through the running device."""
    device = _devices()[name]
    f = 21e3
    h = device.frequency_response([f])
    assert h.shape == (device.n_outputs, device.n_inputs, 1)
    count = 2000  # 42 periods of 21 kHz at 1 MHz, whole
    t = np.arange(12 * count) / device.sample_rate_hz  # the transient of mode 1 decays
    for j in (0, device.n_inputs - 1):
        device.reset()
        x = np.zeros((t.size, device.n_inputs))
        x[:, j] = 0.1 * _scale(device) * np.sin(2 * np.pi * f * t)
        out = j if device.n_outputs > 1 else 0  # the amplifier's channel j drives output j
        y = device.process(0, x)[-count:, out]
        probe = np.exp(-2j * np.pi * f * t[-count:])
        measured = (y @ probe) * 2 / count / (0.1 * _scale(device)) * 1j
        assert abs(measured / h[out, j, 0] - 1) < 2e-3, (name, j)


def test_a_chain_is_its_parts_in_series() -> None:
    amp, plant = Amplifier(AmplifierConfig(channels=5)), Plant(MODEL)
    sensor = Sensor(QUIET)
    chain = Chain("rig", (amp, plant, sensor))
    f = np.array([1e3, 19e3, 60e3])
    expected = (
        amp.frequency_response(f).diagonal().T[None]
        * plant.frequency_response(f)
        * sensor.frequency_response(f)
    )
    assert np.abs(chain.frequency_response(f) - expected).max() <= 1e-15
    x = np.random.default_rng(4).standard_normal((500, 5))
    y = chain.process(0, x)
    alone = [Amplifier(AmplifierConfig(channels=5)), Plant(MODEL), Sensor(QUIET)]
    step = x
    for device, kept in zip(alone, chain.last, strict=True):
        step = device.process(0, step)
        assert np.array_equal(step, kept)
    assert np.array_equal(step, y)


def test_a_chain_refused_block_changes_none_of_its_parts() -> None:
    chain = Chain("rig", (Amplifier(AmplifierConfig(channels=5)), Plant(MODEL)))
    chain.process(0, np.zeros((10, 5)))
    chain.devices[1].process(10, np.zeros((5, 5)))  # the plant was driven on its own
    with pytest.raises(DeviceError, match="plant: .*expected first_sample 15, got 10"):
        chain.process(10, np.zeros((5, 5)))
    assert chain.devices[0].next_sample == 10 and chain.next_sample == 10


def test_a_chain_refuses_parts_that_do_not_fit() -> None:
    with pytest.raises(DeviceError, match="plant has 1 outputs but amplifier takes 5 inputs"):
        Chain("rig", (Plant(MODEL), Amplifier(AmplifierConfig(channels=5))))
    slow = Sensor(SensorConfig(sample_rate_hz=5e5, bandwidth_hz=1e5))
    with pytest.raises(DeviceError, match="plant runs at 1e\\+06 Hz but sensor at 500000 Hz"):
        Chain("rig", (Plant(MODEL), slow))

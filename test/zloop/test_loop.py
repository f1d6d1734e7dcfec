"""The sample loop: the bench's own parts, anti-windup, contact, the loop's figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.errors import DeviceError, TuningError
from tube_modal_ros.zloop.controller import Controller, Notch
from tube_modal_ros.zloop.figures import loop_figures
from tube_modal_ros.zloop.loop import ZLoop


def test_open_loop_is_the_bench_sample_for_sample(bench: Bench) -> None:
    """With zero controller gains the loop is the open bench: the same amplifier, plant and
    sensor numbers (noise stream included) for the same drive."""
    rng = np.random.default_rng(3)
    drive = 4.0 * rng.standard_normal(30_000)
    gains = np.array([0.3, 1.0, 0.7, 1.0, 0.5])
    loop = ZLoop(bench, gains, Controller())
    first = loop.run(injection=drive[:11_111])
    second = loop.run(injection=drive[11_111:])
    out = np.concatenate([first, second])
    bench.amplifier.set_gains(gains)
    bench.reset()
    run = bench.run(bench.amplifier.drives(drive), block=7_000)
    bench.amplifier.set_gains(np.ones(5))
    bench.reset()
    assert np.array_equal(out[:, 0], run.measured_m[:, 0])
    scale = np.abs(run.displacement_m).max()
    assert np.abs(out[:, 3] - run.displacement_m[:, 0]).max() < 1e-9 * scale


def test_small_signal_loop_equals_its_analysis(bench: Bench) -> None:
    """A sine on the reference through the running loop gives the closed loop the
    controller's frequency-domain analysis predicts (limits inactive, noise off)."""
    quiet = Bench(
        bench.model,
        bench.amplifier.config,
        dataclass_replace(bench.sensor.config, noise_density_m_rthz=0.0),
    )
    controller = Controller("I+notch", ki=5e11, notches=(Notch(19.27e3, 0.3, 40.0),))
    for f in (500.0, 3000.0):
        loop = ZLoop(quiet, np.ones(5), controller)
        n = int(40 * 1e6 / f)
        t = np.arange(n) / 1e6
        out = loop.run(reference=1e-9 * np.sin(2 * math.pi * f * t))
        tail = slice(n // 2, n)
        basis = np.exp(-2j * math.pi * f * t[tail])
        measured = 2 * np.mean(out[tail, 0] * basis) / (1e-9 * -1j)
        predicted = loop.frequency_response([f])[0, 0, 0]
        assert abs(measured / predicted - 1) < 0.01, (f, measured, predicted)


def dataclass_replace(obj, **changes):  # type: ignore[no-untyped-def]
    import dataclasses

    return dataclasses.replace(obj, **changes)


def test_anti_windup_holds_the_integrator_at_the_range(bench: Bench) -> None:
    """A reference past the stroke drives the command to its limit; the integrator stops
    there (conditional integration) and the loop is back on a reachable reference within
    a millisecond, as without any windup."""
    loop = ZLoop(bench, np.ones(5), Controller(ki=5e10))
    _, high = loop.command_range_v
    loop.run(reference=np.full(50_000, 5e-6))  # 5 um: far past the ~1.4 um of stroke
    assert loop.counters.command_limited > 0
    assert loop.counters.windup_held > 0
    assert loop.integrator_v <= high + 1.0
    out = loop.run(reference=np.full(40_000, 0.2e-6))
    error = np.abs(out[:, 1])
    back = np.nonzero(error < 0.02e-6)[0]
    assert back.size and back[0] < 30_000, "the loop did not come back from the limit"


def test_loop_figures_of_an_integrator_with_delay() -> None:
    """L = k e^{-s tau} / s: crossover k, PM = 90 deg - k tau, GM at pi / (2 tau)."""
    k, tau = 2 * math.pi * 1e3, 50e-6
    f = np.geomspace(1.0, 1e5, 200_001)
    s = 2j * math.pi * f
    loop = k * np.exp(-s * tau) / s
    figures = loop_figures(f, loop, loop / (1 + loop))
    assert figures.crossover_hz == pytest.approx(k / (2 * math.pi), rel=1e-4)
    assert figures.phase_margin_deg == pytest.approx(90 - math.degrees(k * tau), abs=0.01)
    w180 = math.pi / (2 * tau)
    assert figures.gain_margin_db == pytest.approx(20 * math.log10(w180 / k), abs=0.01)
    assert figures.modulus_margin == pytest.approx(np.abs(1 + loop).min())


def test_bad_controllers_and_loops_are_refused_with_the_value(bench: Bench) -> None:
    with pytest.raises(TuningError, match=r"width must be in \(0, 1\), got 2"):
        Notch(20e3, width=2.0)
    with pytest.raises(TuningError, match=r"delay_samples must be an integer in \[1, 1000\]"):
        Controller(delay_samples=0)
    with pytest.raises(TuningError, match="structure 'PID' is not one of"):
        Controller("PID")
    with pytest.raises(TuningError, match="ki must be finite, got nan"):
        Controller(ki=float("nan"))
    with pytest.raises(TuningError, match=r"notch at 600000 Hz is above Nyquist \(500000 Hz\)"):
        Controller(notches=(Notch(6e5),)).series_sos()
    with pytest.raises(DeviceError, match="gain of section_3 is nan; must be finite"):
        ZLoop(bench, [1, 1, float("nan"), 1, 1], Controller())
    with pytest.raises(DeviceError, match="controller sample rate 2e\\+06 Hz differs"):
        ZLoop(bench, np.ones(5), Controller(sample_rate_hz=2e6))
    loop = ZLoop(bench, np.ones(5), Controller())
    with pytest.raises(DeviceError, match="input reference sample 3 is nan"):
        loop.run(reference=[0, 0, 0, float("nan")])

"""Controllers designed from the measurement hold on the bench: margins as designed, over
spread and noise seeds and with every mode shifted."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.errors import TuningError
from tube_modal_ros.zloop.controller import Controller
from tube_modal_ros.zloop.design import (
    Design,
    DesignBounds,
    check_controller,
    design_controller,
    plant_variants,
)
from tube_modal_ros.zloop.loop import ZLoop
from tube_modal_ros.zloop.measure import MovedMeasurement, closed_loop_sweep, measure_moved
from tube_modal_ros.zloop.study import Measurement, identify, retuned_drives

# What "the measured margins are within a stated tolerance of the design's" means here.
CROSSOVER_REL = 0.08
GM_DB = 1.0
PM_DEG = 4.0
MM = 0.03


def _measured(bench: Bench, gains: np.ndarray, controller: Controller):  # type: ignore[no-untyped-def]
    bench.reset()
    loop = ZLoop(bench, gains, controller)
    loop.run(samples=50_000)
    sweep = closed_loop_sweep(loop)
    assert not loop.counters.command_limited
    return sweep.figures


def _agree(design, measured) -> None:  # type: ignore[no-untyped-def]
    d = design.nominal
    assert measured.crossover_hz == pytest.approx(d.crossover_hz, rel=CROSSOVER_REL)
    assert measured.gain_margin_db == pytest.approx(d.gain_margin_db, abs=GM_DB)
    assert measured.phase_margin_deg == pytest.approx(d.phase_margin_deg, abs=PM_DEG)
    assert measured.modulus_margin == pytest.approx(d.modulus_margin, abs=MM)


@pytest.fixture(scope="module")
def designs(measurement: Measurement) -> dict[str, Design]:
    """The structures designed for uniform drive from the bench's measurement."""
    return {
        s: design_controller(measurement.fit, np.ones(5), measurement.band_hz, s)
        for s in ("I", "I+notch", "IRC", "PPF")
    }


def _holds_when_moved(design: Design, moved: MovedMeasurement) -> None:
    """The certified bounds met on the benches with the modes moved, within the stated
    uncertainty of the measurement (two standard deviations)."""
    b, w, u = design.bounds, moved.worst, moved.uncertainty
    assert len(moved.moved) == 4
    assert w.gain_margin_db >= b.gain_margin_db - u["gain_margin_db"], moved.moved
    assert w.phase_margin_deg >= b.phase_margin_deg - u["phase_margin_deg"], moved.moved
    assert w.modulus_margin >= b.modulus_margin - u["modulus_margin"], moved.moved
    assert 0 < u["modulus_margin"] < 0.03 and 0 < u["phase_margin_deg"] < 4


@pytest.mark.parametrize("structure", ["I", "I+notch", "IRC", "PPF"])
def test_designed_loop_measures_as_designed(
    bench: Bench, designs: dict[str, Design], structure: str
) -> None:
    gains = np.ones(5)
    design = designs[structure]
    bounds = design.bounds
    assert design.worst.meets(
        bounds.gain_margin_db, bounds.phase_margin_deg, bounds.modulus_margin
    )
    moved = measure_moved(bench, gains, design.controller, design.constraint.mode_hz)
    _agree(design, moved.nominal.figures)
    _holds_when_moved(design, moved)


@pytest.mark.parametrize("drive", ["uniform", "modal (stroke)"])
def test_irc_in_tracking_form_reaches_past_a_third_of_mode_1(
    bench: Bench, measurement: Measurement, drive: str
) -> None:
    """The integrator inside the damping loop: the crossover at 3.8 kHz and more (a fifth of
    mode 1) with the margins, peaking at most 3 dB, as measured on the bench and with every
    mode and the binding mode moved."""
    gains = retuned_drives(measurement)[drive]
    design = design_controller(measurement.fit, gains, measurement.band_hz, "IRC")
    assert "tracking form" in design.controller.describe()
    moved = measure_moved(bench, gains, design.controller, design.constraint.mode_hz)
    m = moved.nominal.figures
    assert m.crossover_hz >= 3.8e3
    assert m.meets(6.0, 45.0, 0.5), m
    assert m.peaking_db <= 3.0
    _holds_when_moved(design, moved)
    assert "inside the searched region" in design.search


def _margin_near(margin: str, f: np.ndarray, loop: np.ndarray) -> float:
    """The named margin of ``loop`` over the frequencies given (the least there)."""
    if margin == "modulus margin":
        return float(np.abs(1 + loop).min())
    if margin == "phase margin":
        m = np.log(np.abs(loop))
        k = np.nonzero(np.signbit(m[:-1]) != np.signbit(m[1:]))[0]
        t = m[k] / (m[k] - m[k + 1])
        value = loop[k] + t * (loop[k + 1] - loop[k])
        return float((180 - np.abs(np.degrees(np.angle(value)))).min())
    im = loop.imag
    k = np.nonzero((np.signbit(im[:-1]) != np.signbit(im[1:])) & (loop.real[:-1] < 0))[0]
    t = im[k] / (im[k] - im[k + 1])
    re = loop[k].real + t * (loop[k + 1].real - loop[k].real)
    return float((-20 * np.log10(-re)).min())


def test_the_binding_constraint_is_the_one_that_stops_the_gain(
    measurement: Measurement, designs: dict[str, Design]
) -> None:
    """Just above the design's gain the named margin, on the named variant, at the named
    frequency, is the one past its bound; at the design's gain it holds."""
    gains = np.ones(5)
    for structure in ("I+notch", "IRC", "PPF"):
        design = designs[structure]
        c = design.constraint
        variants = plant_variants(measurement.fit, gains, measurement.band_hz, 0.01)
        plants = dict(
            zip(
                ("as fitted", *variants.labels), (variants.nominal, *variants.shifted), strict=True
            )
        )
        plant = plants[c.variant]
        f = variants.frequency_hz
        guarded = design.bounds.guarded()
        bound = {
            "gain margin": guarded.gain_margin_db,
            "phase margin": guarded.phase_margin_deg,
            "modulus margin": guarded.modulus_margin,
        }[c.margin]
        assert c.bound == pytest.approx(bound)
        for factor, holds in ((1.0, True), (1.02, False)):
            loop = design.controller.scaled(factor).loop_gain(plant, f)
            near = np.abs(np.log(f / c.frequency_hz)) < 0.05
            value = _margin_near(c.margin, f[near], loop[near])
            assert (value >= bound * (1 - 1e-6)) is holds, (structure, factor, value, c)
        assert f"{c.frequency_hz / 1e3:.2f} kHz" in design.binding and c.variant in design.binding


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_design_holds_over_spread_and_noise_seeds(
    make_bench: Callable[..., Bench], seed: int
) -> None:
    """Other piezo spreads and noise streams: each designed I+notch, IRC and PPF loop
    measures as designed on its own bench, and its certified margins hold with the modes
    moved."""
    bench = make_bench(spread_seed=seed, sensor_seed=100 + seed)
    measurement = identify(bench)
    gains = np.ones(5)
    for structure in ("I+notch", "IRC", "PPF"):
        design = design_controller(measurement.fit, gains, measurement.band_hz, structure)
        moved = measure_moved(bench, gains, design.controller, design.constraint.mode_hz)
        _agree(design, moved.nominal.figures)
        _holds_when_moved(design, moved)


def test_notch_and_damping_beat_the_bare_integrator(
    measurement: Measurement, designs: dict[str, Design]
) -> None:
    """Mode 1 limits a bare integrator to about 0.5 f1 / Q; a notch on it or damping it
    raises the crossover many times over."""
    mode1 = measurement.fit.modes[0]
    q = 1 / (2 * mode1.damping_ratio)
    bare = designs["I"].nominal.crossover_hz
    assert bare == pytest.approx(mode1.natural_frequency_hz / (2 * q), rel=0.5)
    assert designs["I+notch"].nominal.crossover_hz > 10 * bare
    assert designs["IRC"].nominal.crossover_hz > 10 * bare
    assert "mode 1" in designs["I"].binding and "mode 1" in designs["I+notch"].binding


def test_a_controller_past_its_margins_is_refused_with_them(
    measurement: Measurement, designs: dict[str, Design]
) -> None:
    gains = np.ones(5)
    bounds = DesignBounds()
    design = designs["I"]
    variants = plant_variants(measurement.fit, gains, measurement.band_hz, bounds.shift)
    check_controller(design.controller, variants, bounds)  # the design itself passes
    with pytest.raises(TuningError, match=r"controller refused: GM -?\d+\.\d dB, PM"):
        check_controller(design.controller.scaled(4.0), variants, bounds)
    with pytest.raises(TuningError, match="gain_margin_db must be in"):
        DesignBounds(gain_margin_db=-3)


def test_an_impossible_bound_is_refused_with_the_margins_reached(
    measurement: Measurement,
) -> None:
    with pytest.raises(TuningError, match=r"no IRC controller meets GM >= 40 dB.*at the smallest"):
        design_controller(
            measurement.fit,
            np.ones(5),
            measurement.band_hz,
            "IRC",
            bounds=DesignBounds(gain_margin_db=40.0, phase_margin_deg=89.0, modulus_margin=0.99),
        )

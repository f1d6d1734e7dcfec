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
from tube_modal_ros.zloop.measure import closed_loop_sweep, shifted_bench
from tube_modal_ros.zloop.study import Measurement, identify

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
    """The three structures designed for uniform drive from the bench's measurement."""
    return {
        s: design_controller(measurement.fit, np.ones(5), measurement.band_hz, s)
        for s in ("I", "I+notch", "IRC")
    }


@pytest.mark.parametrize("structure", ["I", "I+notch", "IRC"])
def test_designed_loop_measures_as_designed(
    bench: Bench, designs: dict[str, Design], structure: str
) -> None:
    gains = np.ones(5)
    design = designs[structure]
    bounds = design.bounds
    assert design.worst.meets(
        bounds.gain_margin_db, bounds.phase_margin_deg, bounds.modulus_margin
    )
    measured = _measured(bench, gains, design.controller)
    _agree(design, measured)
    for factor in (0.99, 1.01):  # the bench's modes moved, the controller kept
        moved = _measured(shifted_bench(bench, factor), gains, design.controller)
        assert moved.gain_margin_db >= bounds.gain_margin_db - GM_DB
        assert moved.phase_margin_deg >= bounds.phase_margin_deg - PM_DEG
        assert moved.modulus_margin >= bounds.modulus_margin - MM


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_design_holds_over_spread_and_noise_seeds(
    make_bench: Callable[..., Bench], seed: int
) -> None:
    """Other piezo spreads and noise streams: each designed I+notch and IRC loop measures
    as designed on its own bench."""
    bench = make_bench(spread_seed=seed, sensor_seed=100 + seed)
    measurement = identify(bench)
    gains = np.ones(5)
    for structure in ("I+notch", "IRC"):
        design = design_controller(measurement.fit, gains, measurement.band_hz, structure)
        _agree(design, _measured(bench, gains, design.controller))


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

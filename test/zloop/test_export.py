"""The designed controller leaves Python as second-order sections: read back with scipy, the
file's response is the loop's controller; quantised, its margins are recomputed on the
certified plants and an export that loses them is refused."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import sosfreqz

from tube_modal_ros.errors import TuningError
from tube_modal_ros.zloop.design import Design, PlantVariants, design_controller, plant_variants
from tube_modal_ros.zloop.export import export_controller, read_export, write_export
from tube_modal_ros.zloop.figures import loop_figures
from tube_modal_ros.zloop.study import Measurement

F = np.geomspace(50.0, 400e3, 400)


@pytest.fixture(scope="module")
def certified(measurement: Measurement) -> dict[str, tuple[Design, PlantVariants]]:
    gains = np.ones(5)
    out = {}
    for structure in ("I+notch", "IRC"):
        design = design_controller(measurement.fit, gains, measurement.band_hz, structure)
        variants = plant_variants(measurement.fit, gains, measurement.band_hz, design.bounds.shift)
        out[structure] = (design, variants)
    return out


def _path(data: dict, name: str, f: np.ndarray, fs: float) -> np.ndarray:  # type: ignore[type-arg]
    path = data["paths"][name]
    sections = np.asarray(path["sections"], dtype=float)
    if sections.size == 0:
        return np.zeros(f.size, dtype=complex)
    _, h = sosfreqz(sections, worN=f, fs=fs)
    return path["gain"] * h


def _margins_from_file(data: dict, variants: PlantVariants) -> tuple[float, float, float]:  # type: ignore[type-arg]
    """GM, PM, MM of the file's coefficients on every certified plant, the least of each."""
    f, fs = variants.frequency_hz, data["sample_rate_hz"]
    e, y = _path(data, "error", f, fs), _path(data, "measurement", f, fs)
    delay = np.exp(-2j * math.pi * f * data["delay_samples"] / fs)
    figures = []
    for plant in (variants.nominal, *variants.shifted):
        loop = delay * (e - y) * plant
        figures.append(loop_figures(f, loop, loop / (1 + loop)))
    return (
        min(x.gain_margin_db for x in figures),
        min(x.phase_margin_deg for x in figures),
        min(x.modulus_margin for x in figures),
    )


@pytest.mark.parametrize("bits", [0, 18])
@pytest.mark.parametrize("structure", ["I+notch", "IRC"])
def test_the_exported_sections_are_the_loop_controller(
    certified: dict[str, tuple[Design, PlantVariants]], tmp_path: Path, structure: str, bits: int
) -> None:
    design, variants = certified[structure]
    controller = design.controller
    file = write_export(export_controller(design, variants, bits=bits), tmp_path / "z.yaml")
    data = read_export(file)
    assert data["sample_rate_hz"] == controller.sample_rate_hz
    assert data["structure"] == structure and data["delay_samples"] == 1
    fs = data["sample_rate_hz"]
    e_file, y_file = _path(data, "error", F, fs), _path(data, "measurement", F, fs)
    e, y = controller.paths(F)
    for path in data["paths"].values():  # a0 = 1, every pole but the integrator's inside
        sections = np.asarray(path["sections"])
        if sections.size:
            assert np.all(sections[:, 3] == 1.0)
    if bits == 0:
        np.testing.assert_allclose(e_file, e, rtol=1e-9)
        np.testing.assert_allclose(y_file, y, rtol=1e-9, atol=1e-9 * np.abs(y).max(initial=0))
    else:
        assert data["quantisation"]["bits"] == 18
        for path in data["paths"].values():
            if not path["sections"]:
                continue
            fixed = path["fixed_point"]
            limit = 2 ** (bits - 1)
            for row, ints, fb in zip(
                path["sections"], fixed["coefficients"], fixed["fraction_bits"], strict=True
            ):
                assert all(isinstance(i, int) and -limit <= i < limit for i in ints)
                assert [i / 2**fb for i in ints] == row  # the floats are the integers
            assert abs(fixed["gain_mantissa"]) < limit
            assert fixed["gain_mantissa"] * 2.0 ** fixed["gain_exponent"] == path["gain"]
        # off the notches the quantised controller is the designed one to what 18 bits
        # hold: a coefficient step 2^-15 over a section's 1 + a1 + a2 (0.015 for a notch at
        # 19 kHz), a few 1e-3 of its gain
        away = np.all(
            [np.abs(F / n.frequency_hz - 1) > 0.5 for n in controller.notches] or [True], axis=0
        )
        np.testing.assert_allclose(e_file[away], e[away], rtol=1e-2)
    gm, pm, mm = _margins_from_file(data, variants)
    stated = data["margins"]["worst"]
    assert gm == pytest.approx(stated["gain_margin_db"], abs=1e-6)
    assert pm == pytest.approx(stated["phase_margin_deg"], abs=1e-6)
    assert mm == pytest.approx(stated["modulus_margin"], abs=1e-9)
    bounds = design.bounds
    assert gm >= bounds.gain_margin_db and pm >= bounds.phase_margin_deg
    assert mm >= bounds.modulus_margin


def test_an_export_that_loses_the_margins_is_refused_naming_them(
    certified: dict[str, tuple[Design, PlantVariants]],
) -> None:
    design, variants = certified["I+notch"]  # a 60 dB notch: its zeros 5e-5 inside the circle
    with pytest.raises(
        TuningError,
        match=r"export refused: the 10-bit coefficients of I\+notch no longer meet the margins: "
        r".*(gain|phase|modulus) margin .* < ",
    ):
        export_controller(design, variants, bits=10)
    with pytest.raises(TuningError, match="bits must be 0 .* or an integer in \\[8, 64\\], got 4"):
        export_controller(design, variants, bits=4)


def test_a_file_of_another_kind_is_refused(tmp_path: Path) -> None:
    other = tmp_path / "other.yaml"
    other.write_text("format: something else\n")
    with pytest.raises(TuningError, match="not a z-controller export"):
        read_export(other)

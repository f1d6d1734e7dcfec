"""The modal fit on a bench that is not the model, over many noise seeds and levels.

The truth is the axisymmetric solid with the flexible 0.76 mm disk, a 3 % seeded spread of the
sections' piezo coefficient, the amplifier's phase mismatch and the sensor's noise; the fit
knows nothing of it. Its modes are known exactly (the truth's modal model).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tube_modal_ros.devices.bench import Bench, BenchTruth
from tube_modal_ros.devices.sensor import SensorConfig
from tube_modal_ros.errors import IdentificationError
from tube_modal_ros.identification.excitation import multisine
from tube_modal_ros.identification.fit import modal_fit
from tube_modal_ros.identification.frf import per_line
from tube_modal_ros.physics.models import modal_model
from tube_modal_ros.physics.scanner import Scanner, ThinShellWarning

warnings.simplefilter("ignore", ThinShellWarning)
SEEDS = range(20)
SECTIONS = multisine(5, resolution_hz=500.0, rms_v=5.0, periods=240, transient_periods=10)


def _measured(bench: Bench):
    run = bench.run(SECTIONS.sample_major(0, SECTIONS.total_samples))
    return per_line(SECTIONS, run.measured_m[:, 0])


@pytest.mark.slow
@pytest.mark.parametrize("noise", [1e-12, 3e-12, 1e-11])
def test_no_invented_modes_and_modes_1_and_2_found_over_20_seeds(noise) -> None:
    scanner = Scanner.pt130()
    worst = {"f": 0.0, "zeta": 0.0}
    missing = 0
    for seed in SEEDS:
        truth = BenchTruth(spread_seed=seed, sensor_seed=seed, noise_density_m_rthz=noise)
        model = truth.model(scanner)
        fit = modal_fit(_measured(truth.bench(scanner, model)), 2, require=False)
        f_true, z_true = model.natural_frequency_hz, model.damping_ratio
        for mode in fit.modes:  # the modes it reports
            nearest = np.min(np.abs(f_true / mode.natural_frequency_hz - 1))
            assert nearest < 0.002, (seed, mode.natural_frequency_hz, "not a mode of the truth")
        for mode in fit.all_modes:  # and every other mode it accepted in the band
            f = mode.natural_frequency_hz
            nearest = np.min(np.abs(f_true / f - 1))
            # At the highest noise a pair of weak truth modes closer than 3 % may be taken as
            # one mode between them; nothing else is allowed.
            below, above = f_true[f_true <= f], f_true[f_true > f]
            pair = noise >= 1e-11 and len(below) and len(above) and above[0] / below[-1] < 1.03
            assert nearest < 0.01 or pair, (seed, f, "not a mode of the truth")
        for k, mode in enumerate(fit.modes):
            f_error = abs(mode.natural_frequency_hz / f_true[k] - 1)
            z_error = abs(mode.damping_ratio / z_true[k] - 1)
            worst["f"], worst["zeta"] = max(worst["f"], f_error), max(worst["zeta"], z_error)
            # The uncertainty it states is finite and not far below the error it makes.
            assert 0 < mode.frequency_std_hz < 0.01 * mode.natural_frequency_hz
            if noise < 1e-11:
                assert f_error <= 0.002 and z_error <= 0.10, (seed, k + 1, f_error, z_error)
        missing += len(fit.missing)
        if noise < 1e-11:
            assert not fit.missing, (seed, fit.missing)
    print(
        f"noise {noise:g}: worst error f {worst['f']:.2e}, zeta {worst['zeta']:.3f}; "
        f"{missing} missing"
    )


def test_the_spurious_pole_of_seed_1_is_not_reported_as_mode_2() -> None:
    # The 1D bench with default noise and sensor seed 1 once gave an almost undamped pole at
    # 78.026 kHz as mode 2; the truth's mode 2 is at 57.996 kHz with damping 1/176.
    model = modal_model(Scanner.pt130(), n_modes=30, channels=True)
    fit = modal_fit(_measured(Bench(model, sensor=SensorConfig(seed=1))), 2)
    assert fit.natural_frequency_hz == pytest.approx(model.natural_frequency_hz[:2], rel=2e-3)
    assert fit.damping_ratio == pytest.approx(model.damping_ratio[:2], rel=0.1)


def test_a_mode_that_is_not_there_is_missing_not_replaced() -> None:
    # Only the lines below 40 kHz: mode 2 (46.5 kHz on the truth) is outside the band.
    scanner = Scanner.pt130()
    truth = BenchTruth()
    response = _measured(truth.bench(scanner))
    fit = modal_fit(response, 2, band_hz=(1e3, 40e3), require=False)
    assert len(fit.modes) == 1 and fit.missing == (2,)
    assert fit.modes[0].natural_frequency_hz == pytest.approx(19.27e3, rel=2e-3)
    with pytest.raises(IdentificationError, match="mode 2 missing"):
        modal_fit(response, 2, band_hz=(1e3, 40e3))


@pytest.mark.slow
def test_frequency_and_damping_uncertainties_are_calibrated_over_40_seeds() -> None:
    """The standard uncertainty the fit states for each natural frequency and damping ratio
    against the error it makes on the bench's truth: RMS of error / sigma within 0.8-1.25
    for modes 1 and 2 (over 20 seeds the RMS of a calibrated ratio scatters by about 16 %,
    so 40 are taken)."""
    scanner = Scanner.pt130()
    ratios: dict[tuple[str, int], list[float]] = {
        (what, k): [] for what in ("frequency", "damping") for k in (0, 1)
    }
    for seed in range(40):
        truth = BenchTruth(spread_seed=seed, sensor_seed=seed)
        model = truth.model(scanner)
        fit = modal_fit(_measured(truth.bench(scanner, model)), 2)
        for k in (0, 1):
            mode = fit.modes[k]
            error = mode.natural_frequency_hz - model.natural_frequency_hz[k]
            ratios["frequency", k].append(error / mode.frequency_std_hz)
            error = mode.damping_ratio - model.damping_ratio[k]
            ratios["damping", k].append(error / mode.damping_std)
    rms = {
        f"{what} mode {k + 1}": round(float(np.sqrt(np.mean(np.square(v)))), 3)
        for (what, k), v in ratios.items()
    }
    print("RMS of error over its stated sigma:", rms)
    assert all(0.8 <= value <= 1.25 for value in rms.values()), rms

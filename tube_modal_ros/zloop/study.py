"""The closed-loop table: drives x controller structures, designed from the measurement and
measured on the bench.

For one scanner and its bench (:class:`~..devices.bench.BenchTruth`): the per-section
responses are measured with a multisine (the identification of the suite), fitted; the drives
are uniform, the retuned modal gains (the paper's objective and the stroke objective, mode 2
suppressed, from the same measurement) and any given; for each drive and structure a
controller is designed at the margins (:mod:`.design`) and closed on the bench, where a
closed-loop sweep measures it (:mod:`.measure`), and again on the benches with every mode and
the binding mode moved -1 % and +1 %. Beside each drive: the offline figure of
:func:`..tuning.merit.integral_bandwidth` (nominal model, no sensor, amplifier or delays,
an exact notch on mode 1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..arrays import Array
from ..devices.bench import Bench
from ..errors import TuningError
from ..identification.excitation import multisine
from ..identification.fit import ModalFit, modal_fit
from ..identification.frf import FrequencyResponse, per_line
from ..physics.modal import ModalModel
from ..tuning.merit import integral_bandwidth
from ..tuning.retune import SUPPRESSION_DEPTHS_DB, gains_from_measurement
from ..tuning.stroke import stroke_gains
from .controller import STRUCTURES
from .design import Design, DesignBounds, design_controller, plant_variants
from .figures import LoopFigures
from .measure import measure_moved

__all__ = ["LoopRow", "Measurement", "identify", "loop_table", "retuned_drives", "table_lines"]

BAND_HZ = (200.0, 200e3)
TUNING_BAND_HZ = (1e3, 120e3)
LOOP_FIT_ORDERS = (24, 28, 32, 36, 40)


@dataclass(frozen=True)
class Measurement:
    """The identification the designs start from."""

    response: FrequencyResponse
    fit: ModalFit  # over the whole measured band, for the loop
    tuning_fit: ModalFit  # over the tuning band, for the section gains
    band_hz: tuple[float, float]


def identify(bench: Bench, *, rms_v: float = 5.0, periods: int = 16) -> Measurement:
    """Measure the per-section responses of ``bench`` (from rest) and fit them."""
    excitation = multisine(
        bench.n_inputs,
        sample_rate_hz=bench.sample_rate_hz,
        frequency_min_hz=BAND_HZ[0],
        frequency_max_hz=BAND_HZ[1],
        resolution_hz=100.0,
        rms_v=rms_v,
        periods=periods,
        transient_periods=2,
    )
    bench.reset()
    run = bench.run(excitation.sample_major(0, excitation.total_samples))
    response = per_line(excitation, run.measured_m[:, 0], inputs=bench.input_names)
    band = (float(response.frequency_hz.min()), float(response.frequency_hz.max()))
    fit = modal_fit(response, 2, orders=LOOP_FIT_ORDERS)
    tuning = modal_fit(response, 2, band_hz=TUNING_BAND_HZ)
    bench.reset()
    return Measurement(response, fit, tuning, band)


def retuned_drives(measurement: Measurement, margin_db: float = 1.0) -> dict[str, Array]:
    """Uniform drive and the two retunes of mode 2 from the measurement (largest gain 1):
    the paper's objective, and the stroke objective at the retune's depths (40, 30, then
    20 dB) and ``margin_db``; a retune that no gains meet is left out."""
    paper = gains_from_measurement(measurement.response, (2,), positive=True).section_gains
    n = paper.size
    drives = {
        "uniform": np.ones(n),
        "modal (paper)": np.asarray(paper) / float(np.max(paper)),
    }
    for depth in SUPPRESSION_DEPTHS_DB:
        try:
            stroke = stroke_gains(
                measurement.tuning_fit,
                (2,),
                TUNING_BAND_HZ[0],
                margin_db=margin_db,
                depth_db=depth,
            ).gains
        except TuningError:
            continue
        drives["modal (stroke)"] = np.asarray(stroke) / float(np.max(stroke))
        break
    return drives


@dataclass(frozen=True)
class LoopRow:
    """One drive with one controller structure."""

    drive: str
    structure: str
    design: Design | None
    refused: str
    measured: LoopFigures | None
    shifted: tuple[LoopFigures, ...]  # measured with the modes moved (measure_moved)
    offline_hz: float
    rejection_hz: float = math.nan  # measured: topography -> error stays below -3 dB up to

    def worst_shifted(self) -> tuple[float, float, float]:
        """Smallest GM, PM, MM measured with the modes moved."""
        figures = [f for f in (self.measured, *self.shifted) if f is not None]
        return (
            min(f.gain_margin_db for f in figures),
            min(f.phase_margin_deg for f in figures),
            min(f.modulus_margin for f in figures),
        )


def loop_table(
    bench: Bench,
    measurement: Measurement,
    drives: Mapping[str, Array],
    *,
    structures: Sequence[str] = ("I", "I+notch", "IRC", "PPF"),
    bounds: DesignBounds | None = None,
    nominal_model: ModalModel | None = None,
) -> list[LoopRow]:
    """Design, close and measure every drive with every structure: on the bench, and on the
    four benches of :func:`.measure.measure_moved` (every mode, and the binding mode, moved
    by the design's shift)."""
    bounds = bounds or DesignBounds()
    for s in structures:
        if s not in STRUCTURES:
            message = f"structure {s!r} is not one of {', '.join(STRUCTURES)}"
            raise TuningError(message)
    mode2 = (
        measurement.fit.modes[1].natural_frequency_hz
        if len(measurement.fit.modes) > 1
        else math.nan
    )
    rows: list[LoopRow] = []
    for name, gains in drives.items():
        g = np.asarray(gains, dtype=float)
        variants = plant_variants(measurement.fit, g, measurement.band_hz, bounds.shift)
        offline = math.nan
        if nominal_model is not None:
            try:
                offline = integral_bandwidth(nominal_model, g)[1]
            except TuningError:
                offline = math.nan
        for structure in structures:
            try:
                design = design_controller(
                    measurement.fit,
                    g,
                    measurement.band_hz,
                    structure,
                    bounds=bounds,
                    sample_rate_hz=bench.sample_rate_hz,
                    variants=variants,
                )
            except TuningError as error:
                rows.append(LoopRow(name, structure, None, str(error), None, (), offline))
                continue
            measured = measure_moved(
                bench,
                g,
                design.controller,
                design.constraint.mode_hz,
                shift=bounds.shift,
                mode2_hz=mode2,
            )
            sweep = measured.nominal
            others = tuple(m.figures for _, m in measured.moved)
            rows.append(
                LoopRow(
                    name, structure, design, "", sweep.figures, others, offline, sweep.rejection_hz
                )
            )
    bench.reset()
    return rows


def _khz(value: float) -> str:
    return f"{value / 1e3:.2f}" if math.isfinite(value) else "-"


def _db(value: float) -> str:
    return "inf" if math.isinf(value) else f"{value:.1f}"


def table_lines(rows: Sequence[LoopRow]) -> list[str]:
    """The table as Markdown."""
    out = [
        "| drive | controller | crossover kHz (design / measured) | -3 dB kHz | -6 dB kHz | "
        "rejection kHz | peaking dB | GM dB | PM deg | MM | "
        "worst with modes moved 1 % (GM / PM / MM) | "
        "loop gain at mode 2 dB | bound by | offline -3 dB kHz |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        offline = _khz(row.offline_hz)
        if row.design is None or row.measured is None:
            out.append(
                f"| {row.drive} | {row.structure} | refused: {row.refused} | | | | | | | | | | | "
                f"{offline} |"
            )
            continue
        d, m = row.design.nominal, row.measured
        gm, pm, mm = row.worst_shifted()
        out.append(
            f"| {row.drive} | {row.structure} | {_khz(d.crossover_hz)} / {_khz(m.crossover_hz)}"
            f" | {_khz(m.minus3_hz)} | {_khz(m.minus6_hz)} | {_khz(row.rejection_hz)} | "
            f"{m.peaking_db:.1f} | "
            f"{_db(m.gain_margin_db)} | {m.phase_margin_deg:.0f} | {m.modulus_margin:.2f} | "
            f"{_db(gm)} / {pm:.0f} / {mm:.2f} | {m.mode2_loop_gain_db:.1f} | "
            f"{row.design.binding} | {offline} |"
        )
    return out

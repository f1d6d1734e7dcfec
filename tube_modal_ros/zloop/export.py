"""A designed z controller as coefficients for a real-time target (an FPGA's IIR blocks).

The controller of :mod:`.controller` is two linear paths into the command,

    u = E(z) e + Y(z) y,   e = r - y,

each written as a gain times a cascade of second-order sections at the loop's sample rate
(``b0 b1 b2 a0 a1 a2`` with ``a0 = 1``, the form of ``scipy.signal.sosfilt``): the error path
``E`` is the integrator (and proportional term), the tracking filter of a damping loop and
the notches; the measurement path ``Y`` the damping filter and the notches (absent without a
damping loop). Each section's numerator is normalised to a largest coefficient of 1, its
scale moved into the path's gain.

With ``bits`` the sections are quantised as fixed-point IIR blocks take them: in each section
every coefficient is a signed ``bits``-bit integer over ``2^fraction_bits``, the fraction bits
the most that hold the section's largest coefficient (``a0 = 2^fraction_bits``); the path's
gain a signed ``bits``-bit mantissa times a power of two. The quantised controller's margins
are computed again on the plants the design was certified on, and the export is refused,
naming the margin, where they no longer hold (a deep notch, whose zeros sit a few 1e-5 inside
the unit circle, is where too few bits show first).

The file is YAML: format, sample rate, structure, units, delay, the two paths, the
quantisation and the margins reached (those of the coefficients written).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike

from ..arrays import Array, Complex
from ..errors import TuningError
from .controller import Controller
from .design import Design, DesignBounds, PlantVariants, evaluate
from .figures import LoopFigures

__all__ = ["ExportedController", "export_controller", "read_export", "write_export"]

FORMAT = "tube_modal_ros/z_controller/1"
MIN_BITS, MAX_BITS = 8, 64


@dataclass(frozen=True)
class SectionPath:
    """One path: ``gain`` times the cascade ``sections`` (rows ``b0 b1 b2 a0 a1 a2``)."""

    gain: float
    sections: Array
    fraction_bits: tuple[int, ...] = ()  # per section, when quantised
    gain_mantissa: int = 0
    gain_exponent: int = 0

    def response(self, frequency_hz: Array, sample_rate_hz: float) -> Complex:
        if self.sections.size == 0:
            return np.zeros(frequency_hz.shape, dtype=complex)
        z1 = np.exp(-2j * math.pi * frequency_hz / sample_rate_hz)
        h = np.full(frequency_hz.shape, self.gain, dtype=complex)
        for b0, b1, b2, a0, a1, a2 in self.sections:
            h *= (b0 + b1 * z1 + b2 * z1 * z1) / (a0 + a1 * z1 + a2 * z1 * z1)
        return h


@dataclass(frozen=True)
class ExportedController:
    """The coefficients written, with what they reach on the certified plants."""

    controller: Controller
    error_path: SectionPath
    measurement_path: SectionPath
    bits: int  # 0: float64 coefficients
    nominal: LoopFigures
    worst: LoopFigures
    worst_variant: str

    # the interface :func:`.design.evaluate` reads
    @property
    def delay_samples(self) -> int:
        return self.controller.delay_samples

    @property
    def sample_rate_hz(self) -> float:
        return self.controller.sample_rate_hz

    def paths(self, frequency_hz: ArrayLike) -> tuple[Complex, Complex]:
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        fs = self.sample_rate_hz
        return self.error_path.response(f, fs), self.measurement_path.response(f, fs)

    def as_dict(self) -> dict[str, Any]:
        def path(p: SectionPath) -> dict[str, Any]:
            out: dict[str, Any] = {
                "gain": float(p.gain),
                "sections": [[float(c) for c in row] for row in p.sections],
            }
            if self.bits:
                out["fixed_point"] = {
                    "gain_mantissa": int(p.gain_mantissa),
                    "gain_exponent": int(p.gain_exponent),
                    "fraction_bits": [int(b) for b in p.fraction_bits],
                    "coefficients": [
                        [round(float(c) * 2**fb) for c in row]
                        for row, fb in zip(p.sections, p.fraction_bits, strict=True)
                    ],
                }
            return out

        def figures(f: LoopFigures) -> dict[str, float]:
            return {
                "crossover_hz": float(f.crossover_hz),
                "gain_margin_db": float(f.gain_margin_db),
                "phase_margin_deg": float(f.phase_margin_deg),
                "modulus_margin": float(f.modulus_margin),
            }

        c = self.controller
        return {
            "format": FORMAT,
            "sample_rate_hz": float(c.sample_rate_hz),
            "structure": c.structure,
            "controller": c.describe(),
            "delay_samples": int(c.delay_samples),
            "units": {"error": "m", "measurement": "m", "command": "V"},
            "command": "u = error_path(e) + measurement_path(y), e = r - y",
            "section_form": "b0 b1 b2 a0 a1 a2, a0 = 1 (scipy.signal sos)",
            "paths": {"error": path(self.error_path), "measurement": path(self.measurement_path)},
            "quantisation": (
                {
                    "bits": self.bits,
                    "coefficient": "signed integer / 2^fraction_bits, per section",
                    "gain": "signed gain_mantissa x 2^gain_exponent",
                }
                if self.bits
                else None
            ),
            "margins": {
                "nominal": figures(self.nominal),
                "worst": figures(self.worst),
                "worst_variant": self.worst_variant,
                "on": "the measured plant with the section gains in force, and its variants "
                "with the modes moved",
            },
        }


def _sections(sos5: Array) -> Array:
    """(n, 5) biquads ``b0 b1 b2 a1 a2`` -> (n, 6) ``b0 b1 b2 1 a1 a2``."""
    return np.column_stack([sos5[:, :3], np.ones(sos5.shape[0]), sos5[:, 3:]])


def _normalised(gain: float, sections: Array) -> tuple[float, Array]:
    out = sections.copy()
    for row in out:
        scale = float(np.abs(row[:3]).max())
        if scale > 0:
            row[:3] /= scale
            gain *= scale
    return gain, out


def _float_paths(controller: Controller) -> tuple[SectionPath, SectionPath]:
    c = controller
    kp = c.sign * c.kp
    integrator = np.array([[c.ki_t + kp, -kp, 0.0, 1.0, -1.0, 0.0]])
    notches = _sections(c.series_sos()) if c.notches else np.zeros((0, 6))
    error = [integrator]
    if c.damped:
        error.append(_sections(c.track_sos()))
    error.append(notches)
    e_gain, e_sections = _normalised(1.0, np.vstack(error))
    if c.damped:
        y_gain, y_sections = _normalised(1.0, np.vstack([_sections(c.inner_sos()), notches]))
    else:
        y_gain, y_sections = 0.0, np.zeros((0, 6))
    return SectionPath(e_gain, e_sections), SectionPath(y_gain, y_sections)


def _quantised(path: SectionPath, bits: int) -> SectionPath:
    if path.sections.size == 0:
        return path
    rows = []
    fractions = []
    for row in path.sections:
        largest = float(np.abs(row).max())
        fraction = bits - 2 - max(0, math.ceil(math.log2(largest)))
        scale = 2.0**fraction
        q = np.round(row * scale)
        if np.abs(q).max() >= 2 ** (bits - 1):
            fraction -= 1
            scale = 2.0**fraction
            q = np.round(row * scale)
        rows.append(q / scale)
        fractions.append(fraction)
    exponent = math.frexp(abs(path.gain))[1] - (bits - 1) if path.gain else 0
    mantissa = round(path.gain / 2.0**exponent)
    if abs(mantissa) >= 2 ** (bits - 1):
        exponent += 1
        mantissa = round(path.gain / 2.0**exponent)
    return SectionPath(
        mantissa * 2.0**exponent, np.array(rows), tuple(fractions), mantissa, exponent
    )


def export_controller(
    design: Design, variants: PlantVariants, *, bits: int = 0, bounds: DesignBounds | None = None
) -> ExportedController:
    """The designed controller as coefficients (float64, or quantised to ``bits``), with its
    margins recomputed on ``variants`` (the plants the design was certified on); refused
    (:class:`TuningError`, naming the margin) where they no longer meet ``bounds`` (the
    design's by default)."""
    if bits and not (isinstance(bits, int) and MIN_BITS <= bits <= MAX_BITS):
        message = f"bits must be 0 (float) or an integer in [{MIN_BITS}, {MAX_BITS}], got {bits!r}"
        raise TuningError(message)
    bounds = bounds or design.bounds
    error, measurement = _float_paths(design.controller)
    if bits:
        error, measurement = _quantised(error, bits), _quantised(measurement, bits)
    for name, path, first in (("error", error, 1), ("measurement", measurement, 0)):
        for k, row in enumerate(path.sections[first:], start=first):
            radius = float(np.abs(np.roots(row[3:])).max(initial=0.0)) if row[4:].any() else 0.0
            if radius >= 1:
                what = f"{bits}-bit" if bits else "float"
                message = (
                    f"export refused: section {k + 1} of the {name} path has a pole at "
                    f"|z| = {radius:.6f} with {what} coefficients (must be < 1)"
                )
                raise TuningError(message)
    draft = ExportedController(
        design.controller, error, measurement, bits, design.nominal, design.worst, ""
    )
    nominal, worst, label = evaluate(draft, variants, bounds)  # type: ignore[arg-type]
    short = worst.short_of(bounds.gain_margin_db, bounds.phase_margin_deg, bounds.modulus_margin)
    if short or not math.isfinite(nominal.crossover_hz):
        what = f"{bits}-bit" if bits else "float"
        message = (
            f"export refused: the {what} coefficients of {design.controller.structure} no "
            f"longer meet the margins: {short or 'no crossover'} ({label})"
        )
        raise TuningError(message)
    return ExportedController(design.controller, error, measurement, bits, nominal, worst, label)


def write_export(exported: ExportedController, path: str | Path) -> Path:
    """Write the YAML file; the path written."""
    out = Path(path)
    out.write_text(dump_export(exported), encoding="utf-8")
    return out


def dump_export(exported: ExportedController) -> str:
    """The YAML text of the export."""
    return yaml.safe_dump(exported.as_dict(), sort_keys=False, width=100)


def read_export(path: str | Path) -> dict[str, Any]:
    """The YAML file read back (checked to be this format)."""
    data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        message = f"{path}: not a z-controller export ({FORMAT})"
        raise TuningError(message)
    return data

"""Load balancing (paper section 3): a heavier load moves mode 2 onto the anti-resonance.

The first anti-resonance of uniform drive sits near c / 2L whatever the load; the second
mode falls towards it as the load grows, and the pair cancels once they are closer than the
modal damping allows them to be told apart. A sweep reports, per load, the natural
frequencies, the distance of mode 2 from the first anti-resonance and the mode-2 peak above
the static gain; the optimum is the load with the lowest mode-2 peak in the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike

from ..arrays import Array
from ..errors import TuningError
from ..physics.materials import ELASTIC_MATERIALS, ElasticMaterial
from ..physics.modal import ModalModel
from ..physics.models import modal_model
from ..physics.scanner import Load, Scanner

__all__ = ["LoadPoint", "LoadSweep", "mode2_peak_db", "sweep_disk_thickness", "sweep_load_mass"]


@dataclass(frozen=True)
class LoadPoint:
    """One load of a sweep."""

    thickness_m: float
    mass_kg: float
    natural_frequency_hz: Array
    anti_resonance_hz: float
    mode2_distance_hz: float
    mode2_peak_db: float


@dataclass(frozen=True)
class LoadSweep:
    """A load sweep and its optimum (lowest mode-2 peak in the range)."""

    points: tuple[LoadPoint, ...]
    optimum: LoadPoint
    damping_ratio: float

    @property
    def thickness_m(self) -> Array:
        """Disk thickness of each point (NaN for a mass sweep)."""
        return np.asarray([p.thickness_m for p in self.points])

    @property
    def mass_kg(self) -> Array:
        """Load mass of each point."""
        return np.asarray([p.mass_kg for p in self.points])

    @property
    def mode2_peak_db(self) -> Array:
        """Mode-2 peak above static of each point."""
        return np.asarray([p.mode2_peak_db for p in self.points])


def mode2_peak_db(model: ModalModel, points: int = 2001) -> float:
    """Peak of the uniform-drive response within +-20 % of mode 2, over the static gain, dB."""
    if model.n_modes < 2:
        message = "the model needs at least two modes"
        raise TuningError(message)
    f2 = model.natural_frequency_hz[1]
    f = np.linspace(0.8 * f2, 1.2 * f2, points)
    h = model.with_gains(np.ones(model.n_inputs)).frequency_response(f)[0, 0]
    return 20 * math.log10(float(np.abs(h).max()) / abs(float(model.static_gain().sum())))


def _point(
    scanner: Scanner, load: Load, damping: float | None, n_modes: int, thickness: float
) -> LoadPoint:
    model = modal_model(scanner.with_load(load), n_modes=n_modes)
    if damping is not None:
        model = model.with_damping(damping)
    anti = model.anti_resonances_hz()
    f1, f2 = model.natural_frequency_hz[:2]
    first = anti[(anti > f1)][0] if np.any(anti > f1) else math.nan
    return LoadPoint(
        thickness,
        load.mass_kg,
        model.natural_frequency_hz[:5].copy(),
        first,
        f2 - first,
        mode2_peak_db(model),
    )


def _sweep(points: list[LoadPoint], refine, damping: float) -> LoadSweep:  # type: ignore[no-untyped-def]
    peaks = [p.mode2_peak_db for p in points]
    k = int(np.argmin(peaks))
    optimum = points[k]
    if refine is not None and 0 < k < len(points) - 1:
        best = refine(points[k - 1], points[k + 1])
        if best.mode2_peak_db < optimum.mode2_peak_db:
            optimum = best
    return LoadSweep(tuple(points), optimum, damping)


def sweep_disk_thickness(
    scanner: Scanner,
    thicknesses_m: ArrayLike,
    *,
    material: ElasticMaterial | None = None,
    radius_m: float | None = None,
    damping_ratio: float | None = None,
    n_modes: int = 20,
) -> LoadSweep:
    """Sweep the thickness of a (rigid) disk on the tip."""
    steel = material or (
        scanner.load.material if scanner.load.material is not None else ELASTIC_MATERIALS["steel"]
    )
    radius = radius_m or (scanner.load.radius_m if scanner.load.kind == "disk" else 6e-3)
    thicknesses = np.atleast_1d(np.asarray(thicknesses_m, dtype=float))
    if thicknesses.size < 2:
        message = "a sweep needs at least two thicknesses"
        raise TuningError(message)

    def at(t: float) -> LoadPoint:
        return _point(scanner, Load.disk(steel, radius, t), damping_ratio, n_modes, t)

    points = [at(float(t)) for t in thicknesses]

    def refine(low: LoadPoint, high: LoadPoint) -> LoadPoint:
        found = scipy.optimize.minimize_scalar(
            lambda t: at(t).mode2_peak_db,
            bounds=(low.thickness_m, high.thickness_m),
            method="bounded",
            options={"xatol": 1e-6},
        )
        return at(float(found.x))

    zeta = damping_ratio if damping_ratio is not None else scanner.damping.ratios(1)[0]
    return _sweep(points, refine, zeta)


def sweep_load_mass(
    scanner: Scanner,
    masses_kg: ArrayLike,
    *,
    damping_ratio: float | None = None,
    n_modes: int = 20,
) -> LoadSweep:
    """Sweep a rigid tip mass."""
    points = [
        _point(scanner, Load.rigid_mass(float(m)), damping_ratio, n_modes, math.nan)
        for m in np.atleast_1d(np.asarray(masses_kg, dtype=float))
    ]
    zeta = damping_ratio if damping_ratio is not None else scanner.damping.ratios(1)[0]
    return _sweep(points, None, zeta)

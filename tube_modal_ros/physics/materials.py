"""Material data: piezoceramics (c^E, e, eps^S, rho, Q) and elastic solids for loads and bases.

PIC151 is Table 1 of the paper, with the exponent signs of the permittivities restored
(eps11^S = 9.8281e-9 F/m, eps33^S = 7.5261e-9 F/m, eps33^T = 1.8673e-8 F/m). The
amplifiers hold the electrodes at fixed voltage, so the mechanics see constant field (c^E).

For a thin radially poled wall (3 = r) in plane stress (sigma_rr = 0) the 3-D constants
condense to (paper section 2.1 footnote, corrected):

    Q11 = c11 - c13^2 / c33,   Q12 = c12 - c13^2 / c33,
    nu = Q12 / Q11,            E = Q11 (1 - nu^2)  (= 1 / s11^E),
    e31* = e31 - c13 e33 / c33.

The footnote's formula with e31^2 / e33 is dimensionally wrong and is not used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from ..errors import ConfigError

__all__ = [
    "ELASTIC_MATERIALS",
    "PIEZO_MATERIALS",
    "ElasticMaterial",
    "PiezoMaterial",
    "elastic_material",
    "piezo_material",
]


def _positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            message = f"{owner}: {name} must be a positive finite number, got {value!r}"
            raise ConfigError(message)


@dataclass(frozen=True)
class PiezoMaterial:
    """A transversely isotropic piezoceramic, poled along axis 3 (SI units).

    Attributes
    ----------
    c11_e_pa ... c66_e_pa
        Short-circuit stiffness c^E, in Pa.
    e31_c_m2, e33_c_m2, e15_c_m2
        Piezoelectric stress constants, in C/m^2.
    eps11_s_f_m, eps33_s_f_m, eps33_t_f_m
        Permittivities at constant strain (S) and stress (T), in F/m.
    density_kg_m3
        Mass density.
    mechanical_q
        Mechanical quality factor; the default modal damping ratio is 1 / (2 Q).
    """

    name: str
    c11_e_pa: float
    c12_e_pa: float
    c13_e_pa: float
    c33_e_pa: float
    c44_e_pa: float
    c66_e_pa: float
    e31_c_m2: float
    e33_c_m2: float
    e15_c_m2: float
    eps11_s_f_m: float
    eps33_s_f_m: float
    eps33_t_f_m: float
    density_kg_m3: float
    mechanical_q: float

    def __post_init__(self) -> None:
        _positive(
            f"piezo material {self.name!r}",
            c11_e_pa=self.c11_e_pa,
            c33_e_pa=self.c33_e_pa,
            c44_e_pa=self.c44_e_pa,
            c66_e_pa=self.c66_e_pa,
            density_kg_m3=self.density_kg_m3,
            mechanical_q=self.mechanical_q,
            eps11_s_f_m=self.eps11_s_f_m,
            eps33_s_f_m=self.eps33_s_f_m,
        )
        if not self.c11_e_pa > abs(self.c12_e_pa):
            message = f"piezo material {self.name!r}: c11_e_pa must exceed |c12_e_pa|"
            raise ConfigError(message)

    @property
    def q11_pa(self) -> float:
        """Plane-stress stiffness Q11 = c11 - c13^2 / c33, in Pa."""
        return self.c11_e_pa - self.c13_e_pa**2 / self.c33_e_pa

    @property
    def q12_pa(self) -> float:
        """Plane-stress stiffness Q12 = c12 - c13^2 / c33, in Pa."""
        return self.c12_e_pa - self.c13_e_pa**2 / self.c33_e_pa

    @property
    def poisson_ratio(self) -> float:
        """In-plane Poisson ratio of the thin wall, nu = Q12 / Q11."""
        return self.q12_pa / self.q11_pa

    @property
    def youngs_modulus_pa(self) -> float:
        """In-plane Young's modulus of the thin wall, E = Q11 (1 - nu^2), in Pa."""
        return self.q11_pa * (1.0 - self.poisson_ratio**2)

    @property
    def e31_effective_c_m2(self) -> float:
        """Plane-stress piezoelectric constant e31* = e31 - c13 e33 / c33, in C/m^2."""
        return self.e31_c_m2 - self.c13_e_pa * self.e33_c_m2 / self.c33_e_pa

    @property
    def d31_effective_m_v(self) -> float:
        """Free in-plane strain per field of the thin wall, e31* / (Q11 + Q12), in m/V."""
        return self.e31_effective_c_m2 / (self.q11_pa + self.q12_pa)

    @property
    def damping_ratio(self) -> float:
        """Default modal damping ratio, 1 / (2 Q)."""
        return 1.0 / (2.0 * self.mechanical_q)


@dataclass(frozen=True)
class ElasticMaterial:
    """An isotropic elastic solid (loads, bases).

    Attributes
    ----------
    youngs_modulus_pa, poisson_ratio, density_kg_m3
        Elastic constants and density, SI.
    """

    name: str
    youngs_modulus_pa: float
    poisson_ratio: float
    density_kg_m3: float

    def __post_init__(self) -> None:
        _positive(
            f"material {self.name!r}",
            youngs_modulus_pa=self.youngs_modulus_pa,
            density_kg_m3=self.density_kg_m3,
        )
        if not -1.0 < self.poisson_ratio < 0.5:
            message = (
                f"material {self.name!r}: poisson_ratio {self.poisson_ratio!r} is outside "
                "the allowed range (-1, 0.5)"
            )
            raise ConfigError(message)


PIC151 = PiezoMaterial(
    name="PIC151",
    c11_e_pa=1.076e11,
    c12_e_pa=6.312e10,
    c13_e_pa=6.385e10,
    c33_e_pa=1.004e11,
    c44_e_pa=1.962e10,
    c66_e_pa=2.224e10,
    e31_c_m2=-9.60,
    e33_c_m2=15.10,
    e15_c_m2=12.00,
    eps11_s_f_m=9.8281e-9,
    eps33_s_f_m=7.5261e-9,
    eps33_t_f_m=1.8673e-8,
    density_kg_m3=7760.0,
    mechanical_q=88.0,
)

PIEZO_MATERIALS: Mapping[str, PiezoMaterial] = {"PIC151": PIC151}

ELASTIC_MATERIALS: Mapping[str, ElasticMaterial] = {
    "steel": ElasticMaterial("steel", 200e9, 0.29, 7800.0),
    "aluminium": ElasticMaterial("aluminium", 70e9, 0.33, 2700.0),
    "brass": ElasticMaterial("brass", 100e9, 0.34, 8500.0),
    "invar": ElasticMaterial("invar", 141e9, 0.26, 8050.0),
}


def _custom(cls: type, key: str, value: Mapping[str, Any]) -> Any:
    if not isinstance(value, Mapping):
        message = f"{key} must be a preset name or a mapping of material fields, got {value!r}"
        raise ConfigError(message)
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(value) - set(names))
    missing = sorted(set(names) - set(value) - {"name"})
    if unknown or missing:
        message = (
            f"{key}: custom material needs exactly the keys {names}; "
            f"unknown {unknown}, missing {missing}"
        )
        raise ConfigError(message)
    try:
        return cls(
            **{"name": "custom", **{k: (v if k == "name" else float(v)) for k, v in value.items()}}
        )
    except (TypeError, ValueError) as exc:
        message = f"{key}: {exc}"
        raise ConfigError(message) from exc


def piezo_material(value: str | Mapping[str, Any], key: str = "material") -> PiezoMaterial:
    """A piezo material by preset name (``PIC151``) or from a mapping of its fields."""
    if isinstance(value, str):
        if value not in PIEZO_MATERIALS:
            message = f"{key}: unknown piezo material {value!r}; known: {sorted(PIEZO_MATERIALS)}"
            raise ConfigError(message)
        return PIEZO_MATERIALS[value]
    return _custom(PiezoMaterial, key, value)


def elastic_material(value: str | Mapping[str, Any], key: str = "material") -> ElasticMaterial:
    """An elastic material by preset name (``steel``, ``aluminium``, ...) or from a mapping."""
    if isinstance(value, str):
        if value not in ELASTIC_MATERIALS:
            message = f"{key}: unknown material {value!r}; known: {sorted(ELASTIC_MATERIALS)}"
            raise ConfigError(message)
        return ELASTIC_MATERIALS[value]
    return _custom(ElasticMaterial, key, value)

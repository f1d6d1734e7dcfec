"""PIC151 data and its plane-stress reduction against docs/physics.md and 3-D compliance."""

from __future__ import annotations

import numpy as np
import pytest

from tube_modal_ros.errors import ConfigError
from tube_modal_ros.physics.materials import (
    ELASTIC_MATERIALS,
    PIC151,
    elastic_material,
    piezo_material,
)


def test_plane_stress_constants_match_the_corrected_values() -> None:
    assert PIC151.q11_pa == pytest.approx(66.99e9, rel=1e-3)
    assert PIC151.q12_pa == pytest.approx(22.51e9, rel=1e-3)
    assert PIC151.poisson_ratio == pytest.approx(0.336, abs=5e-4)
    assert PIC151.youngs_modulus_pa == pytest.approx(59.43e9, rel=1e-3)
    assert PIC151.e31_effective_c_m2 == pytest.approx(-19.2, abs=0.01)


def test_youngs_modulus_equals_inverse_compliance_s11() -> None:
    m = PIC151
    stiffness = np.array(
        [
            [m.c11_e_pa, m.c12_e_pa, m.c13_e_pa],
            [m.c12_e_pa, m.c11_e_pa, m.c13_e_pa],
            [m.c13_e_pa, m.c13_e_pa, m.c33_e_pa],
        ]
    )
    compliance = np.linalg.inv(stiffness)
    assert m.youngs_modulus_pa == pytest.approx(1 / compliance[0, 0], rel=1e-12)
    assert m.poisson_ratio == pytest.approx(-compliance[0, 1] / compliance[0, 0], rel=1e-12)


def test_free_strain_gives_the_expected_stroke_of_the_whole_tube() -> None:
    # d31 L / h for the 30 mm tube with a 0.5 mm wall: 12-13 nm/V.
    stroke = abs(PIC151.d31_effective_m_v) * 30e-3 / 0.5e-3
    assert 12e-9 < stroke < 13e-9


def test_permittivities_have_their_signs_restored() -> None:
    assert PIC151.eps11_s_f_m == pytest.approx(9.8281e-9)
    assert PIC151.eps33_s_f_m == pytest.approx(7.5261e-9)
    assert PIC151.eps33_t_f_m == pytest.approx(1.8673e-8)
    assert PIC151.damping_ratio == pytest.approx(1 / 176)


def test_presets_and_custom_materials() -> None:
    assert {"steel", "aluminium", "brass"} <= set(ELASTIC_MATERIALS)
    assert elastic_material("steel").youngs_modulus_pa == 200e9
    custom = elastic_material(
        {"youngs_modulus_pa": 1e9, "poisson_ratio": 0.3, "density_kg_m3": 1000}, "load.material"
    )
    assert custom.density_kg_m3 == 1000.0
    with pytest.raises(ConfigError, match="load.material: unknown material 'unobtainium'"):
        elastic_material("unobtainium", "load.material")
    with pytest.raises(ConfigError, match="missing"):
        elastic_material({"youngs_modulus_pa": 1e9}, "load.material")
    with pytest.raises(ConfigError, match="unknown piezo material"):
        piezo_material("PZT-9000")
    with pytest.raises(ConfigError, match="poisson_ratio 0.7 is outside"):
        elastic_material({"youngs_modulus_pa": 1e9, "poisson_ratio": 0.7, "density_kg_m3": 1})

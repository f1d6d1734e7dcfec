"""Scanner description: the embedded PT130 and every configuration error, by key name."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from tube_modal_ros.errors import ConfigError
from tube_modal_ros.physics.scanner import Load, Scanner, ThinShellWarning

BASE = {
    "scanner.tube.length_mm": 30.0,
    "scanner.tube.inner_diameter_mm": 9.0,
    "scanner.tube.outer_diameter_mm": 10.0,
}


def build(**changes: object) -> Scanner:
    values = {**BASE, **{k.replace("__", "."): v for k, v in changes.items()}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ThinShellWarning)
        return Scanner.from_parameters(
            {f"scanner.{k}" if not k.startswith("scanner.") else k: v for k, v in values.items()}
        )


def test_pt130_is_the_papers_tube() -> None:
    s = Scanner.pt130()
    assert s.tube.length_m == pytest.approx(30e-3)
    assert s.tube.mean_radius_m == pytest.approx(4.75e-3)
    assert s.n_sections == 5
    assert [sec.length_m for sec in s.sections] == pytest.approx([5.6e-3] * 5)
    assert s.sections[0].start_m == 0.0 and s.sections[-1].end_m == pytest.approx(30e-3)
    # Steel disk, r = 6 mm, t = 0.76 mm: rho pi r^2 t.
    assert s.load.mass_kg == pytest.approx(7800 * 3.14159265 * 36e-6 * 0.76e-3, rel=1e-6)
    assert s.groups == ((0,), (1,), (2,), (3,), (4,))


def test_thin_shell_warning_but_no_error_for_the_pt130(tmp_path: Path) -> None:
    from tube_modal_ros.config import default_config

    with pytest.warns(ThinShellWarning, match=r"0\.105 > 0\.1"):
        Scanner.from_file(default_config("pt130"))


def test_explicit_ranges_and_groups() -> None:
    s = build(
        **{"sections.z_ranges_mm": [0.0, 10.0, 12.0, 30.0], "sections.channel_of_section": [1, 1]}
    )
    assert [sec.length_m for sec in s.sections] == pytest.approx([10e-3, 18e-3])
    assert s.n_channels == 1 and s.groups == ((0, 1),)
    two = build(**{"sections.channel_of_section": [1, 1, 1, 2, 2]})
    assert two.groups == ((0, 1, 2), (3, 4)) and two.channel_names == ("channel_1", "channel_2")


def test_rigid_mass_and_no_load() -> None:
    assert build(**{"load.kind": "mass", "load.mass_g": 0.64}).load.mass_kg == pytest.approx(
        0.64e-3
    )
    assert build(**{"load.kind": "none"}).load.mass_kg == 0.0
    assert Load.rigid_mass(1e-3).kind == "mass"


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"tube.outer_diameter_mm": 9.0}, "scanner.tube.outer_diameter_mm"),
        ({"tube.outer_diameter_mm": 8.0}, "scanner.tube.outer_diameter_mm"),
        ({"tube.length_mm": 0.0}, "scanner.tube.length_mm"),
        ({"tube.length_mm": -3.0}, "scanner.tube.length_mm"),
        ({"tube.inner_diameter_mm": 0.0}, "scanner.tube.inner_diameter_mm"),
        ({"sections.z_ranges_mm": [0.0, 10.0, 8.0, 20.0]}, "scanner.sections.z_ranges_mm"),
        ({"sections.z_ranges_mm": [0.0, 10.0, 20.0, 31.0]}, "scanner.sections.z_ranges_mm"),
        ({"sections.z_ranges_mm": [-1.0, 10.0]}, "scanner.sections.z_ranges_mm"),
        ({"sections.z_ranges_mm": [5.0, 5.0]}, "scanner.sections.z_ranges_mm"),
        ({"sections.z_ranges_mm": [0.0, 10.0, 20.0]}, "scanner.sections.z_ranges_mm"),
        ({"sections.count": 0}, "scanner.sections.count"),
        ({"sections.gap_mm": 8.0}, "scanner.sections.gap_mm"),
        ({"sections.channel_of_section": [1, 2, 3, 4, 6]}, "scanner.sections.channel_of_section"),
        ({"sections.channel_of_section": [0, 1, 1, 1, 1]}, "scanner.sections.channel_of_section"),
        ({"sections.channel_of_section": [1, 1, 3, 3, 3]}, "scanner.sections.channel_of_section"),
        ({"sections.channel_of_section": [1, 1]}, "scanner.sections.channel_of_section"),
        ({"damping.quality_factor": -5.0}, "scanner.damping.quality_factor"),
        ({"damping.modal_damping_ratios": [0.01, 1.5]}, "scanner.damping.modal_damping_ratios"),
        ({"load.kind": "disk", "load.disk_thickness_mm": 0.0}, "scanner.load.disk_thickness_mm"),
        ({"load.kind": "disk", "load.disk_radius_mm": -1.0}, "scanner.load.disk_radius_mm"),
        ({"load.kind": "mass", "load.mass_g": 0.0}, "scanner.load.mass_g"),
        ({"load.kind": "brick"}, "scanner.load.kind"),
        ({"load.material": "cheese"}, "scanner.load.material"),
        ({"base.length_mm": -2.0}, "scanner.base.length_mm"),
        ({"tube.length_mm": "long"}, "scanner.tube.length_mm"),
        ({"tube.lenght_mm": 30.0}, "scanner.tube.lenght_mm"),
    ],
)
def test_config_errors_name_the_key(changes: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        build(**changes)


def test_parameter_file_for_a_node(tmp_path: Path) -> None:
    path = tmp_path / "scanner.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    scanner:\n      load:\n        kind: mass\n"
        "        mass_g: 1.436\n"
        "plant_sim:\n  ros__parameters:\n    scanner:\n      load:\n        mass_g: 0.64\n"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ThinShellWarning)
        assert Scanner.from_file(path, "/plant_sim").load.mass_kg == pytest.approx(0.64e-3)
        assert Scanner.from_file(path, "/sensor").load.mass_kg == pytest.approx(1.436e-3)


def test_custom_materials_from_a_parameter_file(tmp_path: Path) -> None:
    path = tmp_path / "custom.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    scanner:\n      load:\n        kind: disk\n"
        "        material: {youngs_modulus_pa: 7.0e10, poisson_ratio: 0.33,"
        " density_kg_m3: 2700.0}\n"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ThinShellWarning)
        s = Scanner.from_file(path)
    assert s.load.material is not None and s.load.material.density_kg_m3 == 2700.0
    assert s.load.mass_kg == pytest.approx(2700 * 3.14159265 * 36e-6 * 0.76e-3, rel=1e-6)
    path.write_text(
        "/**:\n  ros__parameters:\n    scanner:\n      material:\n        c11_e_pa: 1.0e11\n"
    )
    with pytest.raises(ConfigError, match="scanner.material: custom material needs"):
        Scanner.from_file(path)

"""Description of a sectioned tube scanner: tube, electrode sections, load, damping, base.

Everything is SI inside. Configuration comes from ROS 2 parameter files (``config/*.yaml``)
under the ``scanner.`` prefix, where lengths carry their unit in the key (``_mm``, ``_g``)::

    scanner:
      material: PIC151
      tube: {length_mm: 30.0, inner_diameter_mm: 9.0, outer_diameter_mm: 10.0}
      sections: {count: 5, gap_mm: 0.5, z_ranges_mm: [], channel_of_section: []}
      load: {kind: disk, material: steel, disk_radius_mm: 6.0, disk_thickness_mm: 0.76}
      damping: {quality_factor: 88.0, modal_damping_ratios: []}
      base: {length_mm: 0.0, radius_mm: 8.0, material: steel}

Sections are numbered from the base (section 1) to the load. ``z_ranges_mm`` lists
``[start_1, end_1, start_2, end_2, ...]`` and, when not empty, replaces ``count`` and
``gap_mm`` (which split the tube into equal sections separated by inactive gaps).
A material is a preset name (``PIC151``; ``steel``, ``aluminium``, ``brass``, ``invar``) or a
mapping of every field of :class:`~.materials.PiezoMaterial` or
:class:`~.materials.ElasticMaterial` (``material: {c11_e_pa: ..., ...}``).
``channel_of_section`` ties sections to amplifier channels (``[1, 1, 1, 2, 2]``: sections
1-3 on channel 1, 4-5 on channel 2); empty means one channel per section.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..config import (
    default_config,
    load_parameter_file,
    parameters_for_node,
    unknown_key_message,
)
from ..errors import ConfigError
from .materials import ElasticMaterial, PiezoMaterial, elastic_material, piezo_material

__all__ = [
    "Base",
    "Damping",
    "Load",
    "Scanner",
    "Section",
    "ThinShellWarning",
    "Tube",
]

PREFIX = "scanner."


class ThinShellWarning(UserWarning):
    """The wall is thicker than 10 % of the mean radius: the thin-shell model is strained."""


def _finite_positive(key: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        message = f"{key} must be a positive length, got {value!r}"
        raise ConfigError(message)
    return float(value)


@dataclass(frozen=True)
class Tube:
    """Piezo tube geometry, in m."""

    length_m: float
    inner_diameter_m: float
    outer_diameter_m: float

    def __post_init__(self) -> None:
        _finite_positive(PREFIX + "tube.length_mm", self.length_m)
        _finite_positive(PREFIX + "tube.inner_diameter_mm", self.inner_diameter_m)
        _finite_positive(PREFIX + "tube.outer_diameter_mm", self.outer_diameter_m)
        if self.outer_diameter_m <= self.inner_diameter_m:
            message = (
                f"{PREFIX}tube.outer_diameter_mm ({self.outer_diameter_m * 1e3:g}) must be "
                f"larger than {PREFIX}tube.inner_diameter_mm ({self.inner_diameter_m * 1e3:g})"
            )
            raise ConfigError(message)

    @property
    def inner_radius_m(self) -> float:
        """Inner radius r_i."""
        return self.inner_diameter_m / 2

    @property
    def outer_radius_m(self) -> float:
        """Outer radius r_o."""
        return self.outer_diameter_m / 2

    @property
    def thickness_m(self) -> float:
        """Wall thickness h = r_o - r_i."""
        return self.outer_radius_m - self.inner_radius_m

    @property
    def mean_radius_m(self) -> float:
        """Mid-surface radius R = (r_o + r_i) / 2."""
        return (self.outer_radius_m + self.inner_radius_m) / 2

    @property
    def wall_area_m2(self) -> float:
        """Cross-section area A = 2 pi R h (= pi (r_o^2 - r_i^2))."""
        return 2 * math.pi * self.mean_radius_m * self.thickness_m

    def mass_kg(self, density_kg_m3: float) -> float:
        """Mass of the tube for a given density."""
        return density_kg_m3 * self.wall_area_m2 * self.length_m


@dataclass(frozen=True)
class Section:
    """An electrode section between ``start_m`` and ``end_m``, measured from the base."""

    start_m: float
    end_m: float

    @property
    def length_m(self) -> float:
        """Active length of the section."""
        return self.end_m - self.start_m


@dataclass(frozen=True)
class Load:
    """What sits on the free end: nothing, a rigid mass, or a disk of a given material.

    A disk is rigid in the 1D shell model (its mass ``rho pi r^2 t`` rides on the tip) and
    flexible in the axisymmetric model.
    """

    kind: str = "none"
    mass_kg: float = 0.0
    material: ElasticMaterial | None = None
    radius_m: float = 0.0
    thickness_m: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("none", "mass", "disk"):
            message = f"{PREFIX}load.kind must be none, mass or disk, got {self.kind!r}"
            raise ConfigError(message)
        if self.kind == "mass" and not (math.isfinite(self.mass_kg) and self.mass_kg > 0):
            message = f"{PREFIX}load.mass_g must be a positive mass, got {self.mass_kg * 1e3!r}"
            raise ConfigError(message)
        if self.kind == "disk":
            _finite_positive(PREFIX + "load.disk_radius_mm", self.radius_m)
            _finite_positive(PREFIX + "load.disk_thickness_mm", self.thickness_m)
            if self.material is None:
                message = f"{PREFIX}load.material is required for a disk"
                raise ConfigError(message)
            mass = self.material.density_kg_m3 * math.pi * self.radius_m**2 * self.thickness_m
            object.__setattr__(self, "mass_kg", mass)

    @classmethod
    def rigid_mass(cls, mass_kg: float) -> Load:
        """A rigid mass on the tip."""
        return cls(kind="mass", mass_kg=mass_kg)

    @classmethod
    def disk(cls, material: ElasticMaterial, radius_m: float, thickness_m: float) -> Load:
        """A disk bonded to the tip; its mass follows from the material and size."""
        return cls(kind="disk", material=material, radius_m=radius_m, thickness_m=thickness_m)


@dataclass(frozen=True)
class Damping:
    """Modal damping: 1 / (2 Q) for every mode, unless a ratio per mode is given."""

    quality_factor: float = 88.0
    modal_damping_ratios: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        q = self.quality_factor
        if not (math.isfinite(q) and q > 0):
            message = f"{PREFIX}damping.quality_factor must be > 0, got {q!r}"
            raise ConfigError(message)
        for ratio in self.modal_damping_ratios:
            if not (math.isfinite(ratio) and 0 <= ratio < 1):
                message = (
                    f"{PREFIX}damping.modal_damping_ratios: {ratio!r} is outside the allowed "
                    "range [0, 1)"
                )
                raise ConfigError(message)

    def ratios(self, n_modes: int) -> tuple[float, ...]:
        """Damping ratio of modes 1..n_modes."""
        given = self.modal_damping_ratios
        default = 1.0 / (2.0 * self.quality_factor)
        return tuple(given[i] if i < len(given) else default for i in range(n_modes))


@dataclass(frozen=True)
class Base:
    """The mount: rigid when ``length_m`` is 0, else a solid cylinder fixed at its far end."""

    length_m: float = 0.0
    radius_m: float = 0.008
    material: ElasticMaterial | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.length_m) and self.length_m >= 0):
            message = f"{PREFIX}base.length_mm must be >= 0, got {self.length_m * 1e3!r}"
            raise ConfigError(message)
        if self.length_m > 0:
            _finite_positive(PREFIX + "base.radius_mm", self.radius_m)

    @property
    def rigid(self) -> bool:
        """True for a rigid mount."""
        return self.length_m == 0


def equal_sections(tube: Tube, count: int, gap_m: float) -> tuple[Section, ...]:
    """``count`` equal sections with inactive gaps of ``gap_m`` between them."""
    if not isinstance(count, int) or count < 1:
        message = f"{PREFIX}sections.count must be an integer >= 1, got {count!r}"
        raise ConfigError(message)
    if not (math.isfinite(gap_m) and gap_m >= 0):
        message = f"{PREFIX}sections.gap_mm must be >= 0, got {gap_m * 1e3!r}"
        raise ConfigError(message)
    length = (tube.length_m - (count - 1) * gap_m) / count
    if length <= 0:
        message = (
            f"{PREFIX}sections.gap_mm ({gap_m * 1e3:g}) leaves no active length for "
            f"{count} sections on a {tube.length_m * 1e3:g} mm tube"
        )
        raise ConfigError(message)
    return tuple(
        Section(k * (length + gap_m), k * (length + gap_m) + length) for k in range(count)
    )


@dataclass(frozen=True)
class Scanner:
    """A sectioned piezo tube scanner with its load, damping and mount.

    Attributes
    ----------
    material
        Piezoceramic of the tube.
    tube
        Geometry.
    sections
        Electrode sections from the base up; they must not overlap and must lie on the tube.
    channel_of_section
        Amplifier channel (1-based) of each section; channels 1..n each get a section.
    load, damping, base
        See the classes.
    name
        Label used in reports.
    """

    material: PiezoMaterial
    tube: Tube
    sections: tuple[Section, ...]
    channel_of_section: tuple[int, ...] = ()
    load: Load = field(default_factory=Load)
    damping: Damping = field(default_factory=Damping)
    base: Base = field(default_factory=Base)
    name: str = "scanner"

    def __post_init__(self) -> None:
        key = PREFIX + "sections.z_ranges_mm"
        if not self.sections:
            message = f"{key}: a scanner needs at least one section"
            raise ConfigError(message)
        tolerance = 1e-12
        for index, section in enumerate(self.sections, start=1):
            if section.length_m <= 0:
                message = f"{key}: section {index} has non-positive length {section.length_m!r} m"
                raise ConfigError(message)
            if section.start_m < -tolerance or section.end_m > self.tube.length_m + tolerance:
                message = (
                    f"{key}: section {index} [{section.start_m * 1e3:g}, "
                    f"{section.end_m * 1e3:g}] mm lies outside the tube "
                    f"[0, {self.tube.length_m * 1e3:g}] mm"
                )
                raise ConfigError(message)
        ordered = sorted(self.sections, key=lambda s: s.start_m)
        if list(ordered) != list(self.sections):
            message = f"{key}: sections must be listed from the base up"
            raise ConfigError(message)
        for index, (low, high) in enumerate(itertools.pairwise(ordered), start=1):
            if high.start_m < low.end_m - tolerance:
                message = f"{key}: sections {index} and {index + 1} overlap"
                raise ConfigError(message)
        channels = self.channel_of_section or tuple(range(1, len(self.sections) + 1))
        group_key = PREFIX + "sections.channel_of_section"
        if len(channels) != len(self.sections):
            message = f"{group_key} has {len(channels)} entries for {len(self.sections)} sections"
            raise ConfigError(message)
        n_channels = max(channels)
        for index, channel in enumerate(channels, start=1):
            if not isinstance(channel, int) or not 1 <= channel <= len(self.sections):
                message = (
                    f"{group_key}: channel {channel!r} of section {index} is outside the "
                    f"allowed range [1, {len(self.sections)}]"
                )
                raise ConfigError(message)
        unused = sorted(set(range(1, n_channels + 1)) - set(channels))
        if unused:
            message = f"{group_key}: channels {unused} drive no section"
            raise ConfigError(message)
        object.__setattr__(self, "channel_of_section", tuple(channels))
        ratio = self.tube.thickness_m / self.tube.mean_radius_m
        if ratio > 0.1:
            warnings.warn(
                f"wall thickness / mean radius = {ratio:.3f} > 0.1: the thin-shell "
                "assumptions of the 1D model are strained",
                ThinShellWarning,
                stacklevel=3,
            )

    # derived ----------------------------------------------------------------------------
    @property
    def n_sections(self) -> int:
        """Number of electrode sections."""
        return len(self.sections)

    @property
    def n_channels(self) -> int:
        """Number of amplifier channels (groups of sections)."""
        return max(self.channel_of_section)

    @property
    def groups(self) -> tuple[tuple[int, ...], ...]:
        """0-based section indices of each channel, channel order."""
        return tuple(
            tuple(i for i, c in enumerate(self.channel_of_section) if c == channel)
            for channel in range(1, self.n_channels + 1)
        )

    @property
    def section_names(self) -> tuple[str, ...]:
        """``section_1`` .. ``section_n``."""
        return tuple(f"section_{k}" for k in range(1, self.n_sections + 1))

    @property
    def channel_names(self) -> tuple[str, ...]:
        """Section names when every channel drives one section, else ``channel_k``."""
        if self.n_channels == self.n_sections:
            return self.section_names
        return tuple(f"channel_{k}" for k in range(1, self.n_channels + 1))

    @property
    def tube_mass_kg(self) -> float:
        """Mass of the tube."""
        return self.tube.mass_kg(self.material.density_kg_m3)

    def with_load(self, load: Load) -> Scanner:
        """The same scanner with another load."""
        return replace(self, load=load)

    def with_channels(self, channel_of_section: tuple[int, ...]) -> Scanner:
        """The same scanner with sections tied to channels differently."""
        return replace(self, channel_of_section=channel_of_section)

    # configuration ----------------------------------------------------------------------
    @classmethod
    def from_parameters(cls, values: Mapping[str, Any], name: str = "scanner") -> Scanner:
        """Build from flat parameter names (``scanner.tube.length_mm`` ...).

        Raises
        ------
        ConfigError
            A value is missing, has the wrong type, or is out of range; names the key.
        """
        merged = _merged_parameters(values)
        read = _Values(merged)
        material = piezo_material(merged[PREFIX + "material"], PREFIX + "material")
        tube = Tube(
            read.number("tube.length_mm") * 1e-3,
            read.number("tube.inner_diameter_mm") * 1e-3,
            read.number("tube.outer_diameter_mm") * 1e-3,
        )
        damping = Damping(
            read.number("damping.quality_factor") or material.mechanical_q,
            tuple(float(r) for r in read.listing("damping.modal_damping_ratios")),
        )
        base = Base(
            read.number("base.length_mm") * 1e-3,
            read.number("base.radius_mm") * 1e-3,
            elastic_material(merged[PREFIX + "base.material"], PREFIX + "base.material"),
        )
        return cls(
            material=material,
            tube=tube,
            sections=read.sections(tube),
            channel_of_section=tuple(read.listing("sections.channel_of_section", int)),
            load=read.load(),
            damping=damping,
            base=base,
            name=str(merged[PREFIX + "name"]) or name,
        )

    @classmethod
    def from_file(cls, path: str | Path, node: str = "/plant_sim") -> Scanner:
        """Build from a ROS 2 parameter file, with the parameters that apply to ``node``."""
        values = parameters_for_node(load_parameter_file(path), node)
        return cls.from_parameters(values, name=Path(path).stem)

    @classmethod
    def pt130(cls) -> Scanner:
        """The paper's PT130 tube: five 5.6 mm sections and a 0.76 mm steel disk."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ThinShellWarning)
            return cls.from_file(default_config("pt130"))


_LARGEST = 1e6  # no length in mm, mass in g or quality factor of a scanner is larger


_MATERIAL_KEYS = ("material", "load.material", "base.material")


def _merged_parameters(values: Mapping[str, Any]) -> dict[str, Any]:
    """The defaults with ``values`` over them: custom material fields gathered under their
    material key, unknown keys and strings of the wrong type refused."""
    known = set(_DEFAULTS)
    custom: dict[str, dict[str, Any]] = {key: {} for key in _MATERIAL_KEYS}
    for key, value in values.items():
        for material_key in _MATERIAL_KEYS:
            head = f"{PREFIX}{material_key}."
            if key.startswith(head):
                custom[material_key][key[len(head) :]] = value
    plain = {
        k: v
        for k, v in values.items()
        if not any(k.startswith(f"{PREFIX}{m}.") for m in _MATERIAL_KEYS)
    }
    for material_key, fields_given in custom.items():
        if fields_given:
            plain[PREFIX + material_key] = fields_given
    unknown = sorted(k for k in plain if k.startswith(PREFIX) and k not in known)
    if unknown:
        raise ConfigError(unknown_key_message(unknown[0], known, "scanner parameter"))
    merged = {**_DEFAULTS, **{k: v for k, v in plain.items() if k in known}}
    materials = {PREFIX + m for m in _MATERIAL_KEYS}
    for key, default in _DEFAULTS.items():
        given = merged[key]
        if isinstance(default, str) and key not in materials and not isinstance(given, str):
            message = f"{key} must be a string, got {given!r}"
            raise ConfigError(message)
    return merged


class _Values:
    """Typed reads of merged scanner parameters (keys without the ``scanner.`` prefix)."""

    def __init__(self, merged: Mapping[str, Any]) -> None:
        self.merged = merged

    def number(self, name: str) -> float:
        key = PREFIX + name
        value = self.merged[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            message = f"{key} must be a number, got {value!r}"
            raise ConfigError(message)
        if not math.isfinite(value) or abs(value) > _LARGEST:
            message = f"{key} = {value!r} must be finite and at most {_LARGEST:g} in size"
            raise ConfigError(message)
        return float(value)

    def listing(self, name: str, kind: type | tuple[type, ...] = (int, float)) -> list[Any]:
        key = PREFIX + name
        value = self.merged[key]
        if value is None:  # rcl gives an empty YAML list as a parameter without a value
            value = []
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            message = f"{key} must be a list, got {value!r}"
            raise ConfigError(message)
        items = list(value)
        for item in items:
            wrong = isinstance(item, bool) or not isinstance(item, kind)
            if wrong or (isinstance(item, float) and not math.isfinite(item)):
                names = "integers" if kind is int else "numbers"
                message = f"{key} must be a list of finite {names}, got {item!r} in {items}"
                raise ConfigError(message)
        return items

    def sections(self, tube: Tube) -> tuple[Section, ...]:
        ranges = self.listing("sections.z_ranges_mm")
        if ranges:
            if len(ranges) % 2:
                message = f"{PREFIX}sections.z_ranges_mm needs pairs [start, end, ...]"
                raise ConfigError(message)
            return tuple(
                Section(float(ranges[i]) * 1e-3, float(ranges[i + 1]) * 1e-3)
                for i in range(0, len(ranges), 2)
            )
        count = self.merged[PREFIX + "sections.count"]
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 100:
            message = f"{PREFIX}sections.count must be an integer from 1 to 100, got {count!r}"
            raise ConfigError(message)
        return equal_sections(tube, count, self.number("sections.gap_mm") * 1e-3)

    def load(self) -> Load:
        """The load at the tube's free end: a disk, a rigid mass or none."""
        kind = self.merged[PREFIX + "load.kind"]
        if kind == "disk":
            return Load.disk(
                elastic_material(self.merged[PREFIX + "load.material"], PREFIX + "load.material"),
                self.number("load.disk_radius_mm") * 1e-3,
                self.number("load.disk_thickness_mm") * 1e-3,
            )
        elif kind == "mass":
            return Load.rigid_mass(self.number("load.mass_g") * 1e-3)
        else:
            return Load(kind=str(kind))


_DEFAULTS: dict[str, Any] = {
    PREFIX + "name": "",
    PREFIX + "material": "PIC151",
    PREFIX + "tube.length_mm": 30.0,
    PREFIX + "tube.inner_diameter_mm": 9.0,
    PREFIX + "tube.outer_diameter_mm": 10.0,
    PREFIX + "sections.count": 5,
    PREFIX + "sections.gap_mm": 0.5,
    PREFIX + "sections.z_ranges_mm": [],
    PREFIX + "sections.channel_of_section": [],
    PREFIX + "load.kind": "disk",
    PREFIX + "load.material": "steel",
    PREFIX + "load.disk_radius_mm": 6.0,
    PREFIX + "load.disk_thickness_mm": 0.76,
    PREFIX + "load.mass_g": 0.0,
    PREFIX + "damping.quality_factor": 0.0,
    PREFIX + "damping.modal_damping_ratios": [],
    PREFIX + "base.length_mm": 0.0,
    PREFIX + "base.radius_mm": 8.0,
    PREFIX + "base.material": "steel",
}

SCANNER_PARAMETER_DEFAULTS: Mapping[str, Any] = _DEFAULTS

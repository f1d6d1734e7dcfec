"""Samples a raster scan images: calibration gratings, terraces, height maps from files.

:class:`Grating` (a calibration grating of known pitch and step height), :class:`Terraces`
(a staircase of equal steps), :class:`HeightMap` (from ``.npy``, ``.png`` or Gwyddion ``.gwy``;
:func:`sample_from_spec` reads a command-line spec). A file is bounded before it is decoded:
at most :data:`MAX_MAP_PIXELS` pixels, read from its header (``.npy``, ``.png``) or its size
(``.gwy``, whose data fields are stored uncompressed).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..arrays import Array
from ..errors import ConfigError

__all__ = ["MAX_MAP_PIXELS", "Grating", "HeightMap", "Sample", "Terraces", "sample_from_spec"]

MAX_MAP_PIXELS = 2048 * 2048
"""Largest height map read from a file (its decoded arrays stay below about 100 MB)."""
_GWY_BYTES_PER_PIXEL = 8  # doubles, uncompressed


def _map_pixels(path: Path, suffix: str) -> int:
    """Pixels of a height map file from its header alone (``.gwy``: a bound from its size)."""
    if suffix == ".npy":
        with path.open("rb") as handle:
            try:
                version = np.lib.format.read_magic(handle)
                if version == (1, 0):
                    shape, _, _ = np.lib.format.read_array_header_1_0(handle)
                else:
                    shape, _, _ = np.lib.format.read_array_header_2_0(handle)
            except ValueError as exc:
                message = f"height map {str(path)!r} is not a .npy array ({exc})"
                raise ConfigError(message) from None
        return math.prod(int(d) for d in shape)
    if suffix == ".png":
        with path.open("rb") as handle:
            head = handle.read(24)
        if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
            message = f"height map {str(path)!r} is not a PNG file"
            raise ConfigError(message)
        width, height = struct.unpack(">II", head[16:24])
        return int(width) * int(height)
    return path.stat().st_size // _GWY_BYTES_PER_PIXEL


@dataclass(frozen=True)
class Grating:
    """Lines of height ``step_m`` and width ``duty x pitch`` every ``pitch_m`` along x."""

    pitch_m: float = 3e-6
    step_m: float = 20e-9
    duty: float = 0.5
    width_m: float = 10e-6
    name: str = "grating"

    def __post_init__(self) -> None:
        _positive(self, ("pitch_m", "step_m", "width_m"))
        if not 0 < self.duty < 1:
            message = f"duty must be in (0, 1), got {self.duty!r}"
            raise ConfigError(message)

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.width_m, self.width_m)

    @property
    def feature_m(self) -> float:
        """The feature height the tracking error is compared with."""
        return self.step_m

    def row(self, y: float) -> int:
        """Which row of the sample ``y`` falls on: lines on one row have one profile."""
        return 0  # the same profile at every y

    def height(self, x: Array, y: float) -> Array:
        phase = np.mod(x, self.pitch_m) / self.pitch_m
        return np.where(phase < self.duty, self.step_m, 0.0)


@dataclass(frozen=True)
class Terraces:
    """A staircase along x: ``steps`` terraces, each ``step_m`` above the last."""

    step_m: float = 2e-9
    steps: int = 5
    width_m: float = 10e-6
    name: str = "terraces"

    def __post_init__(self) -> None:
        _positive(self, ("step_m", "width_m"))
        if self.steps < 1:
            message = f"steps must be >= 1, got {self.steps!r}"
            raise ConfigError(message)

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.width_m, self.width_m)

    @property
    def feature_m(self) -> float:
        return self.step_m

    def row(self, y: float) -> int:
        """Which row of the sample ``y`` falls on: lines on one row have one profile."""
        return 0

    def height(self, x: Array, y: float) -> Array:
        k = np.clip(np.floor(x / self.width_m * self.steps), 0, self.steps - 1)
        return k * self.step_m


@dataclass(frozen=True)
class HeightMap:
    """A measured or made-up height map (rows along y, columns along x, metres)."""

    data: Array
    width_m: float
    length_m: float
    name: str = "height map"

    def __post_init__(self) -> None:
        a = np.asarray(self.data, dtype=float)
        if a.ndim != 2 or min(a.shape) < 2 or not np.isfinite(a).all():
            message = f"a height map must be a finite 2-D array of at least 2 x 2, got {a.shape}"
            raise ConfigError(message)
        _positive(self, ("width_m", "length_m"))

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.width_m, self.length_m)

    @property
    def feature_m(self) -> float:
        a = np.asarray(self.data)
        return float(np.percentile(a, 95) - np.percentile(a, 5)) or float(np.ptp(a)) or 1e-9

    def row(self, y: float) -> int:
        """Which row of the map ``y`` falls on: lines on one row have one profile."""
        rows = np.asarray(self.data).shape[0]
        return int(np.clip(round(y / self.length_m * rows - 0.5), 0, rows - 1))

    def height(self, x: Array, y: float) -> Array:
        a = np.asarray(self.data)
        r = self.row(y)
        cols = a.shape[1]
        c = np.clip(x / self.width_m * cols - 0.5, 0, cols - 1)
        return np.interp(c, np.arange(cols), a[r])

    @classmethod
    def from_file(
        cls, path: str | Path, *, width_m: float = 10e-6, height_range_m: float = 20e-9
    ) -> HeightMap:
        """``.npy`` (metres), ``.png`` (grey levels scaled to ``height_range_m``) or ``.gwy``
        (its first data field, with its own size and unit)."""
        p = Path(path)
        if not p.is_file():
            message = f"height map {str(p)!r} does not exist"
            raise ConfigError(message)
        suffix = p.suffix.lower()
        if suffix not in (".npy", ".png", ".gwy"):
            message = f"height map {str(p)!r}: the suffix must be .npy, .png or .gwy"
            raise ConfigError(message)
        pixels = _map_pixels(p, suffix)
        if pixels > MAX_MAP_PIXELS:
            message = (
                f"height map {str(p)!r} has {pixels} pixels"
                f"{' (from its size)' if suffix == '.gwy' else ''}, more than the "
                f"{MAX_MAP_PIXELS} allowed"
            )
            raise ConfigError(message)
        if suffix == ".npy":
            data = np.load(p, allow_pickle=False)
            return cls(np.asarray(data, dtype=float), width_m, width_m, p.name)
        if suffix == ".png":
            import matplotlib.image

            grey = np.asarray(matplotlib.image.imread(p), dtype=float)
            if grey.ndim == 3:
                grey = grey[..., :3].mean(axis=2)
            span = float(np.ptp(grey)) or 1.0
            return cls((grey - grey.min()) / span * height_range_m, width_m, width_m, p.name)
        if suffix == ".gwy":
            import gwyfile

            fields = gwyfile.util.get_datafields(gwyfile.load(str(p)))
            if not fields:
                message = f"{str(p)!r} holds no data field"
                raise ConfigError(message)
            title, first = next(iter(fields.items()))
            return cls(
                np.asarray(first.data, dtype=float),
                float(first.xreal),
                float(first.yreal),
                f"{p.name}: {title}",
            )
        raise AssertionError(suffix)  # the suffixes were checked above


Sample = Grating | Terraces | HeightMap


def _positive(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            message = f"{name} must be > 0, got {value!r}"
            raise ConfigError(message)


def sample_from_spec(spec: str) -> Sample:
    """``grating``, ``grating:pitch_m=3e-6,step_m=20e-9``, ``terraces:step_m=1e-9`` or a
    path to a ``.npy``/``.png``/``.gwy`` file."""
    name, _, rest = spec.partition(":")
    kinds: dict[str, type] = {"grating": Grating, "terraces": Terraces}
    if name not in kinds:
        return HeightMap.from_file(spec)
    fields: dict[str, float | int] = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        allowed = [f.name for f in dataclasses.fields(kinds[name]) if f.name != "name"]
        if key not in allowed:
            message = f"{name} has no setting {key!r}; allowed: {', '.join(allowed)}"
            raise ConfigError(message)
        try:
            fields[key] = int(value) if key == "steps" else float(value)
        except ValueError:
            message = f"{name} setting {key}={value!r} is not a number"
            raise ConfigError(message) from None
    return kinds[name](**fields)

"""Raster imaging through the z loop: samples, the scan, the images an AFM shows.

Lateral motion is ideal: the fast axis is a triangle (trace left to right, retrace back) at
the line rate, the slow axis steps between lines; only z is simulated, through the closed
loop on the bench (:class:`~.loop.ZLoop` in contact mode). The loop keeps the cantilever
deflection ``z + h`` at the setpoint; the height image is what the controller's command says
the tube did, ``setpoint - offset - G0 u`` with ``G0`` the identified static gain (m/V), the
error image is the deflection error. The sample's mean surface is placed so that the loop
works at the middle of the command range.

Samples: :class:`Grating` (a calibration grating of known pitch and step height),
:class:`Terraces` (a staircase of equal steps), :class:`HeightMap` (from ``.npy``, ``.png``
or Gwyddion ``.gwy``; :func:`sample_from_spec` reads a command-line spec).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..arrays import Array
from ..errors import ConfigError, DeviceError
from .controller import Controller
from .loop import ZLoop

__all__ = [
    "Grating",
    "HeightMap",
    "LineResult",
    "ScanResult",
    "ScanSettings",
    "Terraces",
    "raster_scan",
    "retract",
    "sample_from_spec",
    "save_gwy",
    "save_png",
]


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

    def height(self, x: Array, y: float) -> Array:
        a = np.asarray(self.data)
        rows, cols = a.shape
        r = int(np.clip(round(y / self.length_m * rows - 0.5), 0, rows - 1))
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
        message = f"height map {str(p)!r}: the suffix must be .npy, .png or .gwy"
        raise ConfigError(message)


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


APPROACH_CHUNKS = 50  # approach_s each, at most


@dataclass(frozen=True)
class ScanSettings:
    """What to scan and how fast (``approach_s``: the approach checks for a settled
    deflection every ``approach_s``, up to 50 times)."""

    pixels: int = 256
    lines: int = 256
    line_rate_hz: float = 10.0
    setpoint_m: float = 10e-9
    approach_s: float = 0.02

    def __post_init__(self) -> None:
        if not (isinstance(self.pixels, int) and 2 <= self.pixels <= 4096):
            message = f"pixels must be an integer in [2, 4096], got {self.pixels!r}"
            raise ConfigError(message)
        if not (isinstance(self.lines, int) and 1 <= self.lines <= 4096):
            message = f"lines must be an integer in [1, 4096], got {self.lines!r}"
            raise ConfigError(message)
        if not (math.isfinite(self.line_rate_hz) and 0 < self.line_rate_hz <= 1000):
            message = f"line_rate_hz must be in (0, 1000], got {self.line_rate_hz!r}"
            raise ConfigError(message)
        if not (math.isfinite(self.setpoint_m) and 0 < self.setpoint_m < 1e-6):
            message = f"setpoint_m must be in (0, 1e-6), got {self.setpoint_m!r}"
            raise ConfigError(message)
        if not (math.isfinite(self.approach_s) and 0 < self.approach_s <= 1):
            message = f"approach_s must be in (0, 1], got {self.approach_s!r}"
            raise ConfigError(message)

    def samples_per_pixel(self, sample_rate_hz: float) -> int:
        """Samples per pixel of one direction (at least one)."""
        return max(1, round(sample_rate_hz / (2 * self.line_rate_hz * self.pixels)))


@dataclass(frozen=True)
class LineResult:
    """One scanned line, trace and retrace (retrace stored left to right)."""

    index: int
    height_trace: Array
    height_retrace: Array
    error_trace: Array
    error_retrace: Array
    contact_lost: int
    command_limited: int


@dataclass
class ScanResult:
    """The images (rows = lines) and what happened."""

    sample_name: str
    settings: ScanSettings
    line_rate_hz: float
    size_m: tuple[float, float]
    topography: Array
    height_trace: Array
    height_retrace: Array
    error_trace: Array
    error_retrace: Array
    lines_done: int = 0
    cancelled: bool = False
    counters: dict[str, int] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)
    tracking_rms_m: float = math.nan
    tracking_max_m: float = math.nan
    feature_m: float = math.nan
    retracted_z_m: float = math.nan

    @property
    def height_error_rms_m(self) -> float:
        """RMS of the trace height image against the true topography, each with its mean
        removed (an AFM image's height is relative), over the lines done."""
        done = slice(0, self.lines_done)
        h, t = self.height_trace[done], self.topography[done]
        if not h.size:
            return math.nan
        return float(np.sqrt(np.mean(((h - h.mean()) - (t - t.mean())) ** 2)))

    def step_height_m(self) -> float:
        """The step between the two most common levels of the true topography as the trace
        height image shows it: mean height over pixels of each level, pixels next to an edge
        left out."""
        done = slice(0, self.lines_done)
        h, t = self.height_trace[done], self.topography[done]
        values, counts = np.unique(np.round(t / 1e-12) * 1e-12, return_counts=True)
        if values.size < 2 or not h.size:
            return math.nan
        levels = np.sort(values[np.argsort(counts)[-2:]])
        inner = np.ones(t.shape, dtype=bool)
        edge = np.abs(np.diff(t, axis=1)) > 0
        inner[:, 1:] &= ~edge
        inner[:, :-1] &= ~edge
        low = inner & np.isclose(t, levels[0], atol=1e-12)
        high = inner & np.isclose(t, levels[1], atol=1e-12)
        if not low.any() or not high.any():
            return math.nan
        return float(h[high].mean() - h[low].mean())

    def summary(self) -> str:
        """One line of figures."""
        state = "cancelled" if self.cancelled else "done"
        return (
            f"{self.sample_name}: {self.lines_done}/{self.settings.lines} lines of "
            f"{self.settings.pixels} px at {self.line_rate_hz:.3g} lines/s ({state}); "
            f"tracking error rms {self.tracking_rms_m * 1e9:.2f} nm, max "
            f"{self.tracking_max_m * 1e9:.2f} nm ({self.tracking_rms_m / self.feature_m:.1%} / "
            f"{self.tracking_max_m / self.feature_m:.1%} of the {self.feature_m * 1e9:.3g} nm "
            f"feature); height image against the topography rms "
            f"{self.height_error_rms_m * 1e9:.2f} nm; contact lost "
            f"{self.counters.get('contact_lost', 0)} samples, command limited "
            f"{self.counters.get('command_limited', 0)}"
        )


def _pixels(values: Array, count: int) -> Array:
    return values.reshape(count, -1).mean(axis=1)


def raster_scan(
    loop: ZLoop,
    sample: Sample,
    settings: ScanSettings,
    static_gain_m_per_v: float,
    *,
    on_line: Callable[[LineResult], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> ScanResult:
    """Image ``sample`` with the loop (in contact mode, from rest): approach, then line by
    line; ``should_stop`` is asked between lines (then the tube is retracted)."""
    if not loop.contact:
        message = "raster_scan needs a z loop in contact mode (ZLoop(..., contact=True))"
        raise DeviceError(message)
    if not (math.isfinite(static_gain_m_per_v) and static_gain_m_per_v != 0):
        message = f"static_gain_m_per_v must be finite and non-zero, got {static_gain_m_per_v!r}"
        raise DeviceError(message)
    fs = loop.sample_rate_hz
    spp = settings.samples_per_pixel(fs)
    px, rows = settings.pixels, settings.lines
    n = px * spp
    rate = fs / (2 * n)
    width, length = sample.size_m
    x = (np.arange(n) + 0.5) * width / n
    low, high = loop.command_range_v
    middle = 0.5 * (low + high)
    g0 = static_gain_m_per_v
    centre = [(k + 0.5) * length / rows for k in range(rows)]
    truth = np.stack([_pixels(sample.height(x, y), px) for y in centre])
    offset = settings.setpoint_m - g0 * middle - float(truth.mean())
    empty = np.full((rows, px), np.nan)
    result = ScanResult(
        sample.name,
        settings,
        rate,
        sample.size_m,
        truth,
        empty.copy(),
        empty.copy(),
        empty.copy(),
        empty.copy(),
        feature_m=sample.feature_m,
    )
    reference = np.full(n, settings.setpoint_m)
    first = sample.height(x[:1], centre[0])[0] + offset
    # Approach: hold the first pixel until the deflection has stayed at the setpoint for a
    # whole chunk (out of contact the error is only the setpoint, so a slow loop takes long).
    chunk = max(1, int(settings.approach_s * fs))
    settled = False
    for _ in range(APPROACH_CHUNKS):
        out = loop.run(
            reference=np.full(chunk, settings.setpoint_m), topography=np.full(chunk, first)
        )
        if np.abs(out[chunk // 2 :, 1]).max() < 0.2 * settings.setpoint_m:
            settled = True
            break
    if not settled:
        result.events.append(
            f"approach did not settle: deflection error {out[-1, 1] * 1e9:.2f} nm after "
            f"{APPROACH_CHUNKS * settings.approach_s * 1e3:g} ms (command {out[-1, 2]:.1f} V)"
        )
    start = loop.counters.as_dict()
    errors: list[Array] = []
    for k, y in enumerate(centre):
        if should_stop is not None and should_stop():
            result.cancelled = True
            break
        h = sample.height(x, y) + offset
        before = loop.counters.as_dict()
        trace = loop.run(reference=reference, topography=h)
        retrace = loop.run(reference=reference, topography=h[::-1])
        after = loop.counters.as_dict()
        height_t = settings.setpoint_m - offset - g0 * trace[:, 2]
        height_r = settings.setpoint_m - offset - g0 * retrace[::-1, 2]
        line = LineResult(
            k,
            _pixels(height_t, px),
            _pixels(height_r, px),
            _pixels(trace[:, 1], px),
            _pixels(retrace[::-1, 1], px),
            after["contact_lost"] - before["contact_lost"],
            after["command_limited"] - before["command_limited"],
        )
        if line.contact_lost and line.command_limited:
            result.events.append(
                f"line {k}: contact lost for {line.contact_lost} samples with the command at "
                f"its limit for {line.command_limited}: the surface is beyond the z range"
            )
        result.height_trace[k] = line.height_trace
        result.height_retrace[k] = line.height_retrace
        result.error_trace[k] = line.error_trace
        result.error_retrace[k] = line.error_retrace
        errors.append(trace[:, 1])
        result.lines_done = k + 1
        if on_line is not None:
            on_line(line)
    end = loop.counters.as_dict()
    result.counters = {key: end[key] - start[key] for key in end}
    if errors:
        e = np.concatenate(errors)
        result.tracking_rms_m = float(np.sqrt(np.mean(e**2)))
        result.tracking_max_m = float(np.abs(e).max())
    if result.cancelled:
        result.retracted_z_m = retract(loop)
    return result


def retract(loop: ZLoop, rate_v_per_s: float = 10e3) -> float:
    """Take the tube to its retracted end (the lowest command) at a limited rate with the
    integral action frozen, and leave it there (the integrator holds the command, the
    controller's gains are zero until another controller is set); returns the tip
    displacement reached."""
    frozen = Controller(
        structure=loop.controller.structure,
        delay_samples=loop.controller.delay_samples,
        sample_rate_hz=loop.controller.sample_rate_hz,
        sign=loop.controller.sign,
    )
    loop.set_controller(frozen)
    low, _ = loop.command_range_v
    travel = low - loop.integrator_v
    samples = max(1, int(abs(travel) / rate_v_per_s * loop.sample_rate_hz))
    ramp = np.linspace(0.0, travel, samples)
    loop.run(injection=ramp)
    loop.hold_integrator(low)
    out = loop.run(samples=int(0.002 * loop.sample_rate_hz))
    return float(out[-1, 3])


def save_png(result: ScanResult, path: str | Path, *, title: str = "") -> Path:
    """Height and error, trace and retrace, as one PNG (nm, physical axes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    width, length = result.size_m
    extent = (0, width * 1e6, 0, length * 1e6)
    figure, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    panels = (
        ("height, trace", result.height_trace, "nm"),
        ("height, retrace", result.height_retrace, "nm"),
        ("error, trace", result.error_trace, "nm"),
        ("error, retrace", result.error_retrace, "nm"),
    )
    for ax, (name, data, unit) in zip(axes, panels, strict=True):
        image = data
        if name.startswith("height") and np.isfinite(data).any():
            image = data - np.nanpercentile(data, 1)  # heights are relative: floor at 0
        shown = ax.imshow(
            image * 1e9,
            origin="lower",
            extent=extent,
            cmap="afmhot",
            aspect="equal",
            interpolation="nearest",
        )
        ax.set_title(name)
        ax.set_xlabel("x (um)")
        figure.colorbar(shown, ax=ax, label=unit, shrink=0.8)
    axes[0].set_ylabel("y (um)")
    figure.suptitle(title or result.summary(), fontsize=9)
    figure.tight_layout()
    figure.savefig(p, dpi=90)
    plt.close(figure)
    return p


def save_gwy(result: ScanResult, path: str | Path) -> Path:
    """The four channels and the true topography as a Gwyddion ``.gwy`` file."""
    from gwyfile.objects import GwyContainer, GwyDataField, GwySIUnit

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    width, length = result.size_m
    container = GwyContainer()
    channels = (
        ("Height (trace)", result.height_trace),
        ("Height (retrace)", result.height_retrace),
        ("Error (trace)", result.error_trace),
        ("Error (retrace)", result.error_retrace),
        ("Topography (true)", result.topography),
    )
    for k, (title, image) in enumerate(channels):
        data = np.nan_to_num(np.asarray(image, dtype=float))
        container[f"/{k}/data/title"] = title
        container[f"/{k}/data"] = GwyDataField(
            data,
            xreal=width,
            yreal=length,
            si_unit_xy=GwySIUnit(unitstr="m"),
            si_unit_z=GwySIUnit(unitstr="m"),
        )
    container.tofile(str(p))
    return p

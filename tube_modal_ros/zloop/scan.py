"""Raster imaging through the z loop: samples, the scan, the images an AFM shows.

Lateral motion is ideal: the fast axis is a triangle (trace left to right, retrace back) at
the line rate, the slow axis steps between lines; only z is simulated, through the closed
loop on the bench (:class:`~.loop.ZLoop` in contact mode). The loop keeps the cantilever
deflection ``z + h`` at the setpoint; the height image is what the controller's command says
the tube did, ``setpoint - offset - G0 u`` with ``G0`` the identified static gain (m/V), the
error image is the deflection error. The sample's mean surface is placed so that the loop
works at the middle of the command range.

The samples (:class:`Grating`, :class:`Terraces`, :class:`HeightMap`) are in :mod:`.samples`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..arrays import Array
from ..errors import ConfigError, DeviceError
from .controller import Controller
from .loop import ZLoop
from .samples import Grating, HeightMap, Sample, Terraces, sample_from_spec

__all__ = [
    "MAX_IMAGE_PIXELS",
    "MAX_LINE_SAMPLES",
    "MAX_SCAN_S",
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

MAX_LINE_SAMPLES = 1 << 22
"""Loop samples of one direction of a line (4.2 s at 1 MHz): the arrays of a line stay below
about 35 MB each."""
MAX_IMAGE_PIXELS = 2048 * 2048
"""Pixels of an image (lines x pixels): the five images of a result stay below 170 MB."""
MAX_SCAN_S = 3600.0
"""Longest scan, in seconds of scanning (lines / line rate), the approach not counted."""
CHUNK_SAMPLES = 1 << 15
"""Samples the loop runs between two looks at ``should_stop`` (33 ms of scanning at 1 MHz)."""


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

    @property
    def duration_s(self) -> float:
        """Seconds of scanning (trace and retrace of every line)."""
        return self.lines / self.line_rate_hz

    def check_budget(self, sample_rate_hz: float) -> int:
        """Refuse a scan beyond the bounds (:data:`MAX_IMAGE_PIXELS`,
        :data:`MAX_LINE_SAMPLES`, :data:`MAX_SCAN_S`) before any work; returns the loop
        samples of the whole scan."""
        pixels = self.pixels * self.lines
        if pixels > MAX_IMAGE_PIXELS:
            message = (
                f"{self.lines} lines of {self.pixels} px are {pixels} pixels, more than the "
                f"{MAX_IMAGE_PIXELS} an image may have"
            )
            raise ConfigError(message)
        if self.duration_s > MAX_SCAN_S:
            message = (
                f"{self.lines} lines at {self.line_rate_hz:g} lines/s take "
                f"{self.duration_s:.0f} s, longer than the {MAX_SCAN_S:.0f} s a scan may take"
            )
            raise ConfigError(message)
        line = self.pixels * self.samples_per_pixel(sample_rate_hz)
        if line > MAX_LINE_SAMPLES:
            slowest = sample_rate_hz / (2 * MAX_LINE_SAMPLES)
            message = (
                f"a line at {self.line_rate_hz:g} lines/s is {line} samples each way at "
                f"{sample_rate_hz:g} Hz, more than {MAX_LINE_SAMPLES}: scan at "
                f"{slowest:.3g} lines/s or faster"
            )
            raise ConfigError(message)
        return 2 * line * self.lines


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
    tracking_rms_m: float = math.nan  # over the trace lines so far
    tracking_max_m: float = math.nan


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


class _StoppedError(Exception):
    """``should_stop`` said so, between two chunks of the loop."""


def _run_pass(
    loop: ZLoop,
    setpoint_m: float,
    topography: Callable[[int, int], Array],
    samples: int,
    spp: int,
    stop: Callable[[], bool],
) -> tuple[Array, Array, float, float]:
    """One direction of a line, in chunks of whole pixels with ``stop`` asked before each:
    per pixel the mean error and command, and the error's sum of squares and largest size."""
    step = spp * max(1, CHUNK_SAMPLES // spp)
    error, command = np.empty(samples // spp), np.empty(samples // spp)
    squares, largest = 0.0, 0.0
    for a in range(0, samples, step):
        if stop():
            raise _StoppedError
        b = min(samples, a + step)
        out = loop.run(reference=np.full(b - a, setpoint_m), topography=topography(a, b))
        error[a // spp : b // spp] = out[:, 1].reshape(-1, spp).mean(axis=1)
        command[a // spp : b // spp] = out[:, 2].reshape(-1, spp).mean(axis=1)
        squares += float(out[:, 1] @ out[:, 1])
        largest = max(largest, float(np.abs(out[:, 1]).max()))
    return error, command, squares, largest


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
    line. ``should_stop`` is asked every :data:`CHUNK_SAMPLES` loop samples and between the
    rows of the true image (then the tube is retracted); the scan is bounded first
    (:meth:`ScanSettings.check_budget`)."""
    if not loop.contact:
        message = "raster_scan needs a z loop in contact mode (ZLoop(..., contact=True))"
        raise DeviceError(message)
    if not (math.isfinite(static_gain_m_per_v) and static_gain_m_per_v != 0):
        message = f"static_gain_m_per_v must be finite and non-zero, got {static_gain_m_per_v!r}"
        raise DeviceError(message)
    fs = loop.sample_rate_hz
    settings.check_budget(fs)
    stop = should_stop or (lambda: False)
    spp = settings.samples_per_pixel(fs)
    px, rows = settings.pixels, settings.lines
    n = px * spp
    rate = fs / (2 * n)
    width, length = sample.size_m
    x = (np.arange(n) + 0.5) * width / n
    x_back = x[::-1]
    low, high = loop.command_range_v
    middle = 0.5 * (low + high)
    g0 = static_gain_m_per_v
    centre = [(k + 0.5) * length / rows for k in range(rows)]
    empty = np.full((rows, px), np.nan)
    result = ScanResult(
        sample.name,
        settings,
        rate,
        sample.size_m,
        empty.copy(),
        empty.copy(),
        empty.copy(),
        empty.copy(),
        empty.copy(),
        feature_m=sample.feature_m,
    )
    start = loop.counters.as_dict()
    squares, largest, counted = 0.0, 0.0, 0
    try:
        profiles: dict[int, Array] = {}  # lines on one row of the sample share a profile
        for k, y in enumerate(centre):  # the true image: its mean places the surface
            if stop():
                raise _StoppedError
            row = sample.row(y)
            if row not in profiles:
                profiles[row] = _pixels(sample.height(x, y), px)
            result.topography[k] = profiles[row]
        offset = settings.setpoint_m - g0 * middle - float(result.topography.mean())
        first = sample.height(x[:1], centre[0])[0] + offset
        _approach(loop, settings, first, result, stop)
        start = loop.counters.as_dict()
        for k, y in enumerate(centre):
            before = loop.counters.as_dict()

            def trace(a: int, b: int, y: float = y) -> Array:
                return sample.height(x[a:b], y) + offset

            def back(a: int, b: int, y: float = y) -> Array:
                return sample.height(x_back[a:b], y) + offset

            error_t, command_t, sq, peak = _run_pass(
                loop, settings.setpoint_m, trace, n, spp, stop
            )
            error_r, command_r, _, _ = _run_pass(loop, settings.setpoint_m, back, n, spp, stop)
            after = loop.counters.as_dict()
            squares, largest, counted = squares + sq, max(largest, peak), counted + n
            line = LineResult(
                k,
                settings.setpoint_m - offset - g0 * command_t,
                (settings.setpoint_m - offset - g0 * command_r)[::-1],
                error_t,
                error_r[::-1],
                after["contact_lost"] - before["contact_lost"],
                after["command_limited"] - before["command_limited"],
                math.sqrt(squares / counted),
                largest,
            )
            if line.contact_lost and line.command_limited:
                result.events.append(
                    f"line {k}: contact lost for {line.contact_lost} samples with the command "
                    f"at its limit for {line.command_limited}: the surface is beyond the z range"
                )
            result.height_trace[k] = line.height_trace
            result.height_retrace[k] = line.height_retrace
            result.error_trace[k] = line.error_trace
            result.error_retrace[k] = line.error_retrace
            result.lines_done = k + 1
            if on_line is not None:
                on_line(line)
    except _StoppedError:
        result.cancelled = True
    end = loop.counters.as_dict()
    result.counters = {key: end[key] - start[key] for key in end}
    if counted:
        result.tracking_rms_m = math.sqrt(squares / counted)
        result.tracking_max_m = largest
    if result.cancelled:
        result.retracted_z_m = retract(loop)
    return result


def _approach(
    loop: ZLoop,
    settings: ScanSettings,
    first_m: float,
    result: ScanResult,
    stop: Callable[[], bool],
) -> None:
    """Hold the first pixel until the deflection has stayed at the setpoint for a whole
    chunk (out of contact the error is only the setpoint, so a slow loop takes long)."""
    chunk = max(1, int(settings.approach_s * loop.sample_rate_hz))
    for _ in range(APPROACH_CHUNKS):
        if stop():
            raise _StoppedError
        out = loop.run(
            reference=np.full(chunk, settings.setpoint_m), topography=np.full(chunk, first_m)
        )
        if np.abs(out[chunk // 2 :, 1]).max() < 0.2 * settings.setpoint_m:
            return
    result.events.append(
        f"approach did not settle: deflection error {out[-1, 1] * 1e9:.2f} nm after "
        f"{APPROACH_CHUNKS * settings.approach_s * 1e3:g} ms (command {out[-1, 2]:.1f} V)"
    )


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

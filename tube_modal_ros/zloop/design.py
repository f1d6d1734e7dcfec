"""Design a z controller from the measured plant: the largest crossover at set margins.

The plant is what was measured: the per-section responses as fitted (``ModalFit``, every
pole of the rational fit, so the amplifier, hold and sensor lags the sweep saw are in it)
combined with the section gains in force, ``P = sum_j g_j H_j``. The controller adds its own
computation delay. For a structure (:data:`.controller.STRUCTURES`) and each candidate shape
(PI zero, notch widths, damping gain and feedthrough) the integral gain is raised by
bisection to the largest value at which every plant variant meets the margins:

- the plant as fitted, every fitted mode moved by +-``shift`` together, and each fitted mode
  moved by +-``shift`` on its own. A mode moved by a factor has its natural frequency times
  the factor, its damping ratio and its static contribution kept (a change of its modal
  mass): :func:`..tuning.stroke.shifted` with ``keep_static`` on the fit, and
  :func:`.measure.shifted_bench` and :func:`.measure.modified_bench` on the bench, so that
  what is certified is what the bench is measured with;
- gain margin, phase margin and modulus margin (:mod:`.figures`) at least the bounds, each
  with a guard of ``guard`` (2 %) above it (:meth:`DesignBounds.guarded`): the bench
  measures them through the sensor's noise.

Each check is made on a grid over the measured band, fine enough (0.1 % steps) to resolve
the lightest fitted mode; below the band the fit is extrapolated (the integral action
dominates there), above it the loop gain must already be small (checked: a design whose
loop gain at the top of the band is above -20 dB is refused as unverifiable). Because
every margin is checked on the way up from a small gain, a loop that meets them is also
stable: its Nyquist curve cannot have crossed -1 on the way (each crossing of the negative
real axis stays inside -1/2).

Among the candidates the design with the highest crossover of the nominal loop wins. The
damping loops' shapes (IRC: feedthrough and corner; PPF: frequency, damping and gain) are
searched from a grid by a pattern search that steps past the grid where its best lies on an
edge and refines to 2 % steps; the design says whether the optimum is inside what was
searched or on which hard limit of which parameter it sits (:attr:`Design.search`). What
binds is the constraint past its bound just above the design's gain: which margin, where, on
which variant (:class:`Binding`). A structure none of whose candidates meets the margins at
any gain is refused with the margins it reached.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..arrays import Array, Complex
from ..errors import TuningError
from ..identification.fit import ModalFit
from ..tuning.stroke import shifted
from .controller import STRUCTURES, Controller, Notch
from .figures import LoopFigures, loop_figures
from .search import IRC_PARAMETERS, PPF_PARAMETERS, pattern_search

__all__ = ["Design", "DesignBounds", "PlantVariants", "design_controller", "plant_variants"]

Plant = Callable[[Array], Complex]


@dataclass(frozen=True)
class DesignBounds:
    """What a design must meet."""

    gain_margin_db: float = 6.0
    phase_margin_deg: float = 45.0
    modulus_margin: float = 0.5
    shift: float = 0.01
    guard: float = 0.02

    def guarded(self) -> DesignBounds:
        """The bounds a design is searched at: each margin ``1 + guard`` times its bound, so
        that a measurement on the bench, which reads the margins through the sensor's noise
        (two standard deviations about 1 % of the bounds, :func:`.measure.margin_uncertainty`),
        finds them met."""
        k = 1 + self.guard
        return DesignBounds(
            min(self.gain_margin_db * k, 40.0),
            min(self.phase_margin_deg * k, 89.9),
            min(self.modulus_margin * k, 0.999),
            self.shift,
            0.0,
        )

    def __post_init__(self) -> None:
        if not 0 < self.gain_margin_db <= 40:
            message = f"gain_margin_db must be in (0, 40], got {self.gain_margin_db!r}"
            raise TuningError(message)
        if not 0 < self.phase_margin_deg < 90:
            message = f"phase_margin_deg must be in (0, 90), got {self.phase_margin_deg!r}"
            raise TuningError(message)
        if not 0 < self.modulus_margin < 1:
            message = f"modulus_margin must be in (0, 1), got {self.modulus_margin!r}"
            raise TuningError(message)
        if not 0 <= self.shift <= 0.1:
            message = f"shift must be in [0, 0.1], got {self.shift!r}"
            raise TuningError(message)
        if not 0 <= self.guard <= 0.2:
            message = f"guard must be in [0, 0.2], got {self.guard!r}"
            raise TuningError(message)


@dataclass(frozen=True)
class PlantVariants:
    """The plant responses a design is checked on, on one grid."""

    frequency_hz: Array
    nominal: Complex
    shifted: tuple[Complex, ...]
    labels: tuple[str, ...]
    band_hz: tuple[float, float]
    modes_hz: Array
    static: float
    moved_hz: tuple[float, ...] = ()  # per variant: the mode moved alone (nan: every mode)


def _grid(band_hz: tuple[float, float]) -> Array:
    low, high = band_hz
    start = low / 20
    return np.geomspace(start, high, int(math.log(high / start) / GRID_STEP) + 1)


def plant_variants(
    fit: ModalFit, gains: Array, band_hz: tuple[float, float], shift: float = 0.01
) -> PlantVariants:
    """The measured plant with ``gains`` in force and its shifted variants, on a grid over
    the measured band ``band_hz``."""
    g = np.asarray(gains, dtype=float)
    band = (float(band_hz[0]), float(band_hz[1]))
    if not 0 < band[0] < band[1]:
        message = f"band_hz must be two ascending positive frequencies, got {band_hz!r}"
        raise TuningError(message)
    f = _grid(band)

    def response(model: ModalFit) -> Complex:
        return g @ model.frequency_response(f)[0]

    modes = np.asarray([m.natural_frequency_hz for m in fit.all_modes or fit.modes])
    variants: list[Complex] = []
    labels: list[str] = []
    moved_hz: list[float] = []
    if shift > 0:
        for sign in (1, -1):
            moved = fit
            for f0 in modes:
                moved = shifted(moved, float(f0), 1 + sign * shift, keep_static=True)
            variants.append(response(moved))
            labels.append(f"all modes {sign * shift:+.1%}")
            moved_hz.append(math.nan)
        for f0 in modes:
            for sign in (1, -1):
                variants.append(
                    response(shifted(fit, float(f0), 1 + sign * shift, keep_static=True))
                )
                labels.append(f"{f0 / 1e3:.1f} kHz {sign * shift:+.1%}")
                moved_hz.append(float(f0))
    static = float((g @ fit.frequency_response([band[0]])[0]).real[0])
    return PlantVariants(
        f, response(fit), tuple(variants), tuple(labels), band, modes, static, tuple(moved_hz)
    )


@dataclass(frozen=True)
class Design:
    """A designed controller and its figures on the plant as measured."""

    controller: Controller
    nominal: LoopFigures
    worst: LoopFigures  # the smallest margins over the variants (each figure on its own)
    worst_variant: str
    bounds: DesignBounds
    candidates: int
    constraint: Binding
    search: str = ""  # where the optimum sits in the searched region

    @property
    def binding(self) -> str:
        """What sets the gain: the active constraint, where, on which variant."""
        return self.constraint.text()

    def lines(self) -> list[str]:
        """Human-readable report."""
        n, w = self.nominal, self.worst
        return [
            self.controller.describe(),
            f"design: crossover {n.crossover_hz / 1e3:.2f} kHz, -3 dB {n.minus3_hz / 1e3:.2f} "
            f"kHz, -6 dB {n.minus6_hz / 1e3:.2f} kHz, peaking {n.peaking_db:.1f} dB; "
            f"{n.margins_text()}",
            f"with modes shifted +-{self.bounds.shift:.0%}: {w.margins_text()} "
            f"(worst: {self.worst_variant}); bound by {self.binding}",
            *([self.search] if self.search else []),
        ]


def _parts(
    controller: Controller, variants: PlantVariants, plant: Complex
) -> tuple[Complex, Complex]:
    """``A`` and ``B`` with ``L = alpha A + B`` for the integral gain ``alpha ki``."""
    e, y = _delayed_paths(controller, variants)
    return e * plant, -y * plant


def _delayed_paths(controller: Controller, variants: PlantVariants) -> tuple[Complex, Complex]:
    """The controller's two paths times its computation delay, on the design grid."""
    f = variants.frequency_hz
    e, y = controller.paths(f)
    delay = np.exp(-2j * math.pi * f * controller.delay_samples / controller.sample_rate_hz)
    return delay * e, delay * y


def _closed(
    controller: Controller, variants: PlantVariants, plant: Complex, factor: float
) -> tuple[Complex, Complex]:
    a, b = _parts(controller, variants, plant)
    loop = factor * a + b
    e, _ = controller.paths(variants.frequency_hz)
    return loop, plant * e * factor / (1 + loop)


def _figures(
    controller: Controller, variants: PlantVariants, plant: Complex, factor: float
) -> LoopFigures:
    loop, closed = _closed(controller, variants, plant, factor)
    mode2 = float(variants.modes_hz[1]) if variants.modes_hz.size > 1 else math.nan
    return loop_figures(variants.frequency_hz, loop, closed, mode2_hz=mode2)


def evaluate(
    controller: Controller, variants: PlantVariants, bounds: DesignBounds
) -> tuple[LoopFigures, LoopFigures, str]:
    """Nominal figures, the worst margins over the variants, and the worst variant's name."""
    nominal = _figures(controller, variants, variants.nominal, 1.0)
    worst = nominal
    label = "as fitted"
    score = _score(nominal, bounds)
    for plant, name in zip(variants.shifted, variants.labels, strict=True):
        figures = _figures(controller, variants, plant, 1.0)
        worst = replace(
            worst,
            gain_margin_db=min(worst.gain_margin_db, figures.gain_margin_db),
            phase_margin_deg=min(worst.phase_margin_deg, figures.phase_margin_deg),
            modulus_margin=min(worst.modulus_margin, figures.modulus_margin),
        )
        s = _score(figures, bounds)
        if s < score:
            score, label = s, name
    return nominal, worst, label


@dataclass(frozen=True)
class Binding:
    """The constraint active at the design gain: the one with the least slack (relative to
    its bound) over every plant variant."""

    margin: str  # "gain margin", "phase margin", "modulus margin" or "loop gain at the top"
    value: float  # dB, deg, distance or |L|
    bound: float
    frequency_hz: float
    variant: str  # "as fitted" or the variant's label
    mode: int  # 1-based fitted mode within 3 % of frequency_hz, 0 where none is
    mode_hz: float  # the binding mode: moved alone in the variant, else the mode near it

    def text(self) -> str:
        unit = {"gain margin": " dB", "phase margin": " deg"}.get(self.margin, "")
        where = f"{self.frequency_hz / 1e3:.2f} kHz"
        near = f", mode {self.mode}" if self.mode else ""
        return f"{self.margin} {self.value:.3g}{unit} at {where}{near} ({self.variant})"


def _constraints(
    f: Array, loop: Complex, bounds: DesignBounds
) -> list[tuple[float, str, float, float, float]]:
    """(slack, margin, value, bound, frequency) of every margin constraint of one loop."""
    out = []
    distance = np.abs(1 + loop)
    k = int(np.argmin(distance))
    out.append(
        (
            float(distance[k]) / bounds.modulus_margin - 1,
            "modulus margin",
            float(distance[k]),
            bounds.modulus_margin,
            float(f[k]),
        )
    )
    im = loop.imag
    for k in np.nonzero(np.signbit(im[:-1]) != np.signbit(im[1:]))[0].tolist():
        t = im[k] / (im[k] - im[k + 1]) if im[k] != im[k + 1] else 0.0
        re = loop[k].real + t * (loop[k + 1].real - loop[k].real)
        if re < 0:
            gm = -20 * math.log10(-re)
            fk = float(f[k] + t * (f[k + 1] - f[k]))
            out.append(
                (gm / bounds.gain_margin_db - 1, "gain margin", gm, bounds.gain_margin_db, fk)
            )
    magnitude = np.abs(loop)
    over = magnitude >= 1
    for k in np.nonzero(over[:-1] != over[1:])[0].tolist():
        m0, m1 = math.log(magnitude[k]), math.log(magnitude[k + 1])
        t = -m0 / (m1 - m0) if m1 != m0 else 0.0
        value = loop[k] + t * (loop[k + 1] - loop[k])
        pm = 180.0 - abs(math.degrees(math.atan2(value.imag, value.real)))
        fk = float(math.exp(math.log(f[k]) + t * (math.log(f[k + 1]) - math.log(f[k]))))
        out.append(
            (pm / bounds.phase_margin_deg - 1, "phase margin", pm, bounds.phase_margin_deg, fk)
        )
    top = float(magnitude[-1])
    out.append(
        (
            TOP_LOOP_GAIN / max(top, 1e-300) - 1,
            "loop gain at the top",
            top,
            TOP_LOOP_GAIN,
            float(f[-1]),
        )
    )
    return out


def binding(controller: Controller, variants: PlantVariants, bounds: DesignBounds) -> Binding:
    """The constraint that sets the design's gain (see :class:`Binding`): the one furthest
    past its bound with the tracking gain just above the design's (the bisection's step),
    its value at the design's gain."""
    a, b = _stacked(controller, variants)
    f = variants.frequency_hz
    labels = ("as fitted", *variants.labels)
    best: tuple[float, str, float, float, float] | None = None
    row_best = 0
    for row in range(len(labels)):
        for item in _constraints(f, ABOVE * a[row] + b[row], bounds):
            if best is None or item[0] < best[0]:
                best, row_best = item, row
    assert best is not None
    same = [c for c in _constraints(f, a[row_best] + b[row_best], bounds) if c[1] == best[1]]
    _, margin, value, bound, where = min(same, key=lambda c: abs(math.log(c[4] / best[4])))
    which = labels[row_best]
    moved = (math.nan, *variants.moved_hz)[row_best] if variants.moved_hz else math.nan
    modes = variants.modes_hz
    mode = 0
    if modes.size:
        k = int(np.argmin(np.abs(modes / where - 1)))
        if abs(modes[k] / where - 1) < 0.03:
            mode = k + 1
    if not math.isfinite(moved) and modes.size:
        moved = float(modes[int(np.argmin(np.abs(modes / where - 1)))])
    return Binding(margin, value, bound, where, which, mode, float(moved))


def _score(figures: LoopFigures, bounds: DesignBounds) -> float:
    """How far the tightest margin is from its bound (negative: violated), relative."""
    return min(
        figures.gain_margin_db / bounds.gain_margin_db - 1,
        figures.phase_margin_deg / bounds.phase_margin_deg - 1,
        figures.modulus_margin / bounds.modulus_margin - 1,
    )


@dataclass(frozen=True)
class _Rows:
    """``L = factor a + b`` per plant, the parts of ``a`` and ``b`` apart and contiguous."""

    ar: Array
    ai: Array
    br: Array
    bi: Array

    @classmethod
    def of(cls, a: Complex, b: Complex) -> _Rows:
        parts = (a.real, a.imag, b.real, b.imag)
        return cls(*(np.ascontiguousarray(x, dtype=float) for x in parts))

    def loop(self, factor: float) -> tuple[Array, Array]:
        """Real and imaginary parts of ``L`` at ``factor``."""
        return self.ar * factor + self.br, self.ai * factor + self.bi


def _feasible(bounds: DesignBounds, rows: _Rows, factor: float) -> bool:
    """Every plant (``L = factor a + b``, one row each) meets the margins, with the
    definitions of :func:`.figures.loop_figures`, all plants at once."""
    re, im = rows.loop(factor)
    if ((re + 1.0) ** 2 + im**2).min() < bounds.modulus_margin**2:
        return False
    width = re.shape[1]
    flat_re, flat_im = re.reshape(-1), im.reshape(-1)
    sign = np.signbit(flat_im)
    cross = sign[:-1] != sign[1:]
    cross[width - 1 :: width] = False  # not across two plants
    k = np.flatnonzero(cross)
    if k.size:
        i0, i1 = flat_im[k], flat_im[k + 1]
        t = np.where(i0 != i1, i0 / np.where(i0 != i1, i0 - i1, 1.0), 0.0)
        real = flat_re[k] + t * (flat_re[k + 1] - flat_re[k])
        worst = (-real[real < 0]).max(initial=0.0)
        if worst > 10 ** (-bounds.gain_margin_db / 20):
            return False
    squared = re**2
    squared += im**2
    flat = squared.reshape(-1)
    over = flat >= 1
    change = over[:-1] != over[1:]
    change[width - 1 :: width] = False
    k = np.flatnonzero(change)
    if k.size:
        m0, m1 = 0.5 * np.log(flat[k]), 0.5 * np.log(flat[k + 1])
        t = np.where(m1 != m0, -m0 / np.where(m1 != m0, m1 - m0, 1.0), 0.0)
        value = (flat_re[k] + t * (flat_re[k + 1] - flat_re[k])) + 1j * (
            flat_im[k] + t * (flat_im[k + 1] - flat_im[k])
        )
        margin = 180.0 - np.abs(np.degrees(np.angle(value)))
        if margin.min() < bounds.phase_margin_deg:
            return False
    return True


def _stacked(controller: Controller, variants: PlantVariants) -> tuple[Complex, Complex]:
    """``A`` and ``B`` of :func:`_parts` for every plant (rows: nominal, then the shifted)."""
    e, y = _delayed_paths(controller, variants)
    plants = np.stack((variants.nominal, *variants.shifted))
    return e[None, :] * plants, -y[None, :] * plants


TOP_LOOP_GAIN = 0.1  # the largest |L| allowed at the top of the measured band
BISECTION = 1.002  # the tracking gain's resolution
ABOVE = 1.005  # past the resolution: where the binding constraint is violated


def _largest_gain(
    controller: Controller, variants: PlantVariants, bounds: DesignBounds
) -> Controller | None:
    """The controller with the largest ki (times its given value) meeting the bounds."""
    a, b = _stacked(controller, variants)
    rows = _Rows.of(a, b)
    low = 1e-6
    if not _feasible(bounds, rows, low):
        return None
    high = low * 10
    while _feasible(bounds, rows, high):
        low, high = high, high * 10
        if high > 1e12:
            return None
    for _ in range(40):
        mid = math.sqrt(low * high)
        if _feasible(bounds, rows, mid):
            low = mid
        else:
            high = mid
        if high / low < BISECTION:
            break
    top = abs(float(np.abs(low * a[0, -1] + b[0, -1])))
    if top > TOP_LOOP_GAIN:
        return None  # the loop gain at the top of the band is too large to verify
    return controller.scaled(low)


def _base(
    structure: str, variants: PlantVariants, sample_rate_hz: float, delay_samples: int
) -> Controller:
    """A controller of unit loop gain per second at DC: ki = 1 / |P(0)|."""
    static = variants.static
    if static == 0:
        message = "the measured plant has zero static gain with these section gains"
        raise TuningError(message)
    return Controller(
        structure=structure,
        ki=1.0 / abs(static),
        delay_samples=delay_samples,
        sample_rate_hz=sample_rate_hz,
        sign=1 if static > 0 else -1,
    )


GRID_STEP = 0.001  # relative step of the design grid (10 points across the lightest mode)
NOTCH_WIDTHS = (0.02, 0.05, 0.1, 0.2, 0.4)
NOTCH_DEPTHS_DB = (20.0, 40.0, 60.0)
# a notch after the first (on a mode above the crossover, where phase matters less): a few
LATER_NOTCHES = ((0.02, 40.0), (0.05, 40.0), (0.1, 40.0))
PI_ZEROS = (20.0, 100.0, 400.0)  # PI zero over the I design's crossover


def _damping_shape(
    structure: str, base: Controller, variants: PlantVariants
) -> Callable[[Sequence[float]], Controller]:
    """Parameter values -> the controller of that shape (unit tracking gain)."""
    w1 = 2 * math.pi * float(variants.modes_hz[0])
    f1 = float(variants.modes_hz[0])
    static = abs(variants.static)

    def irc(x: Sequence[float]) -> Controller:
        feed = x[0] * static
        return replace(base, damping_gain=x[1] * w1 / feed, feedthrough=feed)

    def ppf(x: Sequence[float]) -> Controller:
        return replace(base, ppf_hz=x[0] * f1, ppf_zeta=x[1], ppf_gain=x[2] / static)

    return irc if structure == "IRC" else ppf


def _search(
    structure: str, base: Controller, variants: PlantVariants, bounds: DesignBounds
) -> tuple[list[Controller], int, str]:
    """The damping loop's shape of the highest crossover (:func:`.search.pattern_search`)."""
    parameters = IRC_PARAMETERS if structure == "IRC" else PPF_PARAMETERS
    make = _damping_shape(structure, base, variants)
    found: dict[tuple[float, ...], Controller | None] = {}

    def score(x: Sequence[float]) -> float:
        got = _largest_gain(make(x), variants, bounds)
        found[tuple(x)] = got
        return _crossover(got, variants) if got is not None else 0.0

    result = pattern_search(parameters, score)
    designs = [c for c in found.values() if c is not None]
    return designs, result.evaluated, f"{structure} search: {result.text()}"


def _candidates(
    structure: str,
    base: Controller,
    variants: PlantVariants,
    bounds: DesignBounds,
    best_i: Controller | None,
) -> list[Controller]:
    if structure == "I":
        return [base]
    if structure == "PI":
        if best_i is None:
            return []
        crossover = _figures(best_i, variants, variants.nominal, 1.0).crossover_hz
        return [
            replace(base, kp=base.ki / (2 * math.pi * ratio * crossover)) for ratio in PI_ZEROS
        ]
    return []


def _binding_mode(
    controller: Controller, variants: PlantVariants, taken: Sequence[float]
) -> float | None:
    """The fitted mode nearest where the loop comes closest to -1 (not yet notched)."""
    loop, _ = _closed(controller, variants, variants.nominal, 1.0)
    f = variants.frequency_hz
    order = np.argsort(np.abs(1 + loop))
    for k in order[:50].tolist():
        near = variants.modes_hz[np.abs(variants.modes_hz / f[k] - 1) < 0.08]
        for f0 in near.tolist():
            if all(abs(f0 / t - 1) > 0.01 for t in taken):
                return float(f0)
    return None


def design_controller(
    fit: ModalFit,
    gains: Sequence[float] | Array,
    band_hz: tuple[float, float],
    structure: str = "I",
    *,
    bounds: DesignBounds | None = None,
    sample_rate_hz: float = 1e6,
    delay_samples: int = 1,
    max_notches: int = 3,
    variants: PlantVariants | None = None,
) -> Design:
    """The best controller of ``structure`` for the measured plant (see the module)."""
    if structure not in STRUCTURES:
        message = f"structure {structure!r} is not one of {', '.join(STRUCTURES)}"
        raise TuningError(message)
    given = bounds or DesignBounds()
    bounds = given.guarded()
    g = np.asarray(gains, dtype=float)
    variants = variants or plant_variants(fit, g, band_hz, bounds.shift)
    base = _base(structure, variants, sample_rate_hz, delay_samples)
    best_i = _largest_gain(replace(base, structure="I"), variants, bounds)
    found: list[Controller] = []
    tried = 0
    note = ""
    if structure == "I":
        found = [best_i] if best_i else []
        tried = 1
    elif structure == "I+notch":
        current = best_i
        tried = 1
        notches: list[Notch] = []
        while current is not None and len(notches) < max_notches:
            mode = _binding_mode(current, variants, [n.frequency_hz for n in notches])
            if mode is None:
                break
            options = []
            shapes = (
                [(w, d) for w in NOTCH_WIDTHS for d in NOTCH_DEPTHS_DB]
                if not notches
                else list(LATER_NOTCHES)
            )
            for width, depth in shapes:
                shape = replace(base, notches=(*notches, Notch(mode, width, depth)))
                tried += 1
                got = _largest_gain(shape, variants, bounds)
                if got is not None:
                    options.append(got)
            if not options:
                break
            better = max(options, key=lambda c: _crossover(c, variants))
            if _crossover(better, variants) <= _crossover(current, variants) * 1.01:
                break
            current = better
            notches = list(better.notches)
        found = [current] if current is not None and current.notches else []
    elif structure in ("IRC", "PPF"):
        found, tried, note = _search(structure, base, variants, bounds)
    else:
        for shape in _candidates(structure, base, variants, bounds, best_i):
            tried += 1
            got = _largest_gain(shape, variants, bounds)
            if got is not None:
                found.append(got)
    if not found:
        low = base.scaled(1e-6)
        _, worst, label = evaluate(low, variants, bounds)
        message = (
            f"no {structure} controller meets GM >= {given.gain_margin_db:g} dB, PM >= "
            f"{given.phase_margin_deg:g} deg, MM >= {given.modulus_margin:g} with modes "
            f"shifted +-{bounds.shift:.0%} ({tried} candidates); at the smallest gain: "
            f"{worst.margins_text()} ({label})"
        )
        raise TuningError(message)
    best = max(found, key=lambda c: _crossover(c, variants))
    nominal, worst, label = evaluate(best, variants, bounds)
    return Design(best, nominal, worst, label, given, tried, binding(best, variants, bounds), note)


def _crossover(controller: Controller, variants: PlantVariants) -> float:
    value = _figures(controller, variants, variants.nominal, 1.0).crossover_hz
    return value if math.isfinite(value) else 0.0


def check_controller(
    controller: Controller, variants: PlantVariants, bounds: DesignBounds
) -> Design:
    """A given controller's figures; refused (TuningError, with its margins) where it does
    not meet ``bounds`` on every variant."""
    nominal, worst, label = evaluate(controller, variants, bounds)
    if not worst.meets(bounds.gain_margin_db, bounds.phase_margin_deg, bounds.modulus_margin):
        message = (
            f"controller refused: {worst.margins_text()} ({label}), needs GM >= "
            f"{bounds.gain_margin_db:g} dB, PM >= {bounds.phase_margin_deg:g} deg, MM >= "
            f"{bounds.modulus_margin:g}"
        )
        raise TuningError(message)
    return Design(
        controller, nominal, worst, label, bounds, 1, binding(controller, variants, bounds)
    )

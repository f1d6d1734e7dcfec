"""The search over a damping loop's shape: a grid, then a pattern search that widens.

A shape is a few positive parameters (IRC: feedthrough and corner; PPF: frequency, damping
and gain), each with a first grid and hard limits. The score of a shape is the crossover of
the largest tracking gain that meets the margins (0 where none does). From the grid's best
the search steps each parameter up and down by the grid's own ratio, moving to any better
neighbour, so that it walks past the grid wherever the best lies on an edge; where no
neighbour is better the steps halve, down to :data:`SEARCH_RESOLUTION`. The optimum found is
then inside the region searched (a better neighbour was looked for on every side at the
final step) or on a hard limit, which :meth:`SearchResult.text` names.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = [
    "IRC_PARAMETERS",
    "PPF_PARAMETERS",
    "SEARCH_RESOLUTION",
    "Parameter",
    "SearchResult",
    "pattern_search",
]

SEARCH_RESOLUTION = 0.02  # relative step at which the pattern search stops


@dataclass(frozen=True)
class Parameter:
    """A shape parameter of a damping loop: its first grid (ascending) and hard limits."""

    name: str
    grid: tuple[float, ...]
    low: float
    high: float


IRC_PARAMETERS = (
    Parameter("|D|/|P(0)|", (2.5, 3.5, 5.0, 7.0), 1.05, 50.0),
    Parameter("Gamma |D|/w1", (0.05, 0.15, 0.4, 1.0), 0.003, 10.0),
)
PPF_PARAMETERS = (
    Parameter("w_f/w1", (0.7, 1.0, 1.4), 0.2, 5.0),
    Parameter("zeta_f", (0.1, 0.3, 0.6), 0.01, 0.95),
    Parameter("g |P(0)|", (0.3, 0.6, 0.9), 0.01, 0.99),
)


@dataclass(frozen=True)
class SearchResult:
    """The best shape, its score, and what was searched."""

    parameters: tuple[Parameter, ...]
    best: tuple[float, ...]
    score: float
    evaluated: int
    spans: tuple[tuple[float, float], ...]  # per parameter: the least and largest tried

    def on_limits(self) -> list[str]:
        """The hard limits the optimum sits on, named."""
        return [
            f"the {'lower' if v <= p.low else 'upper'} bound {v:g} of {p.name}"
            for p, v in zip(self.parameters, self.best, strict=True)
            if v <= p.low or v >= p.high
        ]

    def text(self) -> str:
        """``the optimum (...) is inside the searched region (...)`` or ``sits on ...``."""
        values = ", ".join(
            f"{p.name} {v:.3g}" for p, v in zip(self.parameters, self.best, strict=True)
        )
        edges = self.on_limits()
        spans = ", ".join(
            f"{p.name} {lo:.3g}..{hi:.3g}"
            for p, (lo, hi) in zip(self.parameters, self.spans, strict=True)
        )
        where = (
            "sits on " + " and ".join(edges)
            if edges
            else f"is inside the searched region ({spans}) at {SEARCH_RESOLUTION:.0%} steps"
        )
        return f"the optimum ({values}) {where}; {self.evaluated} shapes"


def pattern_search(
    parameters: Sequence[Parameter], score: Callable[[Sequence[float]], float]
) -> SearchResult:
    """The shape of the highest ``score`` (see the module); each shape is scored once."""
    cache: dict[tuple[float, ...], float] = {}

    def value(x: Sequence[float]) -> float:
        key = tuple(round(math.log(v), 9) for v in x)
        if key not in cache:
            cache[key] = score(x)
        return cache[key]

    grid = [tuple(x) for x in itertools.product(*(p.grid for p in parameters))]
    best = list(max(grid, key=value))
    steps = [math.log(p.grid[1] / p.grid[0]) for p in parameters]
    while value(best) > 0 and max(steps) > math.log(1 + SEARCH_RESOLUTION):
        moved = False
        for i, p in enumerate(parameters):
            for direction in (1, -1):
                trial = list(best)
                trial[i] = min(max(best[i] * math.exp(direction * steps[i]), p.low), p.high)
                if trial[i] != best[i] and value(trial) > value(best):
                    best, moved = trial, True
                    break
        if not moved:
            steps = [step / 2 for step in steps]
    spans = tuple(
        (math.exp(min(k[i] for k in cache)), math.exp(max(k[i] for k in cache)))
        for i in range(len(parameters))
    )
    return SearchResult(tuple(parameters), tuple(best), value(best), len(cache), spans)

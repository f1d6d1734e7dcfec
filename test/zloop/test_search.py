"""The damping loops' shape search finds an optimum off its first grid, and says when the
optimum is on a hard limit instead."""

from __future__ import annotations

import math

import pytest

from tube_modal_ros.zloop.search import SEARCH_RESOLUTION, Parameter, pattern_search


def _peak(at: tuple[float, float]):  # type: ignore[no-untyped-def]
    """A positive score with its maximum at ``at`` (log-quadratic)."""

    def score(x) -> float:  # type: ignore[no-untyped-def]
        return math.exp(-sum((math.log(v / a)) ** 2 for v, a in zip(x, at, strict=True)))

    return score


def test_an_optimum_beyond_the_grid_is_walked_to_and_is_inside() -> None:
    parameters = (Parameter("a", (1.0, 2.0, 4.0), 0.01, 1e3), Parameter("b", (0.1, 0.3), 1e-3, 10))
    result = pattern_search(parameters, _peak((37.0, 0.02)))
    assert result.best[0] == pytest.approx(37.0, rel=2 * SEARCH_RESOLUTION)
    assert result.best[1] == pytest.approx(0.02, rel=2 * SEARCH_RESOLUTION)
    assert "is inside the searched region" in result.text()
    low, high = result.spans[0]
    assert low < result.best[0] < high  # a neighbour was tried on either side


def test_an_optimum_past_a_hard_limit_is_named() -> None:
    parameters = (Parameter("zeta", (0.1, 0.3, 0.6), 0.01, 0.95),)
    result = pattern_search(parameters, _peak((3.0,)))
    assert result.best == (0.95,)
    assert "sits on the upper bound 0.95 of zeta" in result.text()

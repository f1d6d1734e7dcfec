"""The realistic bench of the demo and its measurement, shared by the z-loop tests."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import pytest

from tube_modal_ros.devices.bench import Bench, BenchTruth
from tube_modal_ros.physics.scanner import Scanner
from tube_modal_ros.zloop.study import Measurement, identify


def realistic_bench(spread_seed: int = 0, sensor_seed: int = 0, **sensor: float) -> Bench:
    """The demo's bench (axisymmetric truth, spread, phase mismatch, noise) for other seeds."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scanner = Scanner.pt130()
        truth = BenchTruth(spread_seed=spread_seed, sensor_seed=sensor_seed, sensor=sensor)
        return truth.bench(scanner, truth.model(scanner))


@pytest.fixture(scope="session")
def make_bench() -> Callable[..., Bench]:
    """The realistic bench for other seeds (and sensor settings)."""
    return realistic_bench


@pytest.fixture(scope="module")
def bench() -> Bench:
    return realistic_bench()


@pytest.fixture(scope="module")
def measurement(bench: Bench) -> Measurement:
    return identify(bench)

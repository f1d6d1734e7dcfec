"""Shared fixtures: a launch-free DDS graph on a private loopback domain."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("TUBE_MODAL_RUNTIME", "dds")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # Workers share the cores: a BLAS pool per worker would spin against the other's.
    for _pool in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_pool, "1")


_LAST_WORDS = pytest.StashKey[object]()


@pytest.hookimpl(trylast=True)
def pytest_configure(config: pytest.Config) -> None:
    """With ``TUBE_MODAL_CRASH_DIR``, a worker that dies of a fatal signal (or is sent
    SIGTERM) leaves every thread's stack in ``<dir>/<worker>.txt``: pytest-xdist reports a
    dead worker only as "node down", and tools/test.sh prints these files at the end."""
    folder = os.environ.get("TUBE_MODAL_CRASH_DIR")
    if not folder:
        return
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    last_words = (Path(folder) / f"{worker}-{os.getpid()}.txt").open("w")
    config.stash[_LAST_WORDS] = last_words
    faulthandler.enable(file=last_words, all_threads=True)
    faulthandler.register(signal.SIGTERM, file=last_words, all_threads=True, chain=True)


# Whole folders or modules that are slow or need more than Python: marked here, once.
_MARKS = {
    "ros2": ("ros2", "slow"),
    "test_faults.py": ("faults", "slow"),
    "test_processes.py": ("slow",),
    "test_demo.py": ("slow",),
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        parts = Path(str(item.fspath)).relative_to(ROOT / "test").parts
        for part in parts:
            for name in _MARKS.get(part, ()):
                item.add_marker(name)
        if "ros2" in parts:  # one worker of pytest -n per distribution runs its tests
            jazzy = "[jazzy]" in item.name or "[jazzy-" in item.name
            item.add_marker(pytest.mark.xdist_group("ros2-jazzy" if jazzy else "ros2-humble"))


@pytest.fixture
def graph() -> Iterator[object]:
    """Single-threaded test graph on a private domain."""
    from tube_modal_ros.runtime.testing import TestGraph

    with TestGraph() as g:
        yield g


@pytest.fixture
def graph_mt() -> Iterator[object]:
    """Multi-threaded (4 workers) test graph on a private domain."""
    from tube_modal_ros.runtime.testing import TestGraph

    with TestGraph(threads=4) as g:
        yield g


@pytest.fixture
def python() -> str:
    """The interpreter running the tests, for child processes."""
    return sys.executable

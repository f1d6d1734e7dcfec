"""Shared fixtures: a launch-free DDS graph on a private loopback domain."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("TUBE_MODAL_RUNTIME", "dds")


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

"""The bench the z-loop verbs (``loop``, ``scan``, ``loop-report``) work on: a parameter
file's bench, identified as the suite identifies it, and its drives."""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

import numpy as np

from ..errors import ConfigError

DRIVES = ("uniform", "modal (paper)", "modal (stroke)")
DRIVE_NAMES = {"uniform": "uniform", "paper": "modal (paper)", "stroke": "modal (stroke)"}


@dataclasses.dataclass
class LoopBench:
    """A scanner's bench as its parameter file describes it, and its measurement."""

    name: str
    bench: Any
    nominal: Any
    measurement: Any
    drives: dict[str, Any]


def load_bench(params_file: str | None, sensor_bandwidth_hz: float | None = None) -> LoopBench:
    """The bench the suite's nodes would simulate with ``params_file`` (the plant_sim,
    amplifier and sensor parameters), identified as the suite identifies it."""
    from ..config import default_config
    from ..devices.bench import truth_from_file
    from ..physics.models import modal_model
    from ..physics.scanner import Scanner
    from ..zloop.study import identify, retuned_drives

    path = params_file or str(default_config("pt130"))
    scanner = Scanner.from_file(path)
    truth = truth_from_file(path)
    if sensor_bandwidth_hz is not None:
        truth = dataclasses.replace(truth, sensor={"bandwidth_hz": float(sensor_bandwidth_hz)})
    bench = truth.bench(scanner, truth.model(scanner))
    measurement = identify(bench)
    return LoopBench(
        scanner.name,
        bench,
        modal_model(scanner, n_modes=30, channels=True),
        measurement,
        retuned_drives(measurement),
    )


def drive_of(name: str) -> str:
    if name not in DRIVE_NAMES:
        message = f"drive {name!r} is not one of {', '.join(DRIVE_NAMES)}"
        raise ConfigError(message)
    return DRIVE_NAMES[name]


def design_for(setup: LoopBench, drive: str, structure: str, delay: int = 1) -> Any:
    from ..zloop.design import design_controller

    m = setup.measurement
    return design_controller(
        m.fit,
        setup.drives[drive],
        m.band_hz,
        structure,
        sample_rate_hz=setup.bench.sample_rate_hz,
        delay_samples=delay,
    )


def static_gain(setup: LoopBench, gains: Any) -> float:
    """Identified static gain (m/V) of the drive, at the lowest measured line."""
    m = setup.measurement
    return float((np.asarray(gains) @ m.fit.frequency_response([m.band_hz[0]])[0]).real[0])


def add_loop_arguments(parser: argparse.ArgumentParser) -> None:
    """What ``loop`` and ``scan`` both take: the bench's file, the structure, the drive."""
    from ..zloop.controller import STRUCTURES

    parser.add_argument("--params-file", help="ROS 2 parameter file (default: pt130)")
    parser.add_argument("--structure", choices=STRUCTURES, default="I+notch")
    parser.add_argument(
        "--drive",
        choices=list(DRIVE_NAMES),
        default="stroke",
        help="section gains: uniform, or retuned for mode 2 (paper, stroke)",
    )
    parser.add_argument("--json", action="store_true", help="machine-readable output")

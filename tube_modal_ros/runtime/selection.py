"""Which middleware runs the nodes: ``rclpy`` where importable, else Cyclone DDS.

``TUBE_MODAL_RUNTIME=dds`` or ``=rclpy`` forces the choice; any other value is an error.
"""

from __future__ import annotations

import importlib.util
import os

from ..errors import ConfigError

__all__ = ["RUNTIMES", "runtime_name"]

RUNTIMES = ("dds", "rclpy")


def runtime_name() -> str:
    """``"rclpy"`` or ``"dds"``."""
    chosen = os.environ.get("TUBE_MODAL_RUNTIME", "").strip().lower()
    if chosen:
        if chosen not in RUNTIMES:
            message = f"TUBE_MODAL_RUNTIME={chosen!r} is not one of {', '.join(RUNTIMES)}"
            raise ConfigError(message)
        return chosen
    return "rclpy" if importlib.util.find_spec("rclpy") is not None else "dds"

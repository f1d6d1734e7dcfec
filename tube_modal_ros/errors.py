"""Errors of tube_modal_ros: one base class and one subclass per area."""

from __future__ import annotations

__all__ = [
    "BagError",
    "ConfigError",
    "DeviceError",
    "IdentificationError",
    "InterfaceError",
    "ModelError",
    "ParameterError",
    "ServiceTimeoutError",
    "TubeModalError",
    "TuningError",
]


class TubeModalError(Exception):
    """Base class of every error raised on purpose by tube_modal_ros."""


class ConfigError(TubeModalError):
    """A scanner or node configuration value is missing, malformed or out of range."""


class ModelError(TubeModalError):
    """A model cannot be built or solved for the given description."""


class DeviceError(TubeModalError):
    """A simulated device got a signal it cannot take (non-finite, wrong shape, a gap)."""


class IdentificationError(TubeModalError):
    """Excitation or frequency-response estimation got unusable input."""


class TuningError(TubeModalError):
    """A gain optimisation or load study is ill-posed."""


class InterfaceError(TubeModalError):
    """A message, service or middleware operation failed."""


class ParameterError(InterfaceError):
    """A node parameter was given a value of the wrong type or outside its range."""


class ServiceTimeoutError(InterfaceError, TimeoutError):
    """A service did not answer (or did not appear) within the allowed time."""


class CancelledError(TubeModalError):
    """Long work (a retune, a sweep, a scan) was cancelled on request."""


class BagError(TubeModalError):
    """A rosbag2 file cannot be written, read or does not hold what was asked for."""

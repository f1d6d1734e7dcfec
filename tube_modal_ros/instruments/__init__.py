"""Instruments under the device nodes: the interface (:mod:`.base`), the NI-DAQmx driver on
the real ``nidaqmx`` client (:mod:`.nidaqmx_driver`) and the virtual NI device that serves
NI's gRPC protocol over the bench (:mod:`.virtual_nidaqmx`)."""

from .base import (
    Capabilities,
    DeviceLostError,
    DiscontinuityError,
    Instrument,
    InstrumentError,
    OverrunError,
    SettingRefusedError,
    Settings,
    UnderrunError,
)

__all__ = [
    "Capabilities",
    "DeviceLostError",
    "DiscontinuityError",
    "Instrument",
    "InstrumentError",
    "OverrunError",
    "SettingRefusedError",
    "Settings",
    "UnderrunError",
]

"""Conversions between messages and the core's objects, with the checks every node applies.

Only this module and the nodes know message classes. ``block_samples`` validates a
``SignalBlock`` (channel count, a whole number of samples per channel, finite data, the
expected sample rate) before anything reaches a device.
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..arrays import Array
from ..devices.streams import all_finite
from ..errors import InterfaceError
from ..identification.frf import FrequencyResponse
from ..physics.modal import ModalModel
from ..runtime.interfaces import RUNTIME, builtin_interfaces, diagnostic_msgs, msg

__all__ = [
    "block_samples",
    "diagnostics",
    "float64_array",
    "frequency_response_from_msg",
    "frequency_response_to_msg",
    "modal_summary",
    "signal_block",
    "stamp",
]


def float64_array(values: Any) -> Any:
    """A ``float64[]`` field value in the form the runtime takes fastest (same bytes).

    rosidl's setters accept an ``array.array('d')`` without a check per element (a list or an
    ndarray is checked value by value); the DDS runtime writes an ndarray in one copy.
    """
    data = np.ascontiguousarray(values, dtype=np.float64).ravel()
    if RUNTIME == "rclpy":
        out = array.array("d")
        out.frombytes(data.tobytes())
        return out
    return data


def stamp(first_sample: int, sample_rate_hz: float) -> Any:
    """``builtin_interfaces/Time`` of a sample index in simulated time."""
    nanoseconds = round(first_sample * 1e9 / sample_rate_hz)
    sec, nanosec = divmod(nanoseconds, 1_000_000_000)
    return builtin_interfaces.Time(sec=int(sec), nanosec=int(nanosec))


def signal_block(
    first_sample: int,
    samples: Array,
    sample_rate_hz: float,
    *,
    names: Sequence[str] = (),
    unit: str = "V",
    sweep_id: int = 0,
    frame_id: str = "",
) -> Any:
    """A ``SignalBlock`` from sample-major samples (n, channels) or one channel (n,)."""
    data = np.asarray(samples, dtype=float)
    if data.ndim == 1:
        data = data[:, None]
    header = msg.SignalBlock().header
    header.stamp = stamp(first_sample, sample_rate_hz)
    header.frame_id = frame_id
    return msg.SignalBlock(
        header=header,
        sweep_id=int(sweep_id),
        first_sample=int(first_sample),
        sample_rate=float(sample_rate_hz),
        channels=int(data.shape[1]),
        channel_names=list(names),
        unit=unit,
        data=float64_array(data),
    )


MAX_BLOCK_SAMPLES = 1_000_000
"""Default largest block a node takes, in samples per channel (``max_block_samples``)."""

# builtin_interfaces/Time.sec is an int32: the stamp of the last sample must fit.
_MAX_STAMP_S = 2**31 - 1


def block_samples(
    block: Any,
    channels: int,
    sample_rate_hz: float,
    max_samples: int = MAX_BLOCK_SAMPLES,
) -> Array:
    """Validated samples of a ``SignalBlock``, sample-major (n, channels).

    Raises
    ------
    InterfaceError
        Wrong channel count, an empty block, a partial sample, more than ``max_samples``
        samples per channel, another sample rate, a sample index whose time stamp would not
        fit ``builtin_interfaces/Time``, or non-finite data; the message names the value.
    """
    if block.channels != channels:
        message = f"block has {block.channels} channels, expected {channels}"
        raise InterfaceError(message)
    count = len(block.data)
    if count == 0:
        message = "block holds no samples"
        raise InterfaceError(message)
    if channels < 1 or count % channels:
        message = f"len(data) = {count} is not a multiple of channels = {block.channels}"
        raise InterfaceError(message)
    if count // channels > max_samples:
        message = (
            f"block of {count // channels} samples per channel is larger than "
            f"max_block_samples = {max_samples}"
        )
        raise InterfaceError(message)
    if not math.isclose(block.sample_rate, sample_rate_hz, rel_tol=1e-12):
        message = f"block sample_rate {block.sample_rate} Hz, expected {sample_rate_hz} Hz"
        raise InterfaceError(message)
    last = int(block.first_sample) + count // channels
    if last / sample_rate_hz > _MAX_STAMP_S:
        message = (
            f"first_sample {block.first_sample} is beyond the last time stamp "
            f"({_MAX_STAMP_S} s at {sample_rate_hz:g} Hz)"
        )
        raise InterfaceError(message)
    data = np.asarray(block.data, dtype=float).reshape(-1, channels)
    if not all_finite(data):
        bad = int(np.nonzero(~np.isfinite(data).all(axis=1))[0][0])
        message = f"block sample {block.first_sample + bad} holds NaN or Inf"
        raise InterfaceError(message)
    return data


def frequency_response_to_msg(
    response: FrequencyResponse, sweep_id: int, frame_id: str = "", stamp: Any = None
) -> Any:
    """``FrequencyResponse`` message of output 0 (NaN where an input was not excited);
    ``stamp``: when the estimate was made."""
    header = msg.FrequencyResponse().header
    header.frame_id = frame_id
    if stamp is not None:
        header.stamp = stamp
    h = response.h[0]
    return msg.FrequencyResponse(
        header=header,
        sweep_id=int(sweep_id),
        frequency=float64_array(response.frequency_hz),
        inputs=list(response.inputs),
        output=response.outputs[0],
        real=float64_array(h.real),
        imag=float64_array(h.imag),
        coherence=float64_array(response.coherence[0]),
        noise=float64_array(response.noise[0] if response.noise is not None else np.zeros(0)),
        unit=response.unit,
    )


def frequency_response_from_msg(message: Any) -> FrequencyResponse:
    """The core object of a ``FrequencyResponse`` message."""
    f = np.asarray(message.frequency, dtype=float)
    n_in = len(message.inputs)
    shape = (n_in, f.size)
    expected = n_in * f.size
    sizes = {"real": len(message.real), "imag": len(message.imag)}
    sizes["coherence"] = len(message.coherence)
    if len(message.noise):
        sizes["noise"] = len(message.noise)
    wrong = {name: size for name, size in sizes.items() if size != expected}
    if n_in == 0 or f.size == 0 or wrong:
        text = (
            f"frequency response of {n_in} inputs x {f.size} lines needs {expected} values "
            f"in real, imag and coherence (and noise, if given); got {sizes}"
        )
        raise InterfaceError(text)
    if not (np.isfinite(f).all() and np.all(f > 0) and np.all(np.diff(f) > 0)):
        text = "frequency response lines must be finite, > 0 Hz and increasing"
        raise InterfaceError(text)
    h = (np.asarray(message.real) + 1j * np.asarray(message.imag)).reshape(shape)
    coherence = np.asarray(message.coherence, dtype=float).reshape(shape)
    noise = None
    if len(message.noise):
        noise = np.asarray(message.noise, dtype=float).reshape(shape)[None]
        if np.any(noise[np.isfinite(noise)] < 0):
            text = "frequency response noise must be >= 0 (NaN where unknown)"
            raise InterfaceError(text)
    return FrequencyResponse(
        frequency_hz=f,
        h=h[None],
        coherence=coherence[None],
        inputs=tuple(message.inputs),
        outputs=(message.output or "output",),
        unit=message.unit or "m/V",
        noise=noise,
    )


def modal_summary(model: ModalModel, frame_id: str = "", stamp: Any = None) -> Any:
    """``ModalSummary`` of a modal model; ``stamp``: when the model was built."""
    header = msg.ModalSummary().header
    header.frame_id = frame_id
    if stamp is not None:
        header.stamp = stamp
    masses = model.modal_mass_kg if model.modal_mass_kg is not None else np.zeros(0)
    return msg.ModalSummary(
        header=header,
        natural_frequency=model.natural_frequency_hz.tolist(),
        damping_ratio=np.asarray(model.damping_ratio).tolist(),
        modal_mass=masses.tolist(),
        character=list(model.character),
        model=model.method,
    )


def diagnostics(
    name: str,
    hardware_id: str,
    level: int,
    message: str,
    values: dict[str, Any],
    stamp: Any = None,
) -> Any:
    """A ``DiagnosticArray`` with one status (level 0 OK, 1 WARN, 2 ERROR), stamped."""
    # ``byte`` fields are bytes under rosidl and integers in the DDS classes.
    level_value: Any = bytes([level]) if RUNTIME == "rclpy" else level
    status = diagnostic_msgs.DiagnosticStatus(
        level=level_value,
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[diagnostic_msgs.KeyValue(key=k, value=str(v)) for k, v in values.items()],
    )
    array = diagnostic_msgs.DiagnosticArray(status=[status])
    if stamp is not None:
        array.header.stamp = stamp
    return array

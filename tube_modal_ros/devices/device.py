"""The one interface of every streaming device: amplifier, plant, sensor, and chains of them.

A device takes blocks of samples in one layout, sample-major ``(n, inputs)`` as a
``SignalBlock`` carries them, and returns ``(n, outputs)``; one verb,
:meth:`Device.process`, streams a block. Every device keeps its state across blocks, so any
split of a signal into blocks gives the same output as one call, and refuses (changing
nothing) a block whose ``first_sample`` does not continue the stream, a block of the wrong
width or one with a non-finite sample. :meth:`Device.reset` starts a new stream at rest.
:meth:`Device.frequency_response` is the small-signal response of the discrete system the
device runs, ``h[output, input, frequency]``, the layout of the modal model's response.

:class:`Chain` runs devices one after another (outputs of one are the inputs of the next);
its response is the product of theirs. A controller that closes a loop sample by sample and
a driver of real hardware stand behind the same interface.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import Array, Complex
from ..errors import DeviceError
from .streams import SampleCounter, check_finite

__all__ = ["Chain", "Device"]


class Device(ABC):
    """A sampled device with named inputs and outputs at one sample rate.

    Parameters
    ----------
    name
        Name used in errors (``"amplifier: ..."``).
    sample_rate_hz
        Sample rate of inputs and outputs.
    input_names, output_names
        One name per input and per output column.
    """

    def __init__(
        self,
        name: str,
        sample_rate_hz: float,
        input_names: Sequence[str],
        output_names: Sequence[str],
    ) -> None:
        self.name = name
        self.sample_rate_hz = float(sample_rate_hz)
        self.input_names = tuple(input_names)
        self.output_names = tuple(output_names)
        self._counter = SampleCounter(name)

    @property
    def n_inputs(self) -> int:
        """Columns of an input block."""
        return len(self.input_names)

    @property
    def n_outputs(self) -> int:
        """Columns of an output block."""
        return len(self.output_names)

    @property
    def next_sample(self) -> int | None:
        """Index the next block must start at (``None`` after a reset)."""
        return self._counter.next_sample

    def samples(self, samples: ArrayLike, first_sample: int = 0) -> Array:
        """``samples`` as a checked float block ``(n, inputs)``; a 1-D array is one input."""
        block = np.asarray(samples, dtype=float)
        if block.ndim == 1 and self.n_inputs == 1:
            block = block[:, None]
        if block.ndim != 2 or block.shape[1] != self.n_inputs:
            message = (
                f"{self.name}: expected samples of shape (n, {self.n_inputs}), got {block.shape}"
            )
            raise DeviceError(message)
        check_finite(block.T, first_sample, self.name, self.input_names)
        return block

    def process(self, first_sample: int, samples: ArrayLike) -> Array:
        """Stream one block ``(n, inputs)`` from ``first_sample``; returns ``(n, outputs)``."""
        x = self.samples(samples, first_sample)
        count = x.shape[0]
        self._counter.check(first_sample, count)
        y = self._process(x)
        self._counter.advance(first_sample, count)
        return y

    def reset(self) -> None:
        """Start a new stream at rest; any index is accepted next."""
        self._counter.reset()
        self._reset()

    @abstractmethod
    def _process(self, x: Array) -> Array:
        """The device itself on a checked block ``(n, inputs)``."""

    @abstractmethod
    def _reset(self) -> None:
        """Put the state at rest."""

    @abstractmethod
    def frequency_response(self, frequency_hz: ArrayLike) -> Complex:
        """Small-signal response ``h[output, input, frequency]``."""


class Chain(Device):
    """Devices in series at one sample rate; the block after each is kept in :attr:`last`."""

    def __init__(self, name: str, devices: Sequence[Device]) -> None:
        if not devices:
            message = f"{name}: a chain needs at least one device"
            raise DeviceError(message)
        for before, after in itertools.pairwise(devices):
            if before.n_outputs != after.n_inputs:
                message = (
                    f"{name}: {before.name} has {before.n_outputs} outputs but {after.name} "
                    f"takes {after.n_inputs} inputs"
                )
                raise DeviceError(message)
            if before.sample_rate_hz != after.sample_rate_hz:
                message = (
                    f"{name}: {before.name} runs at {before.sample_rate_hz:g} Hz but "
                    f"{after.name} at {after.sample_rate_hz:g} Hz"
                )
                raise DeviceError(message)
        first, final = devices[0], devices[-1]
        super().__init__(name, first.sample_rate_hz, first.input_names, final.output_names)
        self.devices = tuple(devices)
        self.last: tuple[Array, ...] = ()

    def process(self, first_sample: int, samples: ArrayLike) -> Array:
        """Stream one block through every device; a refused block changes none of them."""
        x = self.samples(samples, first_sample)
        self._counter.check(first_sample, x.shape[0])
        for device in self.devices:  # every part continues its stream, or none runs
            device._counter.check(first_sample, x.shape[0])
        outputs = []
        for device in self.devices:
            x = device.process(first_sample, x)
            outputs.append(x)
        self.last = tuple(outputs)
        self._counter.advance(first_sample, outputs[0].shape[0])
        return x

    def _process(self, x: Array) -> Array:  # pragma: no cover - process is overridden
        raise NotImplementedError

    def _reset(self) -> None:
        for device in self.devices:
            device.reset()
        self.last = ()

    def frequency_response(self, frequency_hz: ArrayLike) -> Complex:
        """Product of the devices' responses, ``h[output, input, frequency]``."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        h = self.devices[0].frequency_response(f)
        for device in self.devices[1:]:
            h = np.einsum("ijf,jkf->ikf", device.frequency_response(f), h)
        return h

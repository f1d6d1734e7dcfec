"""One identification sweep as a flow-controlled exchange of blocks (no messages here).

The session hands out drive blocks of the excitation, at most ``in_flight`` ahead of the
measurements, takes the measurement blocks back (which must continue the stream exactly)
and, once the whole excitation is measured, estimates the frequency response. A node only
converts messages to these calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..arrays import Array
from ..errors import IdentificationError
from .excitation import Excitation
from .frf import FrequencyResponse
from .kinds import kind

__all__ = ["SweepSession"]


@dataclass
class SweepSession:
    """State of one sweep.

    Parameters
    ----------
    sweep_id
        Id of the sweep (> 0).
    excitation
        What to play.
    block_samples
        Samples per drive block.
    in_flight
        Blocks sent ahead of the measurements.
    inputs
        Names of the driven inputs.
    """

    sweep_id: int
    excitation: Excitation
    block_samples: int = 1000
    in_flight: int = 4
    inputs: tuple[str, ...] = ()
    sent: int = 0
    measured: int = 0
    _output: Array = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        if self.block_samples < 1 or self.in_flight < 1:
            message = "block_samples and in_flight must be >= 1"
            raise IdentificationError(message)
        self._output = np.zeros(self.excitation.total_samples)

    @property
    def total_samples(self) -> int:
        """Samples of the whole sweep."""
        return self.excitation.total_samples

    @property
    def progress(self) -> float:
        """Measured fraction of the sweep."""
        return self.measured / self.total_samples

    @property
    def done(self) -> bool:
        """True once every sample has been measured."""
        return self.measured >= self.total_samples

    def next_blocks(self) -> list[tuple[int, Array]]:
        """Drive blocks (first_sample, samples (channels, n)) allowed now by flow control."""
        blocks = []
        limit = self.measured + self.in_flight * self.block_samples
        while self.sent < self.total_samples and self.sent < limit:
            count = min(self.block_samples, self.total_samples - self.sent)
            blocks.append((self.sent, self.excitation.samples(self.sent, count)))
            self.sent += count
        return blocks

    def accept(self, first_sample: int, samples: Array) -> None:
        """Take one measurement block; refuse a gap, an overlap or samples not yet sent."""
        values = np.asarray(samples, dtype=float).reshape(-1)
        if first_sample != self.measured:
            kind = "gap" if first_sample > self.measured else "overlap"
            message = (
                f"sweep {self.sweep_id}: measurement {kind}: expected first_sample "
                f"{self.measured}, got {first_sample}"
            )
            raise IdentificationError(message)
        if first_sample + values.size > self.sent:
            message = (
                f"sweep {self.sweep_id}: measurement reaches sample "
                f"{first_sample + values.size}, beyond the {self.sent} sent"
            )
            raise IdentificationError(message)
        self._output[first_sample : first_sample + values.size] = values
        self.measured += values.size

    def result(self) -> FrequencyResponse:
        """The estimate, once :attr:`done`."""
        if not self.done:
            message = f"sweep {self.sweep_id} is not complete ({self.progress:.0%})"
            raise IdentificationError(message)
        entry = kind(self.excitation.kind)
        return entry.estimate(self.excitation, self._output, self.inputs or None)

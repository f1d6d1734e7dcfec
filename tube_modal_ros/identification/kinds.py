"""The excitation table: each kind's generator, estimator and offline rebuild in one place.

The sweep node, the sweep session and the bag analysis look a kind up here by the name a
``SweepStatus`` carries (:func:`kind`); adding an excitation is one :class:`ExcitationKind`
entry in :data:`KINDS` plus its generator and estimator.

============== ======= ==========================================================
kind           swept   what it is
============== ======= ==========================================================
multisine      yes     every bin of the band, interleaved across the channels
odd_multisine  yes     odd bins only, one random odd bin per group left free:
                       estimates odd and even nonlinear distortion as it measures
chirp          yes     one periodic chirp per channel in turn (Welch H1)
stepped_sine   no      sine steps on one channel (built in code, not by the node)
============== ======= ==========================================================
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from ..arrays import Array
from ..errors import IdentificationError
from .excitation import Excitation, chirp, multisine, odd_multisine
from .frf import FrequencyResponse, chirp_response, per_line, stepped_sine_response

__all__ = ["KINDS", "SWEPT", "ExcitationKind", "SweepSettings", "kind"]


@dataclass(frozen=True)
class SweepSettings:
    """What a sweep request and the node's parameters fix, for any kind."""

    channels: int
    sample_rate_hz: float
    frequency_min_hz: float
    frequency_max_hz: float
    resolution_hz: float
    amplitude_v: float
    periods: int
    transient_periods: int
    seed: int = 0


@dataclass(frozen=True)
class ExcitationKind:
    """One kind of excitation.

    Attributes
    ----------
    name
        The name sweeps, parameters and ``SweepStatus.excitation`` use.
    description
        One line for parameter descriptions and errors.
    estimate
        The estimator: excitation and measured output ``(samples,)`` -> response.
    generate
        The excitation for a sweep's settings; ``None`` for kinds the node does not sweep.
    rebuild
        The excitation of a recorded sweep from its layout and recorded drive
        ``(channels, samples)``; ``None`` where a bag cannot be analysed offline.
    """

    name: str
    description: str
    estimate: Callable[[Excitation, Array, Sequence[str] | None], FrequencyResponse]
    generate: Callable[[SweepSettings], Excitation] | None = None
    rebuild: Callable[[int, int, Array, float, str], Excitation] | None = None


class _Band(TypedDict):
    sample_rate_hz: float
    frequency_min_hz: float
    frequency_max_hz: float
    resolution_hz: float


def _band(settings: SweepSettings) -> _Band:
    """The keyword arguments every generator takes alike: rate, band and line spacing."""
    return {
        "sample_rate_hz": settings.sample_rate_hz,
        "frequency_min_hz": settings.frequency_min_hz,
        "frequency_max_hz": settings.frequency_max_hz,
        "resolution_hz": settings.resolution_hz,
    }


def _multisine(settings: SweepSettings) -> Excitation:
    return multisine(
        settings.channels,
        **_band(settings),
        rms_v=settings.amplitude_v,
        periods=settings.periods,
        transient_periods=settings.transient_periods,
    )


def _odd_multisine(settings: SweepSettings) -> Excitation:
    return odd_multisine(
        settings.channels,
        **_band(settings),
        rms_v=settings.amplitude_v,
        periods=settings.periods,
        transient_periods=settings.transient_periods,
        seed=settings.seed,
    )


def _chirp(settings: SweepSettings) -> Excitation:
    return chirp(
        settings.channels,
        **_band(settings),
        amplitude_v=settings.amplitude_v,
        periods=max(1, settings.periods // settings.channels),
        transient_periods=settings.transient_periods,
    )


def _periodic_rebuild(
    cycle_samples: int, transient_periods: int, drive: Array, sample_rate_hz: float, name: str
) -> Excitation:
    """A periodic multisine from its recorded drive: the bins each channel carries, and
    as detection bins those inside the excited band that no channel carries."""
    n = cycle_samples
    period = drive[:, transient_periods * n : (transient_periods + 1) * n]
    spectrum = np.abs(np.fft.rfft(period, axis=1))
    lines = tuple(np.nonzero(row > 1e-9 * row.max())[0] for row in spectrum)
    excited = np.unique(np.concatenate(lines))
    band = np.arange(excited.min(), excited.max() + 1) if excited.size else excited
    detection = np.setdiff1d(band, excited) if name == "odd_multisine" else band[:0]
    return Excitation(
        kind=name,
        sample_rate_hz=sample_rate_hz,
        period=period,
        repeats=drive.shape[1] // n,
        transient_periods=transient_periods,
        cycle_samples=n,
        lines=lines,
        detection=detection.astype(np.int64),
    )


def _per_line(
    excitation: Excitation, output: Array, inputs: Sequence[str] | None
) -> FrequencyResponse:
    return per_line(excitation, output, inputs=inputs)


def _chirp_estimate(
    excitation: Excitation, output: Array, inputs: Sequence[str] | None
) -> FrequencyResponse:
    return chirp_response(excitation, output, inputs=inputs)


def _stepped_estimate(
    excitation: Excitation, output: Array, inputs: Sequence[str] | None
) -> FrequencyResponse:
    return stepped_sine_response(excitation, output)


KINDS: dict[str, ExcitationKind] = {
    entry.name: entry
    for entry in (
        ExcitationKind(
            "multisine",
            "multisine on every bin of the band, interleaved across the channels",
            _per_line,
            _multisine,
            _periodic_rebuild,
        ),
        ExcitationKind(
            "odd_multisine",
            "random-phase odd multisine with odd and even detection bins "
            "(estimates nonlinear distortion)",
            _per_line,
            _odd_multisine,
            _periodic_rebuild,
        ),
        ExcitationKind("chirp", "periodic chirp on each channel in turn", _chirp_estimate, _chirp),
        ExcitationKind("stepped_sine", "sine steps on one channel", _stepped_estimate),
    )
}
SWEPT = tuple(name for name, entry in KINDS.items() if entry.generate is not None)
"""The kinds a sweep can ask for."""


def kind(name: str, *, swept: bool = False, offline: bool = False) -> ExcitationKind:
    """The table entry of ``name``; an :class:`IdentificationError` naming the kinds allowed
    (those a sweep can play with ``swept``, those a bag can be analysed with ``offline``)."""
    allowed = [
        entry
        for entry in KINDS.values()
        if (not swept or entry.generate is not None) and (not offline or entry.rebuild)
    ]
    for entry in allowed:
        if entry.name == name:
            return entry
    what = "a sweep plays" if swept else "offline analysis handles" if offline else "known"
    names = ", ".join(entry.name for entry in allowed)
    message = f"excitation {name!r} is not one {what}: {names}"
    raise IdentificationError(message)

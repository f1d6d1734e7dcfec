"""Modal fit of a measured frequency response: natural frequencies and damping ratios.

All inputs are fitted at once with common poles by vector fitting (Gustavsen and Semlyen,
1999) on the positive-frequency band, in its complex form: each response is modelled as

    H_j(s) = sum_n c_jn / (s - a_n) + d_j + e_j s,   s = j omega,

with complex poles a_n shared by every input. The poles are relocated iteratively (the zeros
of a weighting function sigma(s) = 1 + sum_n g_n / (s - a_n), found from one linear least
squares problem per iteration), then the residues are solved with the poles fixed. Each input
may be known at its own lines (interleaved multisines). A physical mode shows up as a pole
near j omega_k with omega_n = |a| and zeta = -Re(a) / |a|; the modes reported are the poles
that raise the fitted response most at their own frequency (the response with the pole over
the response without it), which passes over poles that a nearby zero cancels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import IdentificationError
from .frf import FrequencyResponse

__all__ = ["FittedMode", "ModalFit", "modal_fit"]

Array = NDArray[np.float64]
Complex = NDArray[np.complex128]


@dataclass(frozen=True)
class FittedMode:
    """One identified mode."""

    natural_frequency_hz: float
    damping_ratio: float
    residues: Complex  # per input, at the fitted pole, in the unit of h times rad/s
    peak: float  # largest |H| / |H without this pole| at the pole's frequency


@dataclass(frozen=True)
class ModalFit:
    """Result of :func:`modal_fit`.

    Attributes
    ----------
    modes
        The dominant modes, ascending in frequency.
    poles_rad_s
        Every fitted pole (rad/s), physical and not.
    residues
        (inputs, poles) residues, and ``direct``, ``slope`` the d_j, e_j terms.
    relative_error
        RMS relative misfit over the lines used.
    """

    modes: tuple[FittedMode, ...]
    poles_rad_s: Complex
    residues: Complex
    direct: Complex
    slope: Complex
    inputs: tuple[str, ...]
    relative_error: float

    def frequency_response(self, frequency_hz: ArrayLike) -> Complex:
        """The fitted rational model, ``h[1, inputs, n_freq]`` (valid inside the band)."""
        s = 2j * math.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        basis = 1.0 / (s[:, None] - self.poles_rad_s[None, :])
        h = self.residues @ basis.T + self.direct[:, None] + self.slope[:, None] * s[None, :]
        return h[None, :, :]

    @property
    def natural_frequency_hz(self) -> Array:
        """Frequencies of the dominant modes."""
        return np.asarray([m.natural_frequency_hz for m in self.modes])

    @property
    def damping_ratio(self) -> Array:
        """Damping ratios of the dominant modes."""
        return np.asarray([m.damping_ratio for m in self.modes])


def _data(
    response: FrequencyResponse, band_hz: tuple[float, float] | None, min_coherence: float
) -> list[tuple[Complex, Complex, Array]]:
    rows = []
    for j in range(len(response.inputs)):
        f, h, coherence = response.for_input(j)
        keep = coherence >= min_coherence
        if band_hz is not None:
            keep &= (f >= band_hz[0]) & (f <= band_hz[1])
        if keep.sum() < 4:
            message = f"input {response.inputs[j]} has {keep.sum()} usable lines (need >= 4)"
            raise IdentificationError(message)
        magnitude = np.abs(h[keep])
        floor = 1e-3 * np.median(magnitude)
        weight = 1.0 / np.maximum(magnitude, floor)
        s = np.asarray(2j * math.pi * f[keep], dtype=complex)
        rows.append((s, h[keep], np.asarray(weight, dtype=float)))
    return rows


def modal_fit(
    response: FrequencyResponse,
    n_modes: int = 2,
    *,
    poles: int = 24,
    iterations: int = 12,
    band_hz: tuple[float, float] | None = None,
    min_coherence: float = 0.9,
) -> ModalFit:
    """Fit common poles to every input of ``response`` and report its dominant modes.

    Parameters
    ----------
    n_modes
        Number of dominant modes to report.
    poles
        Complex poles of the rational model (more than the modes in the band).
    band_hz
        Lines used; default all.
    min_coherence
        Lines with a lower coherence are left out.
    """
    if n_modes < 1 or poles < n_modes:
        message = f"need 1 <= n_modes <= poles, got n_modes={n_modes}, poles={poles}"
        raise IdentificationError(message)
    data = _data(response, band_hz, min_coherence)
    f_all = np.concatenate([np.abs(s) for s, _, _ in data])
    low, high = f_all.min(), f_all.max()
    scale = high  # work with s / scale for conditioning
    start = np.linspace(low, high, poles)
    a = (-0.01 * start + 1j * start) / scale
    for _ in range(iterations):
        a = _relocate(data, a, scale)
    residues, direct, slope, error = _residues(data, a, scale)
    poles_rad_s = a * scale
    modes = []
    for n, pole in enumerate(poles_rad_s):
        frequency = abs(pole) / (2 * math.pi)
        zeta = -pole.real / abs(pole)
        if not (low / (2 * math.pi) <= frequency <= high / (2 * math.pi)) or not 0 < zeta < 0.2:
            continue
        # A resonance lifts the response at its frequency far above what the other terms
        # give there; a pole cancelled by a nearby zero does not.
        s_n = np.array([1j * abs(pole) / scale])
        basis = _basis(s_n, a)[0]
        full = residues @ basis + direct + slope * s_n[0]
        without = full - residues[:, n] * basis[n]
        peak = float(np.max(np.abs(full) / np.maximum(np.abs(without), 1e-300)))
        modes.append(FittedMode(frequency, zeta, residues[:, n] * scale, peak))
    if len(modes) < n_modes:
        message = f"found {len(modes)} resonant poles in the band, fewer than {n_modes}"
        raise IdentificationError(message)
    dominant = sorted(modes, key=lambda m: m.peak, reverse=True)[:n_modes]
    return ModalFit(
        modes=tuple(sorted(dominant, key=lambda m: m.natural_frequency_hz)),
        poles_rad_s=poles_rad_s,
        residues=residues * scale,
        direct=direct,
        slope=slope / scale,
        inputs=response.inputs,
        relative_error=error,
    )


def _basis(s: Complex, a: Complex) -> Complex:
    return 1.0 / (s[:, None] - a[None, :])


def _relocate(data: list[tuple[Complex, Complex, Array]], a: Complex, scale: float) -> Complex:
    """One pole relocation: fit sigma, return its zeros (stable ones)."""
    blocks = []
    targets = []
    n = len(a)
    for s, h, w in data:
        phi = _basis(s / scale, a)
        own = np.hstack([phi, np.ones((len(s), 1)), (s / scale)[:, None]])  # c_j, d_j, e_j
        common = -h[:, None] * phi  # g
        matrix = np.hstack([own, common]) * w[:, None]
        rhs = h * w
        # Eliminate the input's own unknowns by QR: keep the rows acting on g only.
        q, r = np.linalg.qr(matrix)
        k = own.shape[1]
        blocks.append(r[k:, k:])
        targets.append((q.conj().T @ rhs)[k:])
    g, *_ = np.linalg.lstsq(np.vstack(blocks), np.concatenate(targets), rcond=None)
    zeros = np.linalg.eigvals(np.diag(a) - np.outer(np.ones(n), g))
    return np.where(zeros.real > 0, -np.conj(zeros), zeros)


def _residues(
    data: list[tuple[Complex, Complex, Array]], a: Complex, scale: float
) -> tuple[Complex, Complex, Complex, float]:
    n = len(a)
    residues = np.empty((len(data), n), dtype=complex)
    direct = np.empty(len(data), dtype=complex)
    slope = np.empty(len(data), dtype=complex)
    errors = []
    for j, (s, h, w) in enumerate(data):
        phi = _basis(s / scale, a)
        matrix = np.hstack([phi, np.ones((len(s), 1)), (s / scale)[:, None]])
        x, *_ = np.linalg.lstsq(matrix * w[:, None], h * w, rcond=None)
        residues[j], direct[j], slope[j] = x[:n], x[n], x[n + 1]
        errors.append(np.abs((matrix @ x - h) * w) ** 2)
    return residues, direct, slope, float(math.sqrt(np.mean(np.concatenate(errors))))

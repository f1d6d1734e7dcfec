"""Streaming plant: the modal model discretised exactly at the sample rate.

Each mode q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = sum_j b_ij v_j is one complex
first-order system z_i' = s_i z_i + F_i with q_i = 2 Re(r_i z_i), s_i the pole and
r_i = 1 / (s_i - conj(s_i)). The plant's input is the amplifier's output, a continuous
voltage, so it is taken as linear between samples (first-order hold); only the amplifier's
own input is held (zero-order hold, as a DAC holds it), so the simulated chain lags a
physical one by no more than that hold. With F linear over each sample the exact discrete
system, in the state w_i[k] = z_i[k] - beta1_i F_i[k], is

    w_i[k+1] = lambda_i w_i[k] + beta_i F_i[k],   lambda_i = exp(s_i T),
    beta_i = beta0_i + lambda_i beta1_i,   y[k] = sum_i 2 Re(r_i w_i[k]) + D' v[k],

with beta0 + beta1 = (lambda - 1) / s, beta1 = (lambda - 1 - s T) / (s^2 T), and D' the
static residual of the modes left out plus the direct part sum_i 2 Re(r_i beta1_i) b_i.
A block is processed in chunks of P samples: within a chunk the response is a Toeplitz
product of the inputs, the free response of the chunk's initial state, and the state is
carried from chunk to chunk (one banded triangular solve over all chunks and modes), so most
of the work is done by matrix products instead of a loop over samples. The state carries
across blocks, so any split of a signal into blocks gives the same output (up to rounding).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg.lapack import ztbtrs

from ..arrays import Array, Complex
from ..errors import DeviceError
from ..physics.modal import ModalModel
from .device import Device

__all__ = ["Plant"]

_BANDS_KEPT = 4  # chunk counts whose scan matrix is kept (block sizes seen last)


class Plant(Device):
    """The scanner as a streaming discrete-time system, voltages in, tip displacement out.

    Parameters
    ----------
    model
        Modal model (one input per section or channel).
    sample_rate_hz
        Sample rate of the streams.
    chunk
        Samples per chunk of the block algorithm (a speed setting; results do not depend
        on it beyond rounding).
    """

    def __init__(self, model: ModalModel, sample_rate_hz: float = 1e6, chunk: int = 40) -> None:
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
            message = f"sample_rate_hz must be > 0, got {sample_rate_hz!r}"
            raise DeviceError(message)
        if not 1 <= chunk <= 4096:
            message = f"chunk must be in [1, 4096], got {chunk}"
            raise DeviceError(message)
        zeta = np.asarray(model.damping_ratio, dtype=float)
        if np.any(zeta >= 1) or np.any(zeta < 0):
            message = "damping ratios must lie in [0, 1) for the streaming plant"
            raise DeviceError(message)
        super().__init__("plant", sample_rate_hz, model.input_names, ("tip_displacement",))
        self.model = model
        self.chunk = int(chunk)
        dt = 1.0 / sample_rate_hz
        wn = model.omega_rad_s
        self.poles: Complex = -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)
        self.residues: Complex = 1.0 / (self.poles - np.conj(self.poles))
        self.lam: Complex = np.exp(self.poles * dt)
        held = (self.lam - 1.0) / self.poles  # beta0 + beta1
        beta1 = (self.lam - 1.0 - self.poles * dt) / (self.poles**2 * dt)
        self.beta: Complex = held + (self.lam - 1.0) * beta1  # beta0 + lambda beta1
        self.b: Array = np.asarray(model.modal_gain, dtype=float)  # (n_modes, n_inputs)
        direct = 2 * np.real(self.residues * beta1) @ self.b
        self.d: Array = np.asarray(model.residual_m_per_v, dtype=float) + direct
        self.state: Complex = np.zeros(model.n_modes, dtype=complex)
        self._prepare(self.chunk)

    def _prepare(self, p: int) -> None:
        k = np.arange(p + 1)
        powers = self.lam[:, None] ** k[None, :]  # (n, P+1): lambda^0 .. lambda^P
        # Impulse response of each input: h_j[k] = sum_i 2 Re(r_i beta_i lambda_i^(k-1)) b_ij.
        gain = (self.residues * self.beta)[:, None] * powers[:, :p]  # k - 1 = 0 .. P-1
        h = 2 * np.real(gain).T @ self.b  # (P, n_inputs): h[k-1]
        toeplitz = np.zeros((self.n_inputs, p, p))
        toeplitz[:, np.arange(p), np.arange(p)] = self.d[:, None]  # direct term on the diagonal
        for lag in range(1, p):
            rows = np.arange(lag, p)
            toeplitz[:, rows, rows - lag] = h[lag - 1][:, None]
        self._toeplitz_full = toeplitz
        self._weights = powers[:, p - 1 :: -1][:, :p] * self.beta[:, None]  # lambda^(P-1-q) beta
        # One product per block: a sample-major chunk row [v(0, :), v(1, :), ..., v(P-1, :)]
        # times the first P columns gives the forced response y(0..P-1), times the next 2n
        # columns the state increment over the chunk as (Re, Im) pairs per mode, which the
        # product's columns past P then read as complex numbers without a copy.
        increment = np.einsum("iq,ij->qji", self._weights, self.b)  # (P, inputs, n)
        interleaved = np.stack([increment.real, increment.imag], axis=3).reshape(
            p, self.n_inputs, 2 * increment.shape[2]
        )
        forced = toeplitz.transpose(2, 0, 1)  # (q, j, p) = T_j[p, q]
        self._chunk_matrix = np.ascontiguousarray(
            np.concatenate([forced, interleaved], axis=2).reshape(p * self.n_inputs, -1)
        )
        omega = 2 * self.residues[:, None] * powers[:, :p]  # (n, P)
        # free response of chunk-start states read as (Re, Im) pairs: Re(w z) = Re w Re z -
        # Im w Im z, rows interleaved as the states' floats
        self._free = np.stack([omega.real, -omega.imag], axis=1).reshape(-1, p)  # (2n, P)
        self._lam_chunk = powers[:, p]
        self._powers = powers
        self._bands: dict[int, Complex] = {}

    def _band(self, count: int) -> Complex:
        """The scan over ``count`` chunks as a unit lower bidiagonal system in LAPACK band
        storage: row 1 holds -L of each mode below the diagonal, mode after mode, with a
        zero where one mode's chunks end and the next mode's begin."""
        band = self._bands.get(count)
        if band is None:
            if len(self._bands) >= _BANDS_KEPT:
                self._bands.pop(next(iter(self._bands)))
            n_modes = self._lam_chunk.size
            band = np.zeros((2, n_modes * count), dtype=complex, order="F")
            band[0] = 1.0
            below = band[1].reshape(n_modes, count)
            below[:, : count - 1] = -self._lam_chunk[:, None]
            self._bands[count] = band
        return band

    # streaming --------------------------------------------------------------------------
    def _process(self, x: Array) -> Array:
        return self._run(np.ascontiguousarray(x))[:, None]

    def _run(self, v: Array) -> Array:
        """Core on sample-major voltages (n, n_inputs)."""
        p = self.chunk
        n = v.shape[0]
        full, rest = divmod(n, p)
        out = np.empty(n)
        z = self.state
        if full:
            cut = full * p
            product = v[:cut].reshape(full, p * self.n_inputs) @ self._chunk_matrix
            increments = product[:, p:].view(complex)  # (full, n_modes), no copy
            starts = self._scan(z, increments)  # (full + 1, n_modes)
            free = starts[:full].view(float) @ self._free
            np.add(product[:, :p], free, out=out[:cut].reshape(full, p))
            z = starts[full].copy()
        if rest:
            tail = v[full * p :].T
            f_tail = self.b @ tail
            forced_tail = np.einsum("jpq,jq->p", self._toeplitz_full[:, :rest, :rest], tail)
            free_tail = 2 * np.real(
                self.residues[:, None] * self._powers[:, :rest] * z[:, None]
            ).sum(axis=0)
            out[full * p :] = forced_tail + free_tail
            weights = self._powers[:, rest - 1 :: -1][:, :rest] * self.beta[:, None]
            z = self._powers[:, rest] * z + (weights * f_tail).sum(axis=1)
        self.state = z
        return out

    def _scan(self, z0: Complex, increments: Complex) -> Complex:
        """States at chunk starts (count + 1, n_modes): Z[0] = z0, Z[m+1] = L Z[m] + V[m],
        L = Lambda^P, solved for every mode at once as one banded triangular system (the
        recurrence itself, run by LAPACK)."""
        count, n_modes = increments.shape
        starts = np.empty((count + 1, n_modes), dtype=complex)
        starts[0] = z0
        if not count:
            return starts
        rhs = np.empty((n_modes, count), dtype=complex)  # mode after mode
        rhs[...] = increments.T
        rhs[:, 0] += self._lam_chunk * z0
        solved, info = ztbtrs(
            self._band(count), rhs.reshape(-1, 1), uplo="L", diag="U", overwrite_b=1
        )
        if info:  # a unit-diagonal band cannot be singular; an argument LAPACK refused
            message = f"plant: chunk-state scan failed (LAPACK ztbtrs info {info})"
            raise DeviceError(message)
        starts[1:] = solved.reshape(n_modes, count).T
        return starts

    def _reset(self) -> None:
        self.state = np.zeros_like(self.state)

    # analysis ---------------------------------------------------------------------------
    def frequency_response(self, frequency_hz: ArrayLike) -> Complex:
        """Response of the discrete plant, ``h[1, n_inputs, n_freq]`` in m/V."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        unit = np.exp(2j * math.pi * f / self.sample_rate_hz)
        rb = (self.residues * self.beta)[:, None]
        per_mode = rb / (unit[None, :] - self.lam[:, None]) + np.conj(rb) / (
            unit[None, :] - np.conj(self.lam)[:, None]
        )
        h = self.b.T @ per_mode + self.d[:, None]
        return h[None, :, :]

"""Modal model of the scanner: per-section frequency responses and state space (paper 2.3, 4).

For mass-normalised modes phi_i with natural frequencies omega_i and damping ratios zeta_i,
the response of the tip displacement to 1 V on section j is (paper eq. (18), corrected)::

    H_j(omega) = sum_i U_i(L) Gamma_ij / (omega_i^2 - omega^2 + 2 j zeta_i omega_i omega) + R_j,

where Gamma_ij = phi_i . f_j is the generalised force of section j per volt and R_j is the
static residual of the modes left out, R_j = H_j^static - sum_i U_i(L) Gamma_ij / omega_i^2,
so the static gain is exact whatever the truncation. Inputs may be tied into channels (the
columns of a channel are summed) and any combination of inputs has anti-resonances.

Frequency data has one layout: ``h[output, input, frequency]``, frequencies in Hz.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import Array
from ..errors import ModelError
from .scanner import Scanner
from .shell import DiscreteShell, ShellModes

__all__ = ["ModalModel", "section_spread"]


@dataclass(frozen=True)
class ModalModel:
    """Modal model from per-input voltages to the tip displacement.

    Attributes
    ----------
    natural_frequency_hz, damping_ratio
        Per mode, (n_modes,).
    modal_gain
        U_i(L) Gamma_ij in m/V (rad/s)^2, (n_modes, n_inputs).
    residual_m_per_v
        Static residual of the modes left out, (n_inputs,).
    input_names, output_name
        Labels; the output unit is m and the inputs are volts.
    modal_mass_kg, character
        Per mode, for reports (see :class:`~tube_modal_ros.physics.shell.ShellModes`).
    load_mass_kg
        Rigid mass on the tip used by the model.
    method
        Model that produced the modes (``fe``, ``ritz``, ``rod``, ``radial``, ...).
    """

    natural_frequency_hz: Array
    damping_ratio: Array
    modal_gain: Array
    residual_m_per_v: Array
    input_names: tuple[str, ...]
    output_name: str = "tip_displacement"
    modal_mass_kg: Array | None = None
    character: tuple[str, ...] = ()
    load_mass_kg: float = 0.0
    method: str = "fe"
    # gains per input -> anti-resonances (Hz) from a direct solve of the discretised model,
    # where the model that produced the modes is at hand (1D methods)
    direct_zeros: Callable[[Array], Array] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        n_modes, n_inputs = np.shape(self.modal_gain)
        if np.shape(self.natural_frequency_hz) != (n_modes,):
            message = "natural_frequency_hz must have one entry per row of modal_gain"
            raise ModelError(message)
        if np.shape(self.damping_ratio) != (n_modes,):
            message = f"damping_ratio must have {n_modes} entries"
            raise ModelError(message)
        if np.shape(self.residual_m_per_v) != (n_inputs,) or len(self.input_names) != n_inputs:
            message = f"residual_m_per_v and input_names must have {n_inputs} entries"
            raise ModelError(message)

    @property
    def n_modes(self) -> int:
        """Number of modes kept."""
        return len(self.natural_frequency_hz)

    @property
    def n_inputs(self) -> int:
        """Number of inputs (sections or channels)."""
        return len(self.input_names)

    @property
    def omega_rad_s(self) -> Array:
        """Natural angular frequencies."""
        return 2 * math.pi * np.asarray(self.natural_frequency_hz)

    # responses --------------------------------------------------------------------------
    def frequency_response(self, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
        """Tip displacement per volt of each input, ``h[1, n_inputs, n_freq]`` in m/V."""
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        if not np.all(np.isfinite(f)) or np.any(f < 0):
            message = "frequency_hz must be finite and >= 0"
            raise ModelError(message)
        w = 2 * math.pi * f
        wn = self.omega_rad_s[:, None]
        zeta = np.asarray(self.damping_ratio)[:, None]
        denominator = wn**2 - w[None, :] ** 2 + 2j * zeta * wn * w[None, :]
        h = np.einsum("mi,mf->if", self.modal_gain, 1.0 / denominator)
        h += np.asarray(self.residual_m_per_v)[:, None]
        return h[None, :, :]

    def static_gain(self) -> Array:
        """Static tip displacement per volt of each input, (n_inputs,), in m/V."""
        return np.asarray(self.modal_gain.T @ (1.0 / self.omega_rad_s**2) + self.residual_m_per_v)

    # transformations --------------------------------------------------------------------
    def grouped(
        self, groups: Sequence[Sequence[int]], names: Sequence[str] | None = None
    ) -> ModalModel:
        """Inputs tied into channels: ``groups[k]`` lists the 0-based inputs of channel k."""
        matrix = np.zeros((self.n_inputs, len(groups)))
        for k, members in enumerate(groups):
            for member in members:
                if not 0 <= member < self.n_inputs:
                    message = f"group {k + 1} names input {member}, outside [0, {self.n_inputs})"
                    raise ModelError(message)
                matrix[member, k] = 1.0
        labels = (
            tuple(names)
            if names is not None
            else tuple("+".join(self.input_names[m] for m in members) for members in groups)
        )
        return self.mixed(matrix, labels)

    def mixed(self, matrix: ArrayLike, names: Sequence[str]) -> ModalModel:
        """New inputs as combinations ``v_old = matrix @ v_new``, matrix (n_inputs, n_new)."""
        mix = np.asarray(matrix, dtype=float)
        if mix.ndim != 2 or mix.shape[0] != self.n_inputs or mix.shape[1] != len(names):
            message = f"matrix must be ({self.n_inputs}, {len(names)}), got {mix.shape}"
            raise ModelError(message)
        zeros = self.direct_zeros
        return replace(
            self,
            modal_gain=self.modal_gain @ mix,
            residual_m_per_v=self.residual_m_per_v @ mix,
            input_names=tuple(names),
            direct_zeros=None if zeros is None else (lambda g: zeros(mix @ g)),
        )

    def with_gains(self, gains: ArrayLike, name: str = "command") -> ModalModel:
        """One input driving every input with ``gains`` (V per volt of command)."""
        g = np.asarray(gains, dtype=float).reshape(-1)
        if g.shape != (self.n_inputs,):
            message = f"gains must have {self.n_inputs} entries, got {g.size}"
            raise ModelError(message)
        return self.mixed(g[:, None], [name])

    def with_damping(self, damping_ratio: ArrayLike) -> ModalModel:
        """The same modes with other damping ratios (scalar or one per mode)."""
        zeta = np.broadcast_to(np.asarray(damping_ratio, dtype=float), (self.n_modes,))
        return replace(self, damping_ratio=np.array(zeta))

    def truncated(self, n_modes: int) -> ModalModel:
        """Keep the first ``n_modes`` modes; the static gain stays exact."""
        if not 1 <= n_modes <= self.n_modes:
            message = f"n_modes must be in [1, {self.n_modes}], got {n_modes}"
            raise ModelError(message)
        dropped = self.modal_gain[n_modes:].T @ (1.0 / self.omega_rad_s[n_modes:] ** 2)
        mass = None if self.modal_mass_kg is None else self.modal_mass_kg[:n_modes]
        return replace(
            self,
            natural_frequency_hz=self.natural_frequency_hz[:n_modes],
            damping_ratio=self.damping_ratio[:n_modes],
            modal_gain=self.modal_gain[:n_modes],
            residual_m_per_v=self.residual_m_per_v + dropped,
            modal_mass_kg=mass,
            character=self.character[:n_modes],
        )

    def state_space(self):  # type: ignore[no-untyped-def]
        """python-control ``StateSpace``: states (q_i, dq_i/dt) per mode, one input per input.

        Mode i contributes q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = sum_j b_ij v_j with
        output y = sum_i q_i + D v, where b_ij = U_i(L) Gamma_ij and D the static residual.
        """
        import control

        n = self.n_modes
        wn = self.omega_rad_s
        zeta = np.asarray(self.damping_ratio)
        a = np.zeros((2 * n, 2 * n))
        a[np.arange(n), n + np.arange(n)] = 1.0
        a[n + np.arange(n), np.arange(n)] = -(wn**2)
        a[n + np.arange(n), n + np.arange(n)] = -2 * zeta * wn
        b = np.vstack([np.zeros((n, self.n_inputs)), self.modal_gain])
        c = np.hstack([np.ones((1, n)), np.zeros((1, n))])
        d = np.asarray(self.residual_m_per_v)[None, :]
        return control.ss(a, b, c, d, inputs=list(self.input_names), outputs=[self.output_name])

    def anti_resonances_hz(self, gains: ArrayLike | None = None, *, direct: bool = True) -> Array:
        """Undamped anti-resonances of the input combination ``gains`` (default: all ones),
        up to the highest natural frequency of the model.

        Where the discretised model is at hand (1D methods) and ``direct`` is true, they are
        the zeros of its transfer function, c^T (K - lambda M)^-1 f = 0, solved directly as
        the finite eigenvalues of the bordered pencil [[K, f], [c^T, 0]] - lambda [[M, 0],
        [0, 0]]. Otherwise they come from the modal sum: the real positive roots
        lambda = omega^2 of R + sum_i r_i / (omega_i^2 - lambda) = 0, found as eigenvalues
        of diag(omega_i^2) + ones r^T / R (or of the equivalent pencil when R = 0); these
        depend on how many modes are kept.
        """
        g = np.ones(self.n_inputs) if gains is None else np.asarray(gains, dtype=float)
        if g.shape != (self.n_inputs,):
            message = f"gains must have {self.n_inputs} entries, got {g.shape}"
            raise ModelError(message)
        top = float(np.max(self.natural_frequency_hz))
        if direct and self.direct_zeros is not None:
            zeros = self.direct_zeros(g)
            return zeros[zeros <= top]
        r = self.modal_gain @ g
        residual = float(self.residual_m_per_v @ g)
        w2 = self.omega_rad_s**2
        scale = np.abs(r / w2).sum() + abs(residual)
        if scale == 0:
            return np.zeros(0)
        if abs(residual) > 1e-12 * scale:
            roots = np.linalg.eigvals(np.diag(w2) + np.outer(np.ones_like(r), r) / residual)
        else:
            # sum r_i / (w_i^2 - lambda) = 0  ->  sum_i r_i prod_{k != i} (w_k^2 - lambda) = 0
            poly = np.zeros(1)
            for i in range(len(r)):
                term = np.array([r[i]])
                for k in range(len(r)):
                    if k != i:
                        term = np.polymul(term, [-1.0, w2[k]])
                poly = np.polyadd(poly, term)
            roots = np.roots(poly)
        real = roots[np.abs(roots.imag) <= 1e-9 * np.abs(roots)].real
        found = np.sort(np.sqrt(real[real > 0]) / (2 * math.pi))
        return found[found <= top]

    def scaled_inputs(self, factors: ArrayLike) -> ModalModel:
        """The model with input j's actuation (modal gains and residual) times factor j, as a
        section whose piezo coefficient is off by that factor."""
        f = np.asarray(factors, dtype=float)
        if f.shape != (self.n_inputs,) or not np.all(np.isfinite(f)):
            message = f"factors must be {self.n_inputs} finite numbers, got {f.tolist()}"
            raise ModelError(message)
        return replace(
            self,
            modal_gain=self.modal_gain * f[None, :],
            residual_m_per_v=self.residual_m_per_v * f,
        )

    # construction -----------------------------------------------------------------------
    @classmethod
    def from_shell(cls, scanner: Scanner, modes: ShellModes) -> ModalModel:
        """Modal model of the sections of ``scanner`` from solved shell modes."""
        model: DiscreteShell = modes.model
        gamma = modes.generalized_forces()
        tip = modes.tip_displacement
        gain = tip[:, None] * gamma
        omega2 = (2 * math.pi * modes.natural_frequency_hz) ** 2
        static = model.static_response()
        residual = static - gain.T @ (1.0 / omega2)
        return cls(
            natural_frequency_hz=np.asarray(modes.natural_frequency_hz),
            damping_ratio=np.asarray(scanner.damping.ratios(modes.count)),
            modal_gain=gain,
            residual_m_per_v=residual,
            input_names=scanner.section_names,
            modal_mass_kg=np.asarray(modes.modal_mass_kg),
            character=modes.character,
            load_mass_kg=scanner.load.mass_kg,
            method=model.method,
            direct_zeros=lambda g: transfer_zeros_hz(model, g),
        )


def section_spread(sections: int, spread: float, seed: int = 0) -> Array:
    """Seeded factors 1 + spread x N(0, 1) per section (cut at 3 standard deviations): the
    piezo coefficient of real sections differs by a few per cent from the datasheet."""
    if not (math.isfinite(spread) and 0 <= spread <= 0.3):
        message = f"piezo spread {spread!r} must be from 0 to 0.3 (a relative standard deviation)"
        raise ModelError(message)
    draw = np.random.default_rng(seed).standard_normal(sections)
    return np.asarray(1 + spread * np.clip(draw, -3, 3), dtype=float)


def transfer_zeros_hz(model: DiscreteShell, section_gains: ArrayLike) -> Array:
    """Undamped zeros (Hz) of the tip response of a discretised shell to the sections driven
    with ``section_gains``: the finite, real, positive eigenvalues lambda = omega^2 of the
    bordered pencil [[K, f], [c^T, 0]] - lambda [[M, 0], [0, 0]], f = loads @ gains."""
    import scipy.linalg

    g = np.asarray(section_gains, dtype=float)
    f = model.loads @ g
    n = model.size
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = model.stiffness
    a[:n, n] = f
    a[n, :n] = model.output
    b = np.zeros((n + 1, n + 1))
    b[:n, :n] = model.mass
    values = scipy.linalg.eigvals(a, b)
    finite = values[np.isfinite(values)]
    real = finite[np.abs(finite.imag) <= 1e-8 * np.abs(finite)].real
    return np.sort(np.sqrt(real[real > 0]) / (2 * math.pi))

"""Figures of the paper, redrawn from the models (matplotlib, Agg back end).

- :func:`section_bode`: response of every section and of uniform drive (paper Fig. 7);
- :func:`modal_cases`: the four modal actuation cases before and after (Fig. 8);
- :func:`load_sweep`: uniform drive for several disk thicknesses, and the mode-2 peak
  (Fig. 3);
- :func:`frequency_chart`: natural frequency against mode number with the rod reduction
  (Fig. 9).

Each function writes one PNG and returns its path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from .arrays import Array
from .identification.fit import ModalFit
from .identification.frf import FrequencyResponse
from .physics.modal import ModalModel
from .tuning.gains import GainResult
from .tuning.load_balance import LoadSweep

__all__ = ["frequency_chart", "load_sweep", "measured_bode", "modal_cases", "section_bode"]


def _bode_axes(title: str) -> tuple[plt.Figure, plt.Axes, plt.Axes]:
    fig, (mag, phase) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    mag.set_ylabel("|H| (nm/V)")
    mag.set_yscale("log")
    phase.set_ylabel("phase (deg)")
    phase.set_xlabel("frequency (kHz)")
    mag.set_title(title)
    for ax in (mag, phase):
        ax.grid(True, which="both", alpha=0.3)
    return fig, mag, phase


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot(
    mag: plt.Axes,
    phase: plt.Axes,
    f: Array,
    h: NDArray[np.complex128],
    label: str,
    **style: Any,
) -> None:
    mag.plot(f / 1e3, np.abs(h) * 1e9, label=label, **style)
    phase.plot(f / 1e3, np.degrees(np.unwrap(np.angle(h))), **style)


def section_bode(model: ModalModel, path: Path, frequency_hz: Array | None = None) -> Path:
    """Bode plot of each section and of all sections driven together."""
    f = np.linspace(100.0, 150e3, 3000) if frequency_hz is None else frequency_hz
    h = model.frequency_response(f)[0]
    fig, mag, phase = _bode_axes("Section responses (tip displacement per volt)")
    for name, row in zip(model.input_names, h, strict=True):
        _plot(mag, phase, f, row, name, linewidth=1)
    _plot(mag, phase, f, h.sum(axis=0), "uniform drive", color="black", linewidth=2)
    mag.legend(fontsize=8, ncol=2)
    return _save(fig, path)


def modal_cases(
    model: ModalModel,
    results: Mapping[str, GainResult],
    path: Path,
    frequency_hz: Array | None = None,
) -> Path:
    """Uniform drive against each gain set, one panel per case."""
    f = np.linspace(100.0, 150e3, 3000) if frequency_hz is None else frequency_hz
    h = model.frequency_response(f)[0]
    uniform = h.sum(axis=0)
    count = max(1, len(results))
    rows = (count + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(10, 3.2 * rows), squeeze=False)
    for ax, (name, result) in zip(axes.ravel(), results.items(), strict=False):
        ax.semilogy(f / 1e3, np.abs(uniform) * 1e9, color="gray", label="uniform drive")
        ax.semilogy(
            f / 1e3, np.abs(result.section_gains @ h) * 1e9, color="C3", label="modal actuation"
        )
        for target in result.frequency_hz:
            ax.axvline(target / 1e3, color="C0", alpha=0.3, linewidth=0.8)
        gains = ", ".join(f"{g:.2f}" for g in result.normalized)
        ax.set_title(f"{name}: g = [{gains}]", fontsize=9)
        ax.set_xlabel("frequency (kHz)")
        ax.set_ylabel("|H| (nm/V)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes.ravel()[len(results) :]:
        ax.axis("off")
    return _save(fig, path)


def load_sweep(
    models: Sequence[tuple[str, ModalModel]],
    sweep: LoadSweep,
    path: Path,
    frequency_hz: Array | None = None,
) -> Path:
    """Uniform drive for several loads, and the mode-2 peak against disk thickness."""
    f = np.linspace(100.0, 100e3, 3000) if frequency_hz is None else frequency_hz
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for label, model in models:
        h = model.with_gains(np.ones(model.n_inputs)).frequency_response(f)[0, 0]
        left.semilogy(f / 1e3, np.abs(h) * 1e9, label=label)
    anti = sweep.points[0].anti_resonance_hz
    left.axvline(anti / 1e3, color="black", linestyle=":", label="first anti-resonance")
    left.set_xlabel("frequency (kHz)")
    left.set_ylabel("|H| (nm/V)")
    left.set_title("Uniform drive with rigid loads")
    left.grid(True, which="both", alpha=0.3)
    left.legend(fontsize=8)
    x = (
        sweep.thickness_m * 1e3
        if np.all(np.isfinite(sweep.thickness_m))
        else (sweep.mass_kg * 1e3)
    )
    right.plot(x, sweep.mode2_peak_db, marker="o")
    right.set_xlabel(
        "disk thickness (mm)" if np.all(np.isfinite(sweep.thickness_m)) else "load mass (g)"
    )
    right.set_ylabel("mode-2 peak above static (dB)")
    right.set_title(f"Load balancing, damping ratio {sweep.damping_ratio:.4f}")
    right.grid(True, alpha=0.3)
    return _save(fig, path)


def frequency_chart(full: Array, characters: Sequence[str], rod: Array, path: Path) -> Path:
    """Natural frequency against mode number: full shell model and w = 0 rod."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    modes = np.arange(1, len(full) + 1)
    colors = {"axial": "C0", "mixed": "C1", "radial": "C2"}
    for kind, color in colors.items():
        mask = np.asarray([c == kind for c in characters])
        if mask.any():
            ax.plot(modes[mask], full[mask] / 1e3, "o", color=color, label=f"shell: {kind}")
    ax.plot(np.arange(1, len(rod) + 1), rod / 1e3, "k--", label="rod (w = 0)")
    ax.set_xlabel("mode number")
    ax.set_ylabel("natural frequency (kHz)")
    ax.set_title("Natural frequencies of the tube with its rigid load")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def measured_bode(response: FrequencyResponse, fit: ModalFit, path: Path) -> Path:
    """Measured lines of every input with the modal fit through them."""
    fig, mag, phase = _bode_axes("Measured responses (points) and modal fit (lines)")
    f = np.linspace(response.frequency_hz.min(), response.frequency_hz.max(), 4000)
    model = fit.frequency_response(f)[0]
    for j, name in enumerate(response.inputs):
        lines, h, _ = response.for_input(j)
        mag.plot(lines / 1e3, np.abs(h) * 1e9, ".", markersize=3, color=f"C{j}", label=name)
        phase.plot(lines / 1e3, np.degrees(np.angle(h)), ".", markersize=3, color=f"C{j}")
        mag.plot(f / 1e3, np.abs(model[j]) * 1e9, color=f"C{j}", linewidth=0.8)
    mag.legend(fontsize=8, ncol=2)
    return _save(fig, path)

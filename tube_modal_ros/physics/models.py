"""One call from a scanner to its modal model, whichever solver: :func:`modal_model`.

It sits above the solvers (:mod:`.shell` for the 1D model, :mod:`.axisymmetric` for the
solid with the flexible disk and base) and :mod:`.modal`, which they both feed, so that no
two physics modules import each other.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from .modal import ModalModel
from .scanner import Scanner
from .shell import discretize, solve_modes

__all__ = ["modal_model"]


def modal_model(
    scanner: Scanner,
    method: str = "fe",
    n_modes: int = 30,
    *,
    elements: int = 80,
    terms: int = 24,
    channels: bool = False,
    section_factors: ArrayLike | None = None,
) -> ModalModel:
    """Solve the shell model of ``scanner`` and return its modal model.

    Parameters
    ----------
    method
        ``fe``, ``ritz``, ``rod``, ``radial`` (1D shell model) or ``axisymmetric`` (2D solid
        with the flexible disk and base).
    n_modes
        Modes kept; the static residual keeps the static gain exact.
    channels
        Tie sections into the scanner's amplifier channels (``channel_of_section``).
    section_factors
        Per section, a factor on its actuation (a spread of the piezo coefficient, see
        :func:`section_spread`), applied before the sections are tied into channels.
    """
    if method == "axisymmetric":
        from .axisymmetric import solve_axisymmetric  # scikit-fem only when asked for

        model = solve_axisymmetric(scanner, n_modes=n_modes).modal_model(scanner)
    else:
        modes = solve_modes(discretize(scanner, method, elements=elements, terms=terms), n_modes)
        model = ModalModel.from_shell(scanner, modes)
    if section_factors is not None:
        model = model.scaled_inputs(section_factors)
    if channels and scanner.n_channels != scanner.n_sections:
        return model.grouped(scanner.groups, scanner.channel_names)
    return model

"""Axisymmetric thin-shell model of the tube (paper sections 2.1-2.4), by FE and by Ritz.

Energies (Flügge-type, paper eq. for V and T, with the square restored on the tip term)::

    V = D/2 ∫ [u'^2 - 2 a u' w'' + b w''^2 + c w^2 + 2 d u' w] dz,
    T = rho A/2 ∫ (u_t^2 + w_t^2) dz + m_l/2 u_t(L)^2,

with D = E A / (1 - nu^2), A = 2 pi R h, a = h^2 / (12 R), b = h^2 / 12,
c = 1/R^2 + h^2 / (12 R^4), d = nu / R. Boundary conditions: u(0) = 0, w = w' = 0 at both
ends (rigid base, rigid load); the tip mass enters the natural condition at z = L.

Piezo loads per volt on a section [z_a, z_b] (docs/physics.md, "Actuation by sections"):
an axial force resultant N = -2 pi h e31* / ln(r_o / r_i) acting through u(z_b) - u(z_a),
and a radial load q = -2 pi e31* per unit length over the section acting on w. The sign
makes a positive voltage extend the tube (e31* < 0 for a tube poled along its field).

Methods
-------
``fe``
    Finite elements, Hermite cubics for u and w (w needs C1). Nodes sit on every section end;
    there the slope u' gets one degree of freedom on each side, because the axial strain
    jumps where the piezo force resultant starts or stops.
``ritz``
    The paper's beam functions (section 2.4), in the numerically stable form with the
    corrected exponent and sign (docs/physics.md, "Ritz trial functions"). U is spanned by
    (L / gamma_i) phi_i' and (L / zeta_i) psi_i'; W by the clamped-clamped psi_i only, which
    meet W = W' = 0 at both ends: the clamped-free phi_i, which the paper also puts into W,
    violate W(L) = W'(L) = 0 and are left out of W where a load holds the top end (they
    are kept for an unloaded, free top end). Near-dependent directions of the basis are
    removed through the eigen-decomposition of its mass matrix before the eigenvalue
    problem is solved.
``rod``
    w = 0: an axial rod of modulus E / (1 - nu^2) with the tip mass (FE).
``radial``
    u = 0: the radial (breathing) modes near the ring frequency (FE).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from ..arrays import Array
from ..errors import ModelError
from .scanner import Scanner

__all__ = [
    "METHODS",
    "DiscreteShell",
    "ShellCoefficients",
    "ShellModes",
    "beam_function",
    "beam_roots",
    "discretize",
    "solve_modes",
]

METHODS = ("fe", "ritz", "rod", "radial")
AXIAL_LIMIT = 0.9
RADIAL_LIMIT = 0.1


@dataclass(frozen=True)
class ShellCoefficients:
    """Coefficients of the shell energies and piezo loads of a scanner (SI)."""

    length_m: float
    stiffness_n: float
    a_m: float
    b_m2: float
    c_per_m2: float
    d_per_m: float
    mass_per_length_kg_m: float
    tip_mass_kg: float
    axial_force_n_per_v: float
    radial_load_n_per_m_v: float

    @classmethod
    def of(cls, scanner: Scanner) -> ShellCoefficients:
        """Coefficients for ``scanner`` (its load counted as a rigid tip mass)."""
        tube, material = scanner.tube, scanner.material
        radius, h = tube.mean_radius_m, tube.thickness_m
        area = tube.wall_area_m2
        nu = material.poisson_ratio
        log_ratio = math.log(tube.outer_radius_m / tube.inner_radius_m)
        e31 = material.e31_effective_c_m2
        return cls(
            length_m=tube.length_m,
            stiffness_n=material.youngs_modulus_pa * area / (1 - nu**2),
            a_m=h**2 / (12 * radius),
            b_m2=h**2 / 12,
            c_per_m2=1 / radius**2 + h**2 / (12 * radius**4),
            d_per_m=nu / radius,
            mass_per_length_kg_m=material.density_kg_m3 * area,
            tip_mass_kg=scanner.load.mass_kg,
            axial_force_n_per_v=-2 * math.pi * h * e31 / log_ratio,
            radial_load_n_per_m_v=-2 * math.pi * e31,
        )


@dataclass(frozen=True)
class DiscreteShell:
    """A discretised shell: matrices on the free degrees of freedom.

    Attributes
    ----------
    method
        One of :data:`METHODS`.
    stiffness, mass
        Symmetric matrices, (n, n), in N/m and kg (generalised).
    loads
        Generalised piezo forces per volt, (n, n_sections), in N/V.
    output
        Row that gives the tip displacement u(L) from the coordinates, (n,).
    evaluate
        ``z -> (U, W)``: matrices (len(z), n) giving u and w at ``z`` from the coordinates.
    coefficients
        The energy coefficients used.
    quadrature
        Points and weights along z, in m, that integrate products of two shape functions
        exactly (FE) or to rounding (Ritz).
    sampled
        ``evaluate`` at the quadrature points, kept for post-processing.
    dropped
        Basis directions removed as near-dependent (Ritz only).
    """

    method: str
    stiffness: Array
    mass: Array
    loads: Array
    output: Array
    evaluate: Callable[[Array], tuple[Array, Array]]
    coefficients: ShellCoefficients
    quadrature: tuple[Array, Array]
    sampled: tuple[Array, Array]
    dropped: int = 0

    @property
    def size(self) -> int:
        """Number of coordinates."""
        return int(self.stiffness.shape[0])

    def static_solution(self) -> Array:
        """Coordinates of the static deflection per volt of each section, (n, n_sections)."""
        return np.asarray(scipy.linalg.solve(self.stiffness, self.loads, assume_a="pos"))

    def static_response(self) -> Array:
        """Tip displacement per volt of each section from a direct static solve, in m/V."""
        return np.asarray(self.output @ self.static_solution(), dtype=float)


# --------------------------------------------------------------------------------------
# Hermite cubics on [0, 1], scaled to an element of length le


def _hermite(xi: Array, le: Array) -> tuple[Array, Array, Array]:
    """Values, first and second z-derivatives of the four Hermite cubics, (n_el, n_pt, 4)."""
    xi = np.asarray(xi)[None, :]
    le = np.asarray(le)[:, None]
    n = np.stack(
        [
            1 - 3 * xi**2 + 2 * xi**3 + 0 * le,
            le * (xi - 2 * xi**2 + xi**3),
            3 * xi**2 - 2 * xi**3 + 0 * le,
            le * (-(xi**2) + xi**3),
        ],
        axis=-1,
    )
    d1 = np.stack(
        [
            (-6 * xi + 6 * xi**2) / le,
            1 - 4 * xi + 3 * xi**2 + 0 * le,
            (6 * xi - 6 * xi**2) / le,
            -2 * xi + 3 * xi**2 + 0 * le,
        ],
        axis=-1,
    )
    d2 = np.stack(
        [(-6 + 12 * xi) / le**2, (-4 + 6 * xi) / le, (6 - 12 * xi) / le**2, (-2 + 6 * xi) / le],
        axis=-1,
    )
    return n, d1, d2


def _hermite_at(xi: Array, le: Array) -> Array:
    """Values of the four Hermite cubics at one local coordinate per point, (n_pt, 4)."""
    return np.stack(
        [
            1 - 3 * xi**2 + 2 * xi**3,
            le * (xi - 2 * xi**2 + xi**3),
            3 * xi**2 - 2 * xi**3,
            le * (-(xi**2) + xi**3),
        ],
        axis=-1,
    )


def _mesh(scanner: Scanner, elements: int) -> tuple[Array, set[int]]:
    """Node positions with a node on every section end; indices of those nodes."""
    length = scanner.tube.length_m
    marks = sorted(
        {0.0, length, *(s.start_m for s in scanner.sections), *(s.end_m for s in scanner.sections)}
    )
    marks = [m for i, m in enumerate(marks) if i == 0 or m - marks[i - 1] > 1e-12 * length]
    nodes = [marks[0]]
    boundaries = {0}
    for low, high in itertools.pairwise(marks):
        count = max(1, round(elements * (high - low) / length))
        nodes.extend(np.linspace(low, high, count + 1)[1:])
        boundaries.add(len(nodes) - 1)
    return np.asarray(nodes), boundaries


_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_GAUSS_X = (_GAUSS_X + 1) / 2
_GAUSS_W = _GAUSS_W / 2


# One assembly for the three unknown sets (u and w, u, w); the convergence tests pin it down.
def _discretize_fe(scanner: Scanner, method: str, elements: int) -> DiscreteShell:  # noqa: C901
    if elements < 1:
        message = f"elements must be >= 1, got {elements}"
        raise ModelError(message)
    co = ShellCoefficients.of(scanner)
    z, boundaries = _mesh(scanner, elements)
    n_nodes = len(z)
    last = n_nodes - 1
    use_u = method in ("fe", "rod")
    use_w = method in ("fe", "radial")
    section_ends = {i for i in boundaries if 0 < i < last}
    # Global numbering: u, u'(left), [u'(right)], w, w' per node, as used by the method.
    index = 0
    u_of, slope_left, slope_right, w_of, wp_of = [], [], [], [], []
    for node in range(n_nodes):
        if use_u:
            u_of.append(index)
            slope_left.append(index + 1)
            index += 2
            if node in section_ends:
                slope_right.append(index)
                index += 1
            else:
                slope_right.append(index - 1)
        if use_w:
            w_of.append(index)
            wp_of.append(index + 1)
            index += 2
    size = index
    le = np.diff(z)
    n, d1, d2 = _hermite(_GAUSS_X, le)
    weights = _GAUSS_W[None, :] * le[:, None]
    n_el = len(le)
    # Global rows of the four Hermite coefficients of u and of w on every element.
    u_cols = w_cols = None
    if use_u:
        u_cols = np.stack([u_of[:-1], slope_right[:-1], u_of[1:], slope_left[1:]], axis=1)
    if use_w:
        w_cols = np.stack([w_of[:-1], wp_of[:-1], w_of[1:], wp_of[1:]], axis=1)
    dofs = [cols for cols in (u_cols, w_cols) if cols is not None]
    local = np.concatenate(dofs, axis=1)
    width = local.shape[1]
    zero = np.zeros((n_el, len(_GAUSS_X), 4))
    bu0 = np.concatenate([n, zero], axis=-1) if use_w else n
    bu1 = np.concatenate([d1, zero], axis=-1) if use_w else d1
    if use_u:
        bw0 = np.concatenate([zero, n], axis=-1) if use_w else np.zeros_like(n)
        bw2 = np.concatenate([zero, d2], axis=-1) if use_w else np.zeros_like(n)
    else:
        bu0 = bu1 = np.zeros_like(n)
        bw0, bw2 = n, d2

    def form(left: Array, right: Array) -> Array:
        return np.einsum("eg,egi,egj->eij", weights, left, right)

    k_local = co.stiffness_n * (
        form(bu1, bu1)
        - co.a_m * (form(bu1, bw2) + form(bw2, bu1))
        + co.b_m2 * form(bw2, bw2)
        + co.c_per_m2 * form(bw0, bw0)
        + co.d_per_m * (form(bu1, bw0) + form(bw0, bu1))
    )
    m_local = co.mass_per_length_kg_m * (form(bu0, bu0) + form(bw0, bw0))
    rows = np.repeat(local, width, axis=1).ravel()
    cols = np.tile(local, (1, width)).ravel()
    stiffness = np.zeros((size, size))
    mass = np.zeros((size, size))
    np.add.at(stiffness, (rows, cols), k_local.ravel())
    np.add.at(mass, (rows, cols), m_local.ravel())
    if use_u:
        mass[u_of[last], u_of[last]] += co.tip_mass_kg

    loads = np.zeros((size, scanner.n_sections))
    node_of = {round(float(value) / co.length_m * 1e9): i for i, value in enumerate(z)}

    def node_at(position: float) -> int:
        return node_of[round(position / co.length_m * 1e9)]

    for j, section in enumerate(scanner.sections):
        start, end = node_at(section.start_m), node_at(section.end_m)
        if use_u:
            loads[u_of[end], j] += co.axial_force_n_per_v
            loads[u_of[start], j] -= co.axial_force_n_per_v
        if use_w:
            inside = np.arange(start, end)
            shape_sum = np.einsum("eg,egi->ei", weights[inside], n[inside])
            assert w_cols is not None
            w_rows = w_cols[inside]
            np.add.at(loads[:, j], w_rows.ravel(), co.radial_load_n_per_m_v * shape_sum.ravel())

    fixed = set()
    if use_u:
        fixed.add(u_of[0])
    if use_w:
        # The foot is clamped; a load bonded to the top end holds it radially, an unloaded
        # top end is free.
        fixed.update({w_of[0], wp_of[0]})
        if scanner.load.kind != "none":
            fixed.update({w_of[last], wp_of[last]})
    free = np.asarray([i for i in range(size) if i not in fixed])
    output = np.zeros(size)
    if use_u:
        output[u_of[last]] = 1.0

    points = (z[:-1, None] + le[:, None] * _GAUSS_X[None, :]).ravel()

    def evaluate(points: Array) -> tuple[Array, Array]:
        points = np.atleast_1d(np.asarray(points, dtype=float))
        element = np.clip(np.searchsorted(z, points, side="right") - 1, 0, n_el - 1)
        xi = (points - z[element]) / le[element]
        values = _hermite_at(xi, le[element])
        rows = np.arange(len(points))[:, None]
        u = np.zeros((len(points), size))
        w = np.zeros((len(points), size))
        if u_cols is not None:
            u[rows, u_cols[element]] = values
        if w_cols is not None:
            w[rows, w_cols[element]] = values
        return u[:, free], w[:, free]

    return DiscreteShell(
        method=method,
        stiffness=stiffness[np.ix_(free, free)],
        mass=mass[np.ix_(free, free)],
        loads=loads[free],
        output=output[free],
        evaluate=evaluate,
        coefficients=co,
        quadrature=(points, weights.ravel()),
        sampled=evaluate(points),
    )


# --------------------------------------------------------------------------------------
# Ritz with the paper's beam functions


def beam_roots(kind: str, count: int) -> Array:
    """First ``count`` roots of cos l cosh l = -1 (``clamped_free``) or = +1 (``clamped_clamped``).

    Solved in the stable form cos l +- 1/cosh l = 0 (paper section 2.4).
    """
    if kind == "clamped_free":
        sign, offset = 1.0, -1
    elif kind == "clamped_clamped":
        sign, offset = -1.0, 1
    else:
        message = f"kind must be clamped_free or clamped_clamped, got {kind!r}"
        raise ModelError(message)

    def f(x: float) -> float:
        return math.cos(x) + sign * 2 * math.exp(-x) / (1 + math.exp(-2 * x))

    roots = []
    for i in range(1, count + 1):
        centre = (2 * i + offset) * math.pi / 2
        roots.append(
            scipy.optimize.brentq(
                f,
                centre - math.pi / 4,
                centre + math.pi / 4,
                xtol=1e-15,
                rtol=4 * np.finfo(float).eps,
            )
        )
    return np.asarray(roots)


def beam_function(root: float, index: int, x: Array, derivative: int = 0) -> Array:
    """The paper's beam function of ``root`` (number ``index`` from 1) at x = z / L.

    phi(x) = cos(l x) + C2 sin(l x) + C3 exp(-l x) + C4 exp(-l (1 - x)), with
    q = (-1)^i exp(-l), C2 = -(1 + q) / (1 - q), C3 = -1 / (1 - q), C4 = (-1)^i / (1 - q).
    Returns the ``derivative``-th derivative with respect to x (0 to 3).
    """
    sign = -1.0 if index % 2 else 1.0
    q = sign * math.exp(-root)
    c2, c3, c4 = -(1 + q) / (1 - q), -1 / (1 - q), sign / (1 - q)
    lx = root * np.asarray(x, dtype=float)
    decay_low, decay_high = np.exp(-lx), np.exp(-(root - lx))
    trig = [
        (np.cos(lx), np.sin(lx)),
        (-np.sin(lx), np.cos(lx)),
        (-np.cos(lx), -np.sin(lx)),
        (np.sin(lx), -np.cos(lx)),
    ][derivative]
    exp_sign = (-1.0) ** derivative
    return root**derivative * (
        trig[0] + c2 * trig[1] + c3 * exp_sign * decay_low + c4 * decay_high
    )


def _quadrature(scanner: Scanner, pieces: int) -> tuple[Array, Array]:
    marks = sorted(
        {
            0.0,
            scanner.tube.length_m,
            *(s.start_m for s in scanner.sections),
            *(s.end_m for s in scanner.sections),
        }
    )
    gx, gw = np.polynomial.legendre.leggauss(12)
    points, weights = [], []
    for low, high in itertools.pairwise(marks):
        if high - low <= 0:
            continue
        count = max(2, round(pieces * (high - low) / scanner.tube.length_m))
        edges = np.linspace(low, high, count + 1)
        half = np.diff(edges)[:, None] / 2
        points.append((edges[:-1, None] + half * (gx[None, :] + 1)).ravel())
        weights.append((half * gw[None, :]).ravel())
    return np.concatenate(points), np.concatenate(weights)


def _discretize_ritz(scanner: Scanner, terms: int) -> DiscreteShell:
    if terms < 1:
        message = f"terms must be >= 1, got {terms}"
        raise ModelError(message)
    co = ShellCoefficients.of(scanner)
    length = co.length_m
    gamma = beam_roots("clamped_free", terms)
    zeta = beam_roots("clamped_clamped", terms)

    def u_basis(z: Array, derivative: int) -> Array:
        x = np.asarray(z) / length
        columns = [
            (length / root)
            * beam_function(root, i + 1, x, derivative + 1)
            / length ** (derivative + 1)
            for roots in (gamma, zeta)
            for i, root in enumerate(roots)
        ]
        return np.stack(columns, axis=-1)

    # W = W' = 0 at the foot always and at a loaded top end; an unloaded top end is free, and
    # there the clamped-free functions are admissible in W too.
    free_top = scanner.load.kind == "none"
    w_roots = (gamma, zeta) if free_top else (zeta,)

    def w_basis(z: Array, derivative: int) -> Array:
        x = np.asarray(z) / length
        columns = [
            beam_function(root, i + 1, x, derivative) / length**derivative
            for roots in w_roots
            for i, root in enumerate(roots)
        ]
        return np.stack(columns, axis=-1)

    n_u, n_w = 2 * terms, terms * len(w_roots)
    size = n_u + n_w
    z, wq = _quadrature(scanner, pieces=max(40, 6 * terms))
    u0 = np.concatenate([u_basis(z, 0), np.zeros((len(z), n_w))], axis=1)
    u1 = np.concatenate([u_basis(z, 1), np.zeros((len(z), n_w))], axis=1)
    w0 = np.concatenate([np.zeros((len(z), n_u)), w_basis(z, 0)], axis=1)
    w2 = np.concatenate([np.zeros((len(z), n_u)), w_basis(z, 2)], axis=1)

    def form(left: Array, right: Array) -> Array:
        return np.asarray((left * wq[:, None]).T @ right)

    stiffness = co.stiffness_n * (
        form(u1, u1)
        - co.a_m * (form(u1, w2) + form(w2, u1))
        + co.b_m2 * form(w2, w2)
        + co.c_per_m2 * form(w0, w0)
        + co.d_per_m * (form(u1, w0) + form(w0, u1))
    )
    tip = np.concatenate([u_basis(np.asarray([length]), 0)[0], np.zeros(n_w)])
    mass = co.mass_per_length_kg_m * (form(u0, u0) + form(w0, w0)) + co.tip_mass_kg * np.outer(
        tip, tip
    )
    loads = np.zeros((size, scanner.n_sections))
    for j, section in enumerate(scanner.sections):
        ends = u_basis(np.asarray([section.start_m, section.end_m]), 0)
        loads[:n_u, j] = co.axial_force_n_per_v * (ends[1] - ends[0])
        inside = (z >= section.start_m) & (z <= section.end_m)
        loads[n_u:, j] = co.radial_load_n_per_m_v * (wq[inside] @ w0[inside, n_u:])
    # Remove near-dependent directions: orthonormalise against the mass matrix.
    values, vectors = scipy.linalg.eigh(mass)
    keep = values > values.max() * 1e-11
    transform = vectors[:, keep] / np.sqrt(values[keep])

    def evaluate(points: Array) -> tuple[Array, Array]:
        points = np.atleast_1d(np.asarray(points, dtype=float))
        u = np.concatenate([u_basis(points, 0), np.zeros((len(points), n_w))], axis=1)
        w = np.concatenate([np.zeros((len(points), n_u)), w_basis(points, 0)], axis=1)
        return u @ transform, w @ transform

    reduced_k = transform.T @ stiffness @ transform
    return DiscreteShell(
        method="ritz",
        stiffness=(reduced_k + reduced_k.T) / 2,
        mass=np.eye(transform.shape[1]),
        loads=transform.T @ loads,
        output=tip @ transform,
        evaluate=evaluate,
        coefficients=co,
        quadrature=(z, wq),
        sampled=(u0 @ transform, w0 @ transform),
        dropped=int(size - keep.sum()),
    )


def discretize(
    scanner: Scanner, method: str = "fe", *, elements: int = 80, terms: int = 24
) -> DiscreteShell:
    """Discretise the shell model of ``scanner``.

    Parameters
    ----------
    method
        ``fe``, ``ritz``, ``rod`` (w = 0) or ``radial`` (u = 0).
    elements
        Approximate number of finite elements along the tube (FE methods); every section
        end gets a node.
    terms
        Number of beam functions of each family (Ritz).
    """
    if method not in METHODS:
        message = f"method must be one of {', '.join(METHODS)}, got {method!r}"
        raise ModelError(message)
    if method == "ritz":
        return _discretize_ritz(scanner, terms)
    return _discretize_fe(scanner, method, elements)


@dataclass(frozen=True)
class ShellModes:
    """Natural modes of a discretised shell.

    Attributes
    ----------
    natural_frequency_hz
        Ascending, (n_modes,).
    vectors
        Mass-normalised coordinates, (n, n_modes): ``vectors.T @ mass @ vectors = I``.
    axial_fraction
        Share of the kinetic energy in axial motion (tip mass included), (n_modes,).
    character
        ``axial`` (share >= 0.9), ``radial`` (share <= 0.1) or ``mixed``.
    modal_mass_kg
        Paper's modal mass mu = rho A ∫ (U^2 + W^2) dz + m_l U(L)^2 with each shape scaled
        to a largest displacement of 1, (n_modes,).
    tip_displacement
        U_i(L) of the mass-normalised modes, (n_modes,).
    """

    model: DiscreteShell
    natural_frequency_hz: Array
    vectors: Array
    axial_fraction: Array
    character: tuple[str, ...]
    modal_mass_kg: Array
    tip_displacement: Array

    @property
    def count(self) -> int:
        """Number of modes."""
        return len(self.natural_frequency_hz)

    def shapes(self, z: Array) -> tuple[Array, Array]:
        """Mode shapes U_i(z), W_i(z) of the mass-normalised modes, each (len(z), n_modes)."""
        u, w = self.model.evaluate(np.asarray(z, dtype=float))
        return u @ self.vectors, w @ self.vectors

    def generalized_forces(self) -> Array:
        """Gamma_ij = phi_i . f_j, per volt of section j, (n_modes, n_sections), in N/V."""
        return np.asarray(self.vectors.T @ self.model.loads)


def solve_modes(model: DiscreteShell, n_modes: int = 20) -> ShellModes:
    """The ``n_modes`` lowest modes of ``model``: K x = omega^2 M x, dense solve."""
    if not 1 <= n_modes <= model.size:
        message = f"n_modes must be in [1, {model.size}] for this model, got {n_modes}"
        raise ModelError(message)
    indices = [0, n_modes - 1]
    if model.method == "ritz":  # the Ritz basis is already mass-orthonormal
        values, vectors = scipy.linalg.eigh(model.stiffness, subset_by_index=indices)
    else:
        values, vectors = scipy.linalg.eigh(model.stiffness, model.mass, subset_by_index=indices)
    if np.any(values <= 0):
        message = f"non-positive eigenvalue {values.min():.3e}: the model is not restrained"
        raise ModelError(message)
    frequency = np.sqrt(values) / (2 * math.pi)
    co = model.coefficients
    _, weights = model.quadrature
    u_basis, w_basis = model.sampled
    u, w = u_basis @ vectors, w_basis @ vectors
    tip = model.output @ vectors
    kinetic_u = co.mass_per_length_kg_m * (weights @ u**2) + co.tip_mass_kg * tip**2
    kinetic_w = co.mass_per_length_kg_m * (weights @ w**2)
    share = kinetic_u / (kinetic_u + kinetic_w)
    character = tuple(
        "axial" if s >= AXIAL_LIMIT else "radial" if s <= RADIAL_LIMIT else "mixed" for s in share
    )
    peak = np.maximum(np.maximum(np.abs(u).max(axis=0), np.abs(tip)), np.abs(w).max(axis=0))
    modal_mass = 1.0 / peak**2
    return ShellModes(
        model=model,
        natural_frequency_hz=frequency,
        vectors=vectors,
        axial_fraction=share,
        character=character,
        modal_mass_kg=modal_mass,
        tip_displacement=tip,
    )

"""Axisymmetric finite-element model of tube, flexible disk and flexible base (paper 2.5, 3).

Two-dimensional linear elasticity in (r, z) with quadratic (9-node) quadrilaterals
(scikit-fem), strains (eps_rr, eps_tt, eps_zz, gamma_rz) = (du_r/dr, u_r/r, du_z/dz,
du_r/dz + du_z/dr) and energies integrated with the weight 2 pi r. Regions:

- the tube, PIC151 as a transversely isotropic solid poled along r, at constant field
  (c^E; axis 3 = r, the (theta, z) plane isotropic);
- a steel disk bonded to the free end, radius larger than the tube's (the paper's load);
- optionally a solid steel base of given length and radius under the tube, fixed at its far
  end; without it the tube's foot is fixed.

Actuation: the electrodes of section j at voltage V give the cylindrical-capacitor field
E_r = -V / (r ln(r_o / r_i)) over the section (the sign makes a positive voltage extend the
tube, as in the 1D model); the load is the virtual work of the piezo stress e^T E,
f_j(v) = int (e33 eps_rr + e31 (eps_tt + eps_zz)) E_r 2 pi r dr dz. The output is u_z at the
top centre of the disk. Modes come from a sparse shift-invert eigensolver; results are cached
on disk, keyed by a hash of everything that defines them (:func:`clear_cache`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import threading
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from ..arrays import Array
from ..errors import ModelError
from .materials import ELASTIC_MATERIALS, ElasticMaterial, PiezoMaterial
from .modal import ModalModel
from .scanner import Scanner

__all__ = [
    "AxisymmetricModel",
    "cache_dir",
    "clear_cache",
    "plate_frequencies",
    "solve_axisymmetric",
]

VERSION = 2


def cache_dir() -> Path:
    """Folder of cached solutions (``TUBE_MODAL_CACHE`` overrides it)."""
    root = os.environ.get("TUBE_MODAL_CACHE") or Path.home() / ".cache" / "tube_modal_ros"
    return Path(root) / "axisymmetric"


def clear_cache() -> int:
    """Delete every cached solution; returns how many were removed."""
    folder = cache_dir()
    count = 0
    for path in folder.glob("*.npz") if folder.is_dir() else []:
        path.unlink()
        count += 1
    return count


def _piezo_matrix(m: PiezoMaterial) -> Array:
    """c^E in the order (rr, tt, zz, rz) for poling along r."""
    return np.array(
        [
            [m.c33_e_pa, m.c13_e_pa, m.c13_e_pa, 0.0],
            [m.c13_e_pa, m.c11_e_pa, m.c12_e_pa, 0.0],
            [m.c13_e_pa, m.c12_e_pa, m.c11_e_pa, 0.0],
            [0.0, 0.0, 0.0, m.c44_e_pa],
        ]
    )


def _isotropic_matrix(m: ElasticMaterial) -> Array:
    e, nu = m.youngs_modulus_pa, m.poisson_ratio
    lam = e * nu / ((1 + nu) * (1 - 2 * nu))
    mu = e / (2 * (1 + nu))
    return np.array(
        [
            [lam + 2 * mu, lam, lam, 0.0],
            [lam, lam + 2 * mu, lam, 0.0],
            [lam, lam, lam + 2 * mu, 0.0],
            [0.0, 0.0, 0.0, mu],
        ]
    )


def _grid(breaks: list[float], size: float) -> Array:
    points = [breaks[0]]
    for low, high in itertools.pairwise(breaks):
        if high - low <= 1e-12:
            continue
        count = max(1, math.ceil((high - low) / size - 1e-9))
        points.extend(np.linspace(low, high, count + 1)[1:])
    return np.asarray(points)


@dataclass(frozen=True)
class AxisymmetricModel:
    """Solved axisymmetric model: modes, per-section forcing and the tip output."""

    natural_frequency_hz: Array
    modal_gain: Array  # (modes, sections): u_z(top) * Gamma, in m/V (rad/s)^2
    static_m_per_v: Array  # direct static solve per section
    disk_share: Array  # share of the disk in the strain (deformation) energy per mode
    axial_share: Array  # share of axial motion in the tube's kinetic energy
    dofs: int
    elements: int

    def modal_model(self, scanner: Scanner) -> ModalModel:
        """As a :class:`ModalModel` with the scanner's damping and section names."""
        n = len(self.natural_frequency_hz)
        omega2 = (2 * math.pi * self.natural_frequency_hz) ** 2
        residual = self.static_m_per_v - self.modal_gain.T @ (1.0 / omega2)
        character = tuple(
            "disk" if d >= 0.5 else "axial" if a >= 0.9 else "radial" if a <= 0.1 else "mixed"
            for d, a in zip(self.disk_share, self.axial_share, strict=True)
        )
        return ModalModel(
            natural_frequency_hz=self.natural_frequency_hz,
            damping_ratio=np.asarray(scanner.damping.ratios(n)),
            modal_gain=self.modal_gain,
            residual_m_per_v=residual,
            input_names=scanner.section_names,
            character=character,
            load_mass_kg=scanner.load.mass_kg,
            method="axisymmetric",
        )


def _key(scanner: Scanner, element_size_m: float, n_modes: int) -> str:
    text = json.dumps(
        {"v": VERSION, "scanner": asdict(scanner), "h": element_size_m, "n": n_modes},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def solve_axisymmetric(
    scanner: Scanner,
    *,
    n_modes: int = 20,
    element_size_m: float | None = None,
    use_cache: bool = True,
) -> AxisymmetricModel:
    """Mesh, assemble and solve the axisymmetric model of ``scanner``.

    Parameters
    ----------
    n_modes
        Modes computed.
    element_size_m
        Target element edge; default a third of the wall thickness. Every section end, the
        tube's radii and the disk and base edges are mesh lines.
    use_cache
        Read and write the on-disk cache.
    """
    tube = scanner.tube
    size = element_size_m or tube.thickness_m / 3
    if not size > 0:
        message = f"element_size_m must be > 0, got {size!r}"
        raise ModelError(message)
    key = _key(scanner, size, n_modes)
    path = cache_dir() / f"{key}.npz"
    if use_cache and path.is_file():
        try:
            with np.load(path) as data:
                return AxisymmetricModel(
                    data["f"],
                    data["gain"],
                    data["static"],
                    data["disk"],
                    data["axial"],
                    int(data["dofs"]),
                    int(data["elements"]),
                )
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            pass  # not a whole cache file (another writer's, damaged): solved again below
    result = _solve(scanner, n_modes, size)
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        # Written whole under another name, then renamed: processes that solve the same model
        # at once (nodes starting together) never read half a file.
        partial = path.with_name(f"{path.stem}.{os.getpid()}.{threading.get_ident()}.npz")
        np.savez(
            partial,
            f=result.natural_frequency_hz,
            gain=result.modal_gain,
            static=result.static_m_per_v,
            disk=result.disk_share,
            axial=result.axial_share,
            dofs=result.dofs,
            elements=result.elements,
        )
        os.replace(partial, path)
    return result


def _solve(scanner: Scanner, n_modes: int, size: float) -> AxisymmetricModel:
    from skfem import Basis, BilinearForm, ElementQuad2, ElementVector, LinearForm, MeshQuad, asm

    tube, load, base = scanner.tube, scanner.load, scanner.base
    ri, ro, length = tube.inner_radius_m, tube.outer_radius_m, tube.length_m
    disk = load.kind == "disk" and load.material is not None
    rd = load.radius_m if disk else 0.0
    td = load.thickness_m if disk else 0.0
    lb = base.length_m
    rb = base.radius_m if lb > 0 else 0.0
    r_breaks = sorted({0.0, ri, ro, rd, rb} - ({0.0} if not (disk or lb > 0) else set()))
    if not (disk or lb > 0):
        r_breaks = [ri, ro]
    z_breaks = sorted(
        {
            -lb,
            0.0,
            length,
            length + td,
            *(s.start_m for s in scanner.sections),
            *(s.end_m for s in scanner.sections),
        }
    )
    r = _grid(r_breaks, size)
    z = _grid(z_breaks, size)
    mesh = MeshQuad.init_tensor(r, z)
    centre = mesh.p[:, mesh.t].mean(axis=1)
    cr, cz = centre
    in_tube = (cr > ri) & (cr < ro) & (cz > 0) & (cz < length)
    in_disk = (cr < rd) & (cz > length) & (cz < length + td) if disk else np.zeros_like(cr, bool)
    in_base = (cr < rb) & (cz < 0) & (cz > -lb) if lb > 0 else np.zeros_like(cr, bool)
    keep = in_tube | in_disk | in_base
    mesh = mesh.remove_elements(np.nonzero(~keep)[0])
    centre = mesh.p[:, mesh.t].mean(axis=1)
    cr, cz = centre
    regions = {
        "tube": np.nonzero((cr > ri) & (cr < ro) & (cz > 0) & (cz < length))[0],
        "disk": np.nonzero(cz > length)[0],
        "base": np.nonzero(cz < 0)[0],
    }
    element = ElementVector(ElementQuad2())
    full = Basis(mesh, element)
    steel = ELASTIC_MATERIALS["steel"]
    materials = {
        "tube": (_piezo_matrix(scanner.material), scanner.material.density_kg_m3),
        "disk": (
            _isotropic_matrix(load.material or steel),
            (load.material or steel).density_kg_m3,
        ),
        "base": (
            _isotropic_matrix(base.material or steel),
            (base.material or steel).density_kg_m3,
        ),
    }

    stiffness, mass, kinetic, strain = _assemble(mesh, element, regions, materials)
    size_dofs = full.N
    if load.kind == "mass":
        # A rigid mass bonded to the top face: its mass spread over the face (2 pi r
        # weighted), moving with the face axially.
        from skfem import FacetBasis

        top_face = mesh.facets_satisfying(lambda x: np.isclose(x[1], length))
        face_area = math.pi * (ro**2 - ri**2)
        areal = load.mass_kg / face_area

        @BilinearForm
        def tip_form(u, v, w):  # type: ignore[no-untyped-def]
            return 2 * math.pi * w.x[0] * areal * u[1] * v[1]

        mass = mass + asm(tip_form, FacetBasis(mesh, element, facets=top_face))

    @BilinearForm
    def axial_mass(u, v, w):  # type: ignore[no-untyped-def]
        return 2 * math.pi * w.x[0] * u[1] * v[1]

    tube_basis = Basis(mesh, element, elements=regions["tube"])
    tube_axial = asm(axial_mass, tube_basis) * scanner.material.density_kg_m3
    m = scanner.material
    log_ratio = math.log(ro / ri)
    loads = np.zeros((size_dofs, scanner.n_sections))
    cz_tube = cz[regions["tube"]]
    for j, section in enumerate(scanner.sections):
        inside = regions["tube"][(cz_tube > section.start_m) & (cz_tube < section.end_m)]
        basis = Basis(mesh, element, elements=inside)

        @LinearForm
        def f_form(v, w):  # type: ignore[no-untyped-def]
            radius = w.x[0]
            field = -1.0 / (radius * log_ratio)
            ev = _strain(v, radius)
            work = m.e33_c_m2 * ev[0] + m.e31_c_m2 * (ev[1] + ev[2])
            return 2 * math.pi * radius * work * field

        loads[:, j] = asm(f_form, basis)
    # Boundary conditions: the foot (tube or base) fixed, u_r = 0 on the axis.
    bottom = -lb if lb > 0 else 0.0
    nodes_fixed = np.nonzero(np.abs(mesh.p[1] - bottom) < 1e-12)[0]
    nodes_axis = np.nonzero(np.abs(mesh.p[0]) < 1e-12)[0]
    foot = mesh.facets_satisfying(lambda x: np.isclose(x[1], bottom))
    held = [full.nodal_dofs[:, nodes_fixed].ravel(), full.get_dofs(foot).all()]
    if nodes_axis.size:
        axis = mesh.facets_satisfying(lambda x: np.isclose(x[0], 0.0))
        held += [full.nodal_dofs[0, nodes_axis], full.get_dofs(axis).all("u^1")]
    fixed = np.unique(np.concatenate(held))
    free = np.setdiff1d(np.arange(size_dofs), fixed)
    k_free = stiffness[free][:, free].tocsc()
    m_free = mass[free][:, free].tocsc()
    top = length + td
    target = np.argmin(
        (mesh.p[0] - 0.0 if (disk or lb > 0) else mesh.p[0] - ri) ** 2 + (mesh.p[1] - top) ** 2
    )
    output = np.zeros(size_dofs)
    output[full.nodal_dofs[1, target]] = 1.0
    output = output[free]
    f_free = loads[free]
    count = min(n_modes, k_free.shape[0] - 2)
    values, vectors = scipy.sparse.linalg.eigsh(k_free, k=count, M=m_free, sigma=0.0, which="LM")
    order = np.argsort(values)
    values, vectors = values[order], vectors[:, order]
    norms = np.sqrt(np.einsum("ij,ij->j", vectors, m_free @ vectors))
    vectors = vectors / norms
    static = output @ scipy.sparse.linalg.spsolve(k_free, f_free)
    gain = (output @ vectors)[:, None] * (vectors.T @ f_free)
    # A disk mode is one whose deformation energy is mostly in the disk (a disk that moves
    # rigidly with the tube carries kinetic energy but no strain energy).
    strain_total = np.einsum("ij,ij->j", vectors, k_free @ vectors)
    disk_stiffness = strain.get("disk")
    disk_share = (
        np.einsum("ij,ij->j", vectors, disk_stiffness[free][:, free] @ vectors) / strain_total
        if disk_stiffness is not None
        else np.zeros(count)
    )
    tube_mass = kinetic["tube"][free][:, free]
    tube_total = np.einsum("ij,ij->j", vectors, tube_mass @ vectors)
    tube_z = np.einsum("ij,ij->j", vectors, tube_axial[free][:, free] @ vectors)
    return AxisymmetricModel(
        natural_frequency_hz=np.sqrt(values) / (2 * math.pi),
        modal_gain=gain,
        static_m_per_v=np.atleast_1d(static),
        disk_share=disk_share,
        axial_share=tube_z / tube_total,
        dofs=int(free.size),
        elements=int(mesh.t.shape[1]),
    )


def _strain(u, radius):  # type: ignore[no-untyped-def]
    """(eps_rr, eps_tt, eps_zz, gamma_rz) of an axisymmetric displacement field."""
    return [u.grad[0][0], u[0] / radius, u.grad[1][1], u.grad[0][1] + u.grad[1][0]]


def _assemble(mesh, element, regions, materials):  # type: ignore[no-untyped-def]
    """Stiffness, mass, per-region mass and per-region stiffness matrices (2 pi r weighted)
    over ``regions``."""
    from skfem import Basis, BilinearForm, asm

    size = Basis(mesh, element).N
    stiffness = scipy.sparse.csr_matrix((size, size))
    mass = scipy.sparse.csr_matrix((size, size))
    kinetic = {}
    strain = {}
    for name, elements in regions.items():
        if elements.size == 0:
            continue
        c, rho = materials[name]
        basis = Basis(mesh, element, elements=elements)

        @BilinearForm
        def k_form(u, v, w, c=c):  # type: ignore[no-untyped-def]
            radius = w.x[0]
            eu, ev = _strain(u, radius), _strain(v, radius)
            total = 0.0
            for a in range(4):
                for b in range(4):
                    if c[a, b] != 0.0:
                        total = total + c[a, b] * eu[a] * ev[b]
            return 2 * math.pi * radius * total

        @BilinearForm
        def m_form(u, v, w, rho=rho):  # type: ignore[no-untyped-def]
            return 2 * math.pi * w.x[0] * rho * (u[0] * v[0] + u[1] * v[1])

        region_stiffness = asm(k_form, basis)
        stiffness = stiffness + region_stiffness
        strain[name] = region_stiffness
        region_mass = asm(m_form, basis)
        mass = mass + region_mass
        kinetic[name] = region_mass
    return stiffness, mass, kinetic, strain


def plate_frequencies(
    radius_m: float,
    thickness_m: float,
    material: ElasticMaterial,
    n_modes: int = 2,
    element_size_m: float | None = None,
) -> Array:
    """Axisymmetric natural frequencies of a solid circular plate clamped at its rim (Hz)."""
    from skfem import Basis, ElementQuad2, ElementVector, MeshQuad

    size = element_size_m or thickness_m / 2
    mesh = MeshQuad.init_tensor(_grid([0.0, radius_m], size), _grid([0.0, thickness_m], size))
    element = ElementVector(ElementQuad2())
    basis = Basis(mesh, element)
    regions = {"plate": np.arange(mesh.t.shape[1])}
    stiffness, mass, _, _ = _assemble(
        mesh, element, regions, {"plate": (_isotropic_matrix(material), material.density_kg_m3)}
    )
    rim = mesh.facets_satisfying(lambda x: np.isclose(x[0], radius_m))
    axis = mesh.facets_satisfying(lambda x: np.isclose(x[0], 0.0))
    fixed = np.unique(np.concatenate([basis.get_dofs(rim).all(), basis.get_dofs(axis).all("u^1")]))
    free = np.setdiff1d(np.arange(basis.N), fixed)
    values = scipy.sparse.linalg.eigsh(
        stiffness[free][:, free].tocsc(),
        k=n_modes + 4,
        M=mass[free][:, free].tocsc(),
        sigma=0.0,
        which="LM",
        return_eigenvectors=False,
    )
    return np.sort(np.sqrt(values))[:n_modes] / (2 * math.pi)

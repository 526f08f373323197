"""The FE model: a TET10 mesh with materials, sets, anchors, springs, constraints and loads.

DOF order: ``3 * node + component`` for the mesh nodes, then ``3 * (n_nodes + k) + component``
for anchor ``k``. Loads are assembled into one vector; prescribed DOFs are listed with values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from biofoot.errors import InputError
from biofoot.fem.mesh import TetMesh
from biofoot.fem.sets import Selection, facet_quadrature, node_weights

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Anchor:
    """An extra 3-DOF point: position ``at`` (3,) mm, ``fixed`` (3,) bool, ``force`` (3,) N."""

    name: str
    at: np.ndarray
    fixed: np.ndarray
    force: np.ndarray


@dataclass(frozen=True)
class SpringEnd:
    """A spring end: the weighted mean of ``nodes`` (global node/anchor ids) at ``point`` mm."""

    label: str
    nodes: np.ndarray
    weights: np.ndarray
    point: np.ndarray


@dataclass(frozen=True)
class Spring:
    """Linear axial spring (N/mm) from end ``a`` to end ``b``; force > 0 in tension."""

    name: str
    a: SpringEnd
    b: SpringEnd
    stiffness: float
    tension_only: bool = False

    @property
    def direction(self) -> np.ndarray:
        d = self.b.point - self.a.point
        return d / np.linalg.norm(d)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b.point - self.a.point))


@dataclass(frozen=True)
class Support:
    """An elastic support: a spring to ground at every node of a set.

    Each node ``i`` of ``nodes`` (k,) gets the force ``-matrix @ u_i`` (N), ``matrix`` (3, 3)
    N/mm: ``stiffness * I``, or ``stiffness * (I - n n^T)`` when the direction ``n`` is left
    free (a sliding support that carries no force along ``n``).
    """

    name: str
    nodes: np.ndarray
    matrix: np.ndarray

    def sparse(self, n_dofs: int) -> sp.csr_matrix:
        """The support stiffness over all DOFs, (n_dofs, n_dofs) N/mm."""
        d = (3 * self.nodes[:, None] + np.arange(3)).ravel()
        rows = np.repeat(d.reshape(-1, 3), 3, axis=1).ravel()
        cols = np.tile(d.reshape(-1, 3), (1, 3)).ravel()
        vals = np.tile(self.matrix.ravel(), len(self.nodes))
        return sp.csr_matrix((vals, (rows, cols)), shape=(n_dofs, n_dofs))

    def reaction(self, u: np.ndarray) -> np.ndarray:
        """Total force (3,) N of the support on the model for nodal displacements u (n, 3)."""
        return -(u[self.nodes] @ self.matrix.T).sum(axis=0)


@dataclass(frozen=True)
class SolverOptions:
    name: str = "auto"
    tol: float = 1e-8
    maxiter: int = 1000
    nullspace: bool = True
    #: also give each stiff region (E >= STIFF_RATIO x the softest) its own six rigid-body
    #: modes in the AMG near-nullspace (piecewise rigid bones in soft tissue)
    region_modes: bool = False
    #: p-multigrid CG: deflate each stiff region's six rigid-body modes (a coarse space of
    #: piecewise rigid bones solved exactly at every iteration, A-DEF2 of Tang et al. 2009;
    #: real foot: 167 -> 68 CG iterations for the confirming solve, docs/foot_model.md; off by
    #: default: two runs then differ at round-off, 8e-10 mm, cause not found yet)
    deflate: bool = False


@dataclass(frozen=True)
class Model:
    """Everything a solve needs (arrays in mm, N, MPa)."""

    mesh: TetMesh
    E: np.ndarray
    nu: np.ndarray
    sets: dict[str, Selection] = field(default_factory=dict)
    anchors: tuple[Anchor, ...] = ()
    springs: tuple[Spring, ...] = ()
    fixed_dofs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    fixed_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bc_dofs: dict[str, np.ndarray] = field(default_factory=dict)
    load: np.ndarray | None = None
    solver: SolverOptions = field(default_factory=SolverOptions)
    name: str = "model"
    region_material: dict[str, str] = field(default_factory=dict)
    write_vtu: bool = True
    rigid_body: np.ndarray | None = None  # (m,) body index per element, -1 deformable
    rigid_names: tuple[str, ...] = ()
    supports: tuple[Support, ...] = ()
    contacts: tuple = ()  # of biofoot.fem.contact.Contact

    @property
    def n_dofs(self) -> int:
        return 3 * (self.mesh.n_nodes + len(self.anchors))

    @property
    def f(self) -> np.ndarray:
        return np.zeros(self.n_dofs) if self.load is None else self.load


# ---- constraints -----------------------------------------------------------------------------


def dofs_of(nodes: np.ndarray, comps: list[int]) -> np.ndarray:
    """DOF ids (k * len(comps),) of nodes and component indices."""
    return (3 * np.asarray(nodes)[:, None] + np.asarray(comps)[None, :]).ravel()


def normal_axis(nodes: np.ndarray, sel: Selection, where: str) -> int:
    """Axis (0, 1, 2) parallel to every facet normal of ``sel``; InputError otherwise."""
    if not sel.is_facets:
        raise InputError(f"{where}'normal' needs a facet set; {sel.name!r} is a node set")
    _, nA = facet_quadrature(nodes, sel.facets)
    n = nA.sum(axis=1)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    axis = int(np.argmax(np.abs(n).mean(axis=0)))
    if np.min(np.abs(n[:, axis])) < 1 - 1e-6:
        raise InputError(
            f"{where}'normal' needs facets in a plane normal to x, y or z; set {sel.name!r} "
            "is not (prescribe components instead)"
        )
    return axis


def merge_constraints(
    parts: list[tuple[str, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray]:
    """Combine (label, dofs, values) lists; conflicting values on one DOF are an InputError."""
    if not parts:
        return np.zeros(0, np.int64), np.zeros(0)
    dofs = np.concatenate([p[1] for p in parts]).astype(np.int64)
    vals = np.concatenate([p[2] for p in parts]).astype(float)
    order = np.lexsort((vals, dofs))
    d, v = dofs[order], vals[order]
    clash = np.flatnonzero((d[1:] == d[:-1]) & (v[1:] != v[:-1]))
    if len(clash):
        dof = int(d[clash[0]])
        labels = [p[0] for p in parts if dof in set(p[1].tolist())]
        raise InputError(
            f"node {dof // 3} component {AXES[dof % 3]} is prescribed twice with different "
            f"values ({v[clash[0]]} and {v[clash[0] + 1]}) by {', '.join(labels)}"
        )
    keep = np.concatenate([[True], d[1:] != d[:-1]])
    return d[keep], v[keep]


# ---- loads -----------------------------------------------------------------------------------


def add_set_force(f: np.ndarray, nodes: np.ndarray, sel: Selection, force: np.ndarray) -> None:
    """Add a resultant force (3,) N spread over a set (uniform traction on facets)."""
    ids, w = node_weights(nodes, sel)
    f[dofs_of(ids, [0, 1, 2])] += (w[:, None] * force[None, :]).ravel()


def add_facet_traction(
    f: np.ndarray,
    nodes: np.ndarray,
    facets: np.ndarray,
    traction: np.ndarray | None,
    pressure: float | None = None,
) -> None:
    """Add consistent loads of a traction (3,) MPa or a pressure (MPa, along -normal)."""
    N, nA = facet_quadrature(nodes, facets)
    if pressure is not None:
        vec = -pressure * nA  # (f, nq, 3)
    else:
        vec = np.linalg.norm(nA, axis=-1)[:, :, None] * np.asarray(traction)[None, None, :]
    loads = np.einsum("qa,fqc->fac", N, vec)  # (f, 6, 3)
    np.add.at(f, 3 * facets[:, :, None] + np.arange(3), loads)

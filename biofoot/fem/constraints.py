"""Prescribed DOFs on a block-sparse matrix, and detection of free rigid-body modes."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from biofoot.errors import InputError
from biofoot.fem.model import Model
from biofoot.fem.solvers import rigid_modes
from biofoot.fem.springs import spring_vector

log = logging.getLogger(__name__)

MODE_NAMES = (
    "translation x",
    "translation y",
    "translation z",
    "rotation about x",
    "rotation about y",
    "rotation about z",
)
#: an eigenvalue of the rigid-mode energy below this fraction of the largest is a free mode
FREE_MODE_REL = 1e-10


def bsr_rows(K: sp.bsr_matrix, block_rows: np.ndarray) -> sp.bsr_matrix:
    """Copy of some block rows of a BSR matrix, shape (3 * len(block_rows), K.shape[1])."""
    start, stop = K.indptr[block_rows], K.indptr[block_rows + 1]
    counts = stop - start
    take = np.repeat(start - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(
        counts.sum()
    )
    indptr = np.concatenate([[0], np.cumsum(counts)])
    return sp.bsr_matrix(
        (K.data[take], K.indices[take], indptr), shape=(3 * len(block_rows), K.shape[1])
    )


def eliminate(K: sp.bsr_matrix, dofs: np.ndarray) -> None:
    """Zero the rows and columns of ``dofs`` in place, keeping their diagonal entries."""
    n = K.shape[0] // 3
    fixed = np.zeros(3 * n, bool)
    fixed[dofs] = True
    rows = np.repeat(np.arange(n), np.diff(K.indptr))
    rf = fixed.reshape(n, 3)[rows]  # (nnzb, 3)
    cf = fixed.reshape(n, 3)[K.indices]
    mask = rf[:, :, None] | cf[:, None, :]
    diag = (rows == K.indices)[:, None, None] & np.eye(3, dtype=bool)[None]
    K.data[mask & ~diag] = 0.0


def set_zero_diagonal(K: sp.bsr_matrix, dofs: np.ndarray, value: float) -> sp.bsr_matrix:
    """``K`` with the zero diagonal entries of ``dofs`` set to ``value``.

    In place when none is zero (the usual case); otherwise a diagonal matrix is added (this
    happens only for anchors that no active spring touches).
    """
    d = K.diagonal()
    zero = dofs[d[dofs] == 0]
    if len(zero) == 0:
        return K
    D = sp.csr_matrix((np.full(len(zero), value), (zero, zero)), shape=K.shape)
    return sp.bsr_matrix(K + D.tobsr(blocksize=(3, 3)), blocksize=(3, 3))


def part_labels(model: Model) -> tuple[int, np.ndarray]:
    """Connected parts of the element graph: count and label (n_nodes,), -1 for unused nodes."""
    mesh = model.mesh
    m, n = mesh.n_elements, mesh.n_nodes
    inc = sp.csr_matrix(
        (np.ones(mesh.elements.size), (np.repeat(np.arange(m), 10), mesh.elements.ravel())),
        shape=(m, n),
    )
    g = sp.bmat([[None, inc], [inc.T, None]], format="csr")
    count, labels = connected_components(g, directed=False)
    node_lab = labels[m:]
    used = np.zeros(n, bool)
    used[mesh.elements.ravel()] = True
    el_lab = labels[:m]
    parts = np.unique(el_lab)
    remap = -np.ones(count, np.int64)
    remap[parts] = np.arange(len(parts))
    out = remap[node_lab]
    out[~used] = -1
    return len(parts), out


def check_constrained(
    model: Model, stiffness_scale: float, extra: sp.spmatrix | None = None
) -> None:
    """Raise InputError naming the free rigid-body modes of any part or anchor.

    A part's rigid modes cost no elastic energy, so a mode is free when neither a prescribed
    DOF nor a spring restrains it: the smallest eigenvalues of ``R^T (S + a P) R`` (springs S,
    prescribed-DOF projector P, rigid modes R of all parts and anchors) are checked;
    ``extra`` (n_dofs, n_dofs) is any further stiffness (e.g. contact in its first state).
    """
    mesh = model.mesh
    nparts, lab = part_labels(model)
    labels = []
    n_dofs = model.n_dofs
    blocks = []  # (dof rows, mode matrix) per part/anchor
    for p in range(nparts):
        nodes = np.flatnonzero(lab == p)
        B = rigid_modes(mesh.nodes[nodes])
        blocks.append(((3 * nodes[:, None] + np.arange(3)).ravel(), B))
        regs = sorted(
            name
            for name, rid in mesh.region_names.items()
            if np.any(mesh.region[_elements_of(model, lab, p)] == rid)
        )
        labels += [(f"part {p + 1} (regions {', '.join(regs)})", MODE_NAMES[i]) for i in range(6)]
    for k, a in enumerate(model.anchors):
        d = 3 * (mesh.n_nodes + k) + np.arange(3)
        blocks.append((d, np.eye(3)))
        labels += [(f"anchor {a.name!r}", MODE_NAMES[i]) for i in range(3)]
    nm = sum(b[1].shape[1] for b in blocks)
    # sparse R (n_dofs, nm)
    rr, cc, vv = [], [], []
    off = 0
    for d, B in blocks:
        r_idx, c_idx = np.nonzero(B)
        rr.append(d[r_idx])
        cc.append(off + c_idx)
        vv.append(B[r_idx, c_idx])
        off += B.shape[1]
    R = sp.csr_matrix(
        (np.concatenate(vv), (np.concatenate(rr), np.concatenate(cc))), shape=(n_dofs, nm)
    )
    H = np.zeros((nm, nm))
    for s in model.springs:
        d, g = spring_vector(s)
        v = R[d].T @ g
        H += s.stiffness * np.outer(v, v)
    for sup in model.supports:
        Rs = R[(3 * sup.nodes[:, None] + np.arange(3)).ravel()]
        Ms = sp.kron(sp.eye(len(sup.nodes)), sp.csr_matrix(sup.matrix), format="csr")
        H += np.asarray((Rs.T @ (Ms @ Rs)).todense())
    if extra is not None:
        H += np.asarray((R.T @ (extra @ R)).todense())
    Rc = R[model.fixed_dofs].toarray()
    H += stiffness_scale * Rc.T @ Rc
    w, V = np.linalg.eigh(H)
    scale = max(float(w.max()), stiffness_scale)
    free = np.flatnonzero(w <= FREE_MODE_REL * scale)
    if len(free) == 0:
        return
    names: dict[str, list[str]] = {}
    for i in free:
        v = V[:, i]
        for j in np.flatnonzero(np.abs(v) >= 0.3 * np.abs(v).max()):
            names.setdefault(labels[j][0], [])
            if labels[j][1] not in names[labels[j][0]]:
                names[labels[j][0]].append(labels[j][1])
    desc = "; ".join(f"{k}: {', '.join(sorted(v, key=MODE_NAMES.index))}" for k, v in names.items())
    raise InputError(
        f"under-constrained model: {len(free)} free rigid-body mode(s): {desc}. "
        "Add boundary conditions, springs to fixed anchors, or fix anchor components."
    )


def _elements_of(model: Model, lab: np.ndarray, p: int) -> np.ndarray:
    return np.flatnonzero(lab[model.mesh.elements[:, 0]] == p)


def prescribed_dofs(model: Model, K: sp.spmatrix) -> tuple[np.ndarray, np.ndarray, float]:
    """The prescribed DOFs of a model with the nodes of no element held fixed, and the scale
    of the constrained diagonal.

    Parameters
    ----------
    model : Model
    K : sparse (N, N)
        The solid stiffness (N/mm).

    Returns
    -------
    fixed : (f,) int
        Sorted prescribed DOF ids (the model's, plus every DOF of an unused node).
    values : (f,) float
        Their prescribed values, mm (0 for unused nodes).
    scale : float
        Mean positive diagonal entry of ``K`` (N/mm): the diagonal given to prescribed DOFs
        whose row is empty.
    """
    fixed, uc = model.fixed_dofs, model.fixed_values
    diag = K.diagonal()
    scale = float(np.mean(diag[diag > 0]))
    unused = np.setdiff1d(np.arange(model.mesh.n_nodes), model.mesh.elements.ravel())
    if len(unused):
        log.warning("%d node(s) belong to no element; they are held fixed", len(unused))
        extra = (3 * unused[:, None] + np.arange(3)).ravel()
        keep = ~np.isin(extra, fixed)
        fixed = np.concatenate([fixed, extra[keep]])
        uc = np.concatenate([uc, np.zeros(keep.sum())])
        order = np.argsort(fixed)
        fixed, uc = fixed[order], uc[order]
    return fixed, uc, scale


@dataclass(frozen=True)
class Constrained:
    """A system with its prescribed DOFs applied (see :func:`constrain`).

    Attributes
    ----------
    A : bsr_matrix (N, N)
        The matrix with the prescribed rows and columns zeroed, their diagonal kept (or set to
        the scale where it was zero).
    b : (N,) or (N, k) float
        The right-hand side(s), lifted by the prescribed values; the prescribed entries hold
        ``diag x value`` so that the solution takes the prescribed values.
    rows : (r,) int
        Block rows holding a prescribed DOF.
    A_rows : bsr_matrix (3 r, N)
        Those block rows of the unconstrained matrix (for the reactions).
    """

    A: sp.bsr_matrix
    b: np.ndarray
    rows: np.ndarray
    A_rows: sp.bsr_matrix

    def reactions(self, x: np.ndarray, f: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """Reaction (f,) or (f, k) N at each prescribed DOF: ``(A x - f)`` of the unconstrained
        rows, for solution(s) ``x`` (N,) or (N, k) and load(s) ``f`` of the same shape."""
        dof_rows = (3 * self.rows[:, None] + np.arange(3)).ravel()
        r = np.asarray(self.A_rows @ x) - f[dof_rows]
        return r[3 * np.searchsorted(self.rows, fixed // 3) + fixed % 3]


def constrain(
    A: sp.bsr_matrix, f: np.ndarray, fixed: np.ndarray, values: np.ndarray, scale: float
) -> Constrained:
    """Apply prescribed DOFs to ``A x = f`` (``A`` is changed in place).

    Parameters
    ----------
    A : bsr_matrix (N, N), 3 x 3 blocks
        The system matrix (N/mm); its prescribed rows and columns are zeroed in place.
    f : (N,) or (N, k) float
        Load vector(s), N.
    fixed : (p,) int
        Sorted prescribed DOF ids.
    values : (p,) float
        Prescribed values, mm.
    scale : float
        Diagonal given to a prescribed DOF whose diagonal is zero (N/mm).
    """
    rows = np.unique(fixed // 3)
    A_rows = bsr_rows(A, rows)
    ufull = np.zeros(A.shape[0])
    ufull[fixed] = values
    lift = A @ ufull
    b = f - (lift if f.ndim == 1 else lift[:, None])
    eliminate(A, fixed)
    A = set_zero_diagonal(A, fixed, scale)
    d = A.diagonal()[fixed] * values
    b[fixed] = d if f.ndim == 1 else d[:, None]
    return Constrained(A, b, rows, A_rows)

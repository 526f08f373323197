"""Fast TET10 linear-elastic stiffness assembly (vectorised kernels, block-sparse output).

The basis and quadrature are scikit-fem's (``ElementTetP2``, ``get_quadrature(RefTet, 2)``);
element matrices are computed chunk by chunk with batched matrix products, only the 55 upper
node pairs of each element are kept, summed into 3x3 node blocks with ``np.bincount`` on a
precomputed node-pair pattern, and mirrored into a symmetric :class:`scipy.sparse.bsr_matrix`.
DOF order is node-major: ``3 * node + component``.
"""

from __future__ import annotations

import logging
from functools import cache

import numpy as np
import scipy.sparse as sp

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: quadrature degree for stiffness and body loads: gradients of P2 are linear on straight-edged
#: tetrahedra, so degree 2 (4 points) integrates the stiffness exactly
QUAD_DEGREE = 2
#: elements per kernel chunk (memory ~ 8 kB per element of temporaries)
KERNEL_CHUNK = 8192
#: elements per bincount batch (one bincount pass per 3x3 component)
BATCH = 65536
#: a Jacobian determinant below this fraction of (mean edge length)^3 is degenerate
DEGENERATE_REL = 1e-9

#: smallest accepted ratio of the Jacobian determinant's minimum to its maximum over an
#: element's nodes and quadrature points (1 on a straight-edged TET10; 0 with a mid-edge node
#: at the quarter point; 0.05 with it 0.262 of the edge from its corner)
JACOBIAN_RATIO_MIN = 0.05
#: reference coordinates of the 10 TET10 nodes (corners, then mid-edges in meshio order)
TET10_REFERENCE_NODES = np.array(
    [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.5, 0.0, 0.0],
        [0.5, 0.5, 0.0],
        [0.0, 0.5, 0.0],
        [0.0, 0.0, 0.5],
        [0.5, 0.0, 0.5],
        [0.0, 0.5, 0.5],
    ]
)

IA, IB = np.triu_indices(10)  # the 55 node pairs a <= b of one element


@cache
def reference_basis(degree: int = QUAD_DEGREE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P2 basis at the quadrature points of the reference tetrahedron.

    Returns
    -------
    N : (nq, 10) float
        Basis values.
    dN : (nq, 10, 3) float
        Reference gradients.
    w : (nq,) float
        Quadrature weights (summing to 1/6).
    """
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTet

    X, w = get_quadrature(RefTet, degree)
    return (*basis_at(X.T), w)


def basis_at(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P2 basis values (k, 10) and reference gradients (k, 10, 3) at reference points (k, 3)."""
    from skfem import ElementTetP2

    e = ElementTetP2()
    X = np.asarray(points, float).T
    vals, grads = zip(*(e.lbasis(X, i) for i in range(10)), strict=True)
    return np.stack(vals, axis=1), np.stack(grads, axis=0).transpose(2, 0, 1)


def jacobians(x: np.ndarray, dN: np.ndarray) -> np.ndarray:
    """Jacobians J[c, q, i, j] = d x_i / d xi_j, shape (c, nq, 3, 3), of elements x (c, 10, 3)."""
    return np.einsum("cai,qaj->cqij", x, dN)


def gradients(x: np.ndarray, dN: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Physical basis gradients (c, nq, 10, 3) and Jacobian determinants (c, nq)."""
    J = jacobians(x, dN)
    det = np.linalg.det(J)
    Jinv = np.linalg.inv(J)
    return np.einsum("qak,cqkj->cqaj", dN, Jinv), det


def check_elements(nodes: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """Jacobian determinants (m, nq) at the quadrature points; raise on bad elements.

    Inverted (det < 0) and degenerate (det ~ 0) elements are an InputError with their ids.
    On a curved TET10 the Jacobian varies inside the element and can vanish where no
    quadrature point is: a mid-edge node at the quarter point makes it zero at a corner (and
    the stresses there 500x too large) while the 4 quadrature points see nothing wrong. So
    the determinant is also evaluated at the 10 nodes, and an element whose smallest value
    over nodes and quadrature points is below :data:`JACOBIAN_RATIO_MIN` times its largest is
    refused, naming it.
    """
    _, dN, _ = reference_basis()
    _, dN_nodes = basis_at(TET10_REFERENCE_NODES)
    out = np.zeros((len(elements), dN.shape[0]))
    ratio = np.ones(len(elements))
    for s in range(0, len(elements), BATCH):
        x = nodes[elements[s : s + BATCH]]
        out[s : s + BATCH] = np.linalg.det(jacobians(x, dN))
        if elements.shape[1] == 10:
            at = np.hstack([out[s : s + BATCH], np.linalg.det(jacobians(x, dN_nodes))])
            ratio[s : s + BATCH] = at.min(axis=1) / np.maximum(at.max(axis=1), 1e-300)
    edge = np.linalg.norm(nodes[elements[:, 1]] - nodes[elements[:, 0]], axis=1)
    scale = np.maximum(np.mean(edge), 1e-300) ** 3
    inverted = np.flatnonzero(np.any(out < -DEGENERATE_REL * scale, axis=1))
    if len(inverted):
        raise InputError(
            f"{len(inverted)} inverted element(s) (negative Jacobian); element ids "
            f"{inverted[:10].tolist()}"
        )
    degenerate = np.flatnonzero(np.any(np.abs(out) <= DEGENERATE_REL * scale, axis=1))
    if len(degenerate):
        raise InputError(
            f"{len(degenerate)} degenerate element(s) (zero volume); element ids "
            f"{degenerate[:10].tolist()}"
        )
    distorted = np.flatnonzero(ratio < JACOBIAN_RATIO_MIN)
    if len(distorted):
        e = int(distorted[0])
        raise InputError(
            f"{len(distorted)} TET10 element(s) whose Jacobian vanishes or changes sign inside "
            f"(min/max det J over nodes and quadrature points < {JACOBIAN_RATIO_MIN}; a "
            f"mid-edge node near the quarter point?); element ids {distorted[:10].tolist()}, "
            f"element {e}: ratio {ratio[e]:.3g}"
        )
    return out


def lame(E: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lamé parameters (lambda, mu) in MPa from Young's modulus (MPa) and Poisson's ratio."""
    E, nu = np.asarray(E, float), np.asarray(nu, float)
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


@cache
def _pair_tensor(degree: int = QUAD_DEGREE) -> np.ndarray:
    """M[q, (k, l), p] = w_q dN[q, a_p, k] dN[q, b_p, l] for the 55 node pairs, (nq, 9, 55)."""
    _, dN, w = reference_basis(degree)
    M = np.einsum("q,qpk,qpl->qklp", w, dN[:, IA, :], dN[:, IB, :])
    return np.ascontiguousarray(M.reshape(len(w), 9, 55))


def element_blocks(
    x: np.ndarray, lam: np.ndarray, mu: np.ndarray, affine: bool = False
) -> np.ndarray:
    """Upper 3x3 node blocks of TET10 element stiffness matrices.

    With ``Jinv`` the inverse Jacobian, ``K[a,b,i,j] = sum_q det * sum_kl C[i,j,k,l] M[q,k,l,p]``
    where ``C = lam Q_ijkl + mu (Q_jikl + delta_ij Q_mmkl)`` and ``Q_ijkl = Jinv_ki Jinv_lj``:
    one BLAS matrix product per quadrature point (a single one for straight-edged elements,
    whose Jacobian is constant).

    Parameters
    ----------
    x : (c, 10, 3) float
        Element node coordinates, mm.
    lam, mu : (c,) float
        Lamé parameters, MPa.
    affine : bool
        All elements have straight edges (mid-edge nodes at edge midpoints).

    Returns
    -------
    (c, 3, 3, 55) float
        ``K[c, i, j, p]`` = block ``K_e[IA[p], IB[p]]`` entry (i, j), N/mm; row = component of
        node a (test function), column = component of node b.
    """
    _, dN, _ = reference_basis()
    M = _pair_tensor()
    if affine:
        M = M.sum(axis=0, keepdims=True)
        dN = dN[:1]
    J = jacobians(x, dN)  # (c, nq, 3, 3)
    det = np.linalg.det(J)
    Jinv = np.linalg.inv(J)
    c = len(x)
    K = np.zeros((c * 9, 55))
    for q in range(dN.shape[0]):
        Q = np.einsum("cki,clj->cijkl", Jinv[:, q], Jinv[:, q])  # (c, 3, 3, 3, 3)
        tr = np.einsum("cmmkl->ckl", Q)
        C = lam[:, None, None, None, None] * Q + mu[:, None, None, None, None] * Q.transpose(
            0, 2, 1, 3, 4
        )
        C[:, [0, 1, 2], [0, 1, 2]] += mu[:, None, None, None] * tr[:, None]
        C *= det[:, q, None, None, None, None]
        K += C.reshape(c * 9, 9) @ M[q]
    return K.reshape(c, 3, 3, 55)


def is_affine(nodes: np.ndarray, elements: np.ndarray) -> bool:
    """True when every mid-edge node sits at its edge midpoint (to 1e-12 relative)."""
    from biofoot.fem.mesh import TET10_EDGES

    ends = nodes[elements[:, TET10_EDGES]]
    mid = 0.5 * (ends[:, :, 0] + ends[:, :, 1])
    off = np.abs(nodes[elements[:, 4:]] - mid).max()
    return bool(off <= 1e-12 * (np.abs(nodes).max() + 1.0))


def block_pattern(elements: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Upper node-pair pattern: sorted keys ``lo * n + hi`` (nb,) and slot (m, 55) per pair."""
    I = elements[:, IA]
    J = elements[:, IB]
    key = np.minimum(I, J) * np.int64(n_nodes) + np.maximum(I, J)
    uniq, inv = np.unique(key.ravel(), return_inverse=True)
    diag = np.arange(n_nodes, dtype=np.int64) * (n_nodes + 1)
    missing = np.setdiff1d(diag, uniq, assume_unique=True)
    if len(missing):  # nodes in no element (e.g. anchors) still get a diagonal block
        full = np.union1d(uniq, missing)
        inv = np.searchsorted(full, uniq)[inv]
        uniq = full
    return uniq, inv.reshape(key.shape).astype(np.int64)


def assemble_stiffness(
    nodes: np.ndarray,
    elements: np.ndarray,
    E: np.ndarray,
    nu: np.ndarray,
    active: np.ndarray | None = None,
) -> sp.bsr_matrix:
    """Global stiffness matrix of a TET10 mesh.

    Parameters
    ----------
    nodes : (n, 3) float
        Coordinates, mm.
    elements : (m, 10) int
        TET10 connectivity.
    E, nu : (m,) float
        Young's modulus (MPa) and Poisson's ratio per element.
    active : (m,) bool, optional
        Elements to assemble (default all).

    Returns
    -------
    scipy.sparse.bsr_matrix, (3n, 3n), blocksize (3, 3)
        Symmetric stiffness, N/mm.
    """
    n = len(nodes)
    if active is not None:
        elements, E, nu = elements[active], np.asarray(E)[active], np.asarray(nu)[active]
    lam, mu = lame(E, nu)
    uniq, slot = block_pattern(elements, n)
    nb = len(uniq)
    I = elements[:, IA]
    J = elements[:, IB]
    swap = I > J
    affine = is_affine(nodes, elements)
    U = np.zeros((nb, 9))
    m = len(elements)
    for s in range(0, m, BATCH):
        e = min(s + BATCH, m)
        blocks = np.zeros((e - s, 3, 3, 55))
        for k in range(s, e, KERNEL_CHUNK):
            k2 = min(k + KERNEL_CHUNK, e)
            blocks[k - s : k2 - s] = element_blocks(
                nodes[elements[k:k2]], lam[k:k2], mu[k:k2], affine
            )
        sw = swap[s:e]
        idx = slot[s:e].ravel()
        for i in range(3):
            for j in range(3):
                vals = np.where(sw, blocks[:, j, i], blocks[:, i, j]) if i != j else blocks[:, i, j]
                U[:, 3 * i + j] += np.bincount(idx, weights=vals.ravel(), minlength=nb)
        del blocks
    return _mirror(uniq, U.reshape(nb, 3, 3), n)


def _mirror(keys: np.ndarray, U: np.ndarray, n: int) -> sp.bsr_matrix:
    """Full symmetric BSR from upper blocks at sorted keys ``row * n + col`` (row <= col)."""
    rows, cols = keys // n, keys % n
    off = np.flatnonzero(rows != cols)
    low_key = cols[off] * np.int64(n) + rows[off]
    order = np.argsort(low_key, kind="stable")
    low_src = off[order]
    low_rows, low_cols = cols[low_src], rows[low_src]
    cnt_up = np.bincount(rows, minlength=n)
    cnt_low = np.bincount(low_rows, minlength=n)
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(cnt_up + cnt_low, out=indptr[1:])
    ptr_up = np.concatenate([[0], np.cumsum(cnt_up)])
    ptr_low = np.concatenate([[0], np.cumsum(cnt_low)])
    pos_up = indptr[rows] + cnt_low[rows] + (np.arange(len(rows)) - ptr_up[rows])
    pos_low = indptr[low_rows] + (np.arange(len(low_rows)) - ptr_low[low_rows])
    nnzb = len(rows) + len(low_rows)
    indices = np.zeros(nnzb, np.int32 if n < 2**31 else np.int64)
    data = np.zeros((nnzb, 3, 3))
    indices[pos_up] = cols
    indices[pos_low] = low_cols
    data[pos_up] = U
    data[pos_low] = U[low_src].transpose(0, 2, 1)
    idx_type = indices.dtype
    K = sp.bsr_matrix((data, indices, indptr.astype(idx_type)), shape=(3 * n, 3 * n))
    K.has_sorted_indices = True
    return K


def body_load(
    nodes: np.ndarray, elements: np.ndarray, density: np.ndarray, n_dofs: int
) -> np.ndarray:
    """Consistent nodal loads (n_dofs,) N of a body force density (m, 3) N/mm^3 per element."""
    N, dN, w = reference_basis()
    f = np.zeros(n_dofs)
    for s in range(0, len(elements), BATCH):
        el = elements[s : s + BATCH]
        det = np.linalg.det(jacobians(nodes[el], dN))  # (c, nq)
        shares = np.einsum("cq,q,qa->ca", det, w, N)  # integral of N_a over each element
        for c in range(3):
            np.add.at(f, 3 * el + c, shares * density[s : s + BATCH, c : c + 1])
    return f


def element_volumes(nodes: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """Element volumes (m,) mm^3."""
    _, dN, w = reference_basis()
    out = np.zeros(len(elements))
    for s in range(0, len(elements), BATCH):
        det = np.linalg.det(jacobians(nodes[elements[s : s + BATCH]], dN))
        out[s : s + BATCH] = det @ w
    return out

"""Axial springs with distributing (RBE3-like) end couplings, assembled as rank-one updates.

A spring end on a set moves with the weighted mean of the set's node displacements (area
weights on a facet set), so the spring elongation is ``e = g . u`` with a sparse vector ``g``
and its stiffness is ``k g g^T``; the force reaches the set as ``w_i F`` (a uniform traction).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from biofoot.fem.model import Spring


def spring_vector(spring: Spring) -> tuple[np.ndarray, np.ndarray]:
    """Sparse elongation operator of one spring: DOF ids (k,) and coefficients (k,)."""
    n = spring.direction
    dofs, vals = [], []
    for end, sign in ((spring.a, -1.0), (spring.b, 1.0)):
        dofs.append((3 * end.nodes[:, None] + np.arange(3)).ravel())
        vals.append((sign * end.weights[:, None] * n[None, :]).ravel())
    d, v = np.concatenate(dofs), np.concatenate(vals)
    uniq, inv = np.unique(d, return_inverse=True)
    return uniq, np.bincount(inv, weights=v)


def spring_matrix(springs: list[Spring] | tuple[Spring, ...], n_dofs: int) -> sp.csr_matrix:
    """Sum of ``k g g^T`` over the given springs, (n_dofs, n_dofs) N/mm."""
    rows, cols, data = [], [], []
    for s in springs:
        d, g = spring_vector(s)
        rows.append(np.repeat(d, len(d)))
        cols.append(np.tile(d, len(d)))
        data.append(s.stiffness * np.outer(g, g).ravel())
    if not rows:
        return sp.csr_matrix((n_dofs, n_dofs))
    return sp.coo_matrix(
        (np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
        shape=(n_dofs, n_dofs),
    ).tocsr()


def spring_elongations(springs, u: np.ndarray) -> np.ndarray:
    """Elongation (mm, > 0 when stretched) of each spring for DOF vector ``u``."""
    out = np.zeros(len(springs))
    for i, s in enumerate(springs):
        d, g = spring_vector(s)
        out[i] = g @ u[d]
    return out

"""Rigid regions by master-slave reduction: every node of a rigid region follows its body.

A body with centroid ``c`` has six DOFs ``q = (t, theta)``; its nodes move as
``u_i = t + theta x (x_i - c)``, i.e. ``u = T q`` with a sparse ``T``. The reduced system is
``T^T K T``: rigid elements are not assembled at all, and the stiffness contrast between bone
and soft tissue disappears from the matrix (what slows AMG on foot models).
Reduced DOF order: the deformable nodes (3 each, original order), then 6 per body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from biofoot.errors import InputError


@dataclass(frozen=True)
class Reduction:
    """``u = T @ q``: T (n_dofs, n_red) sparse; ``keep`` (k,) the retained (non-slave) DOFs and
    ``keep_pos`` their columns; ``centers`` (b, 3) body reference points, mm."""

    T: sp.csr_matrix
    keep: np.ndarray
    keep_pos: np.ndarray
    centers: np.ndarray
    slave: np.ndarray  # (n_dofs,) bool


def reduction(
    points: np.ndarray, elements: np.ndarray, body: np.ndarray, names: list[str]
) -> Reduction:
    """Build ``T`` for points (N, 3) (mesh nodes then anchors), ``body`` (m,) id or -1."""
    N = len(points)
    owner = -np.ones(N, np.int64)
    for b in range(len(names)):
        nodes = np.unique(elements[body == b])
        clash = nodes[(owner[nodes] >= 0) & (owner[nodes] != b)]
        if len(clash):
            other = names[owner[clash[0]]]
            raise InputError(
                f"rigid regions {other!r} and {names[b]!r} share {len(clash)} node(s) "
                f"(e.g. node {clash[0]}); give them one rigid material region or separate them"
            )
        owner[nodes] = b
    n_bodies = len(names)
    free_nodes = np.flatnonzero(owner < 0)
    centers = np.array([points[owner == b].mean(axis=0) for b in range(n_bodies)]).reshape(-1, 3)
    nf = len(free_nodes)
    col_of = np.full(N, -1, np.int64)
    col_of[free_nodes] = np.arange(nf)
    rows, cols, vals = [], [], []
    keep = (3 * free_nodes[:, None] + np.arange(3)).ravel()
    keep_pos = np.arange(3 * nf)
    rows.append(keep)
    cols.append(keep_pos)
    vals.append(np.ones(len(keep)))
    slaves = np.flatnonzero(owner >= 0)
    b = owner[slaves]
    r = points[slaves] - centers[b]
    base = 3 * nf + 6 * b
    for i in range(3):
        # translation
        rows.append(3 * slaves + i)
        cols.append(base + i)
        vals.append(np.ones(len(slaves)))
    # u = theta x r: u_x = th_y r_z - th_z r_y, u_y = th_z r_x - th_x r_z, u_z = th_x r_y - th_y r_x
    for comp, th, coef in (
        (0, 1, r[:, 2]), (0, 2, -r[:, 1]),
        (1, 2, r[:, 0]), (1, 0, -r[:, 2]),
        (2, 0, r[:, 1]), (2, 1, -r[:, 0]),
    ):  # fmt: skip
        rows.append(3 * slaves + comp)
        cols.append(base + 3 + th)
        vals.append(coef)
    T = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(3 * N, 3 * nf + 6 * n_bodies),
    )
    slave = np.zeros(3 * N, bool)
    slave[(3 * slaves[:, None] + np.arange(3)).ravel()] = True
    return Reduction(T, keep, keep_pos, centers, slave)


def reduced_modes(red: Reduction, B: np.ndarray, center: np.ndarray, L: float) -> np.ndarray:
    """Rigid-body modes (n_red, 6) of the reduced system from the full ones B (n_dofs, 6)."""
    n_red = red.T.shape[1]
    out = np.zeros((n_red, 6))
    out[red.keep_pos] = B[red.keep]
    nf3 = len(red.keep)
    for b, c in enumerate(red.centers):
        s = nf3 + 6 * b
        out[s : s + 3, :3] = np.eye(3)
        d = c - center
        for k in range(3):
            w = np.zeros(3)
            w[k] = 1.0 / L
            out[s : s + 3, 3 + k] = np.cross(w, d)
            out[s + 3 : s + 6, 3 + k] = w
    return out

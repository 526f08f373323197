"""Scanner-noise removal for measuring: moving-least-squares (MLS) projection onto local quadrics.

A girth, a breadth or the top of a section read from a noisy surface are biased: the perimeter
of a noisy outline is longer than the outline's (its ripple adds length), and the extreme of
noisy points (a convex hull, a widest point) lies outside the surface by a good share of the
noise. Smoothing the section outline alone (:func:`biofoot.fit.sections.smoothed`) averages
along a line; averaging over the surface averages many more samples. Every vertex is moved
along its local normal onto the quadric ``h = q(u, v)`` fitted (weighted least squares) to its
neighbours within :data:`MLS_CUTOFF` times :data:`MLS_SIGMA_MM` (Gaussian weights times vertex
areas). A quadric
is exact for a sphere or cylinder to second order, so a smooth surface stays where it is
(unlike Laplacian smoothing, which shrinks it) while 0.2 mm of vertex noise falls to about
0.045 mm. The result depends on the surface, not on its meshing.
"""

from __future__ import annotations

import numpy as np

#: Gaussian weight scale (mm) of the MLS neighbourhood; weights beyond
#: :data:`MLS_CUTOFF` sigma are zero.
MLS_SIGMA_MM = 3.0
MLS_CUTOFF = 2.5
#: Neighbours fitted per vertex: enough to cover the cut-off disc at the mesh's mean vertex
#: area (so the neighbourhood is a geometric one, the same on a coarse and a fine mesh of one
#: surface), within these bounds.
MLS_MIN_NEIGHBOURS = 16
MLS_MAX_NEIGHBOURS = 96
#: Vertices projected per block (bounds the memory of the batched fits).
MLS_CHUNK = 8192


def mls_smooth(
    vertices: np.ndarray,
    faces: np.ndarray,
    sigma: float = MLS_SIGMA_MM,
) -> np.ndarray:
    """Vertices projected onto locally fitted quadrics (n, 3), mm.

    Parameters
    ----------
    vertices : (n, 3) float
        Surface vertices (mm).
    faces : (m, 3) int
        Triangles (for the vertex areas that weight the fit).
    sigma : float
        Gaussian weight scale (mm).

    Returns
    -------
    (n, 3) float
        Each vertex moved along its fitted normal onto the quadric; a vertex whose
        neighbourhood is too thin to fit a quadric stays where it was.
    """
    from scipy.spatial import cKDTree

    from biofoot.fit.align import vertex_areas

    v = np.asarray(vertices, float)
    if len(v) < 12:
        return v.copy()
    area = vertex_areas(v, np.asarray(faces, np.int64))
    disc = np.pi * (MLS_CUTOFF * sigma) ** 2 / max(float(area.mean()), 1e-12)
    k = int(np.clip(np.ceil(1.2 * disc), MLS_MIN_NEIGHBOURS, MLS_MAX_NEIGHBOURS))
    k = min(k, len(v))
    tree = cKDTree(v)
    out = v.copy()
    for lo in range(0, len(v), MLS_CHUNK):  # bounded memory: (chunk, k, 6) arrays
        sel = slice(lo, min(lo + MLS_CHUNK, len(v)))
        out[sel] = _project(v, area, tree, sel, k, sigma)
    return out


def _project(v, area, tree, sel, k, sigma) -> np.ndarray:
    """The MLS projection of the vertices ``v[sel]`` (see :func:`mls_smooth`)."""
    d, idx = tree.query(v[sel], k)
    w = area[idx] * np.exp(-0.5 * (d / sigma) ** 2) * (d < MLS_CUTOFF * sigma)
    q = v[idx] - v[sel][:, None]
    ws = w.sum(1)
    ok = ws > 0
    ws[~ok] = 1.0
    mu = np.einsum("nk,nki->ni", w, q) / ws[:, None]
    c = (q - mu[:, None]) * np.sqrt(w)[..., None]
    ev, vec = np.linalg.eigh(np.matmul(c.transpose(0, 2, 1), c))
    frame = vec.transpose(0, 2, 1)  # rows: normal (smallest spread), two tangents
    loc = np.matmul(q, frame.transpose(0, 2, 1))  # (n, k, 3): h, u, v
    h, uu, vv = loc[..., 0], loc[..., 1], loc[..., 2]
    a = np.stack([np.ones_like(uu), uu, vv, uu * uu, uu * vv, vv * vv], -1)
    aw = a * w[..., None]
    m = np.matmul(aw.transpose(0, 2, 1), a)
    b = np.einsum("nki,nk->ni", aw, h)
    # a well-posed fit needs 12 neighbours with weight and spread in both tangent directions
    # (the PCA's middle eigenvalue); otherwise the vertex stays
    ok &= (np.count_nonzero(w, axis=1) >= 12) & (ev[:, 1] > 0.05 * ev[:, 2])
    scale = np.trace(m[:, 3:, 3:], axis1=1, axis2=2)
    m += (1e-9 * np.maximum(scale, 1e-12))[:, None, None] * np.eye(6)
    coef = np.zeros((len(q), 6))
    coef[ok] = np.linalg.solve(m[ok], b[ok][..., None])[..., 0]
    return v[sel] + coef[:, :1] * frame[:, 0]

"""A smooth deformation of a reference bone surface onto a new foot's (point-set demons).

After the similarity fit of :mod:`.atlas`, a standing or differently shaped foot still differs
from the reference by more than a rotation and a scale (the arch flattens, the toes and the
tibia move at their joints). Each reference surface point is pulled toward its nearest target
surface point; the pulls are smoothed by a Gaussian kernel of width ``sigma`` (a Tikhonov-like
regularisation: the field is the kernel-weighted mean of the pulls, so it is smooth at the
scale ``sigma`` and vanishes far from the points) and applied in small steps, coarse to fine
(:data:`SIGMAS_MM`), as in Thirion's demons on distance maps but on the two point sets
directly. Only the closest :data:`TRIM` of the pairs pull, and reference points outside the
target's field of view take no part.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: Kernel widths, coarse to fine (mm).
SIGMAS_MM = (24.0, 12.0, 6.0)
#: Steps per width.
STEPS = 4
#: Share of the closest pairs that pull.
TRIM = 0.8
#: Kernel width that carries the field to the seeds (mm).
APPLY_SIGMA_MM = 8.0
#: Weight floor of the kernel mean (points): far from every pull the field decays to zero.
FLOOR = 1.0


def _kernel_mean(at, where, values, w, sigma, floor=FLOOR):
    """Gaussian-kernel mean of ``values`` (n, 3) at ``where`` (n, 3), weights w, evaluated
    at ``at`` (m, 3)."""
    out = np.zeros((len(at), 3))
    chunk = 2048
    for i in range(0, len(at), chunk):
        d2 = ((at[i : i + chunk, None, :] - where[None, :, :]) ** 2).sum(axis=-1)
        k = np.exp(-d2 / (2.0 * sigma**2)) * w[None, :]
        out[i : i + chunk] = (k @ values) / (k.sum(axis=1)[:, None] + floor)
    return out


def warp_field(src: np.ndarray, target: np.ndarray, *, inside=None) -> np.ndarray:
    """Displacements (n, 3) mm of the reference points ``src`` (n, 3) onto ``target`` (m, 3).

    Parameters
    ----------
    src : (n, 3) float
        Reference surface points after the similarity fit (mm).
    target : (m, 3) float
        Target surface points (mm).
    inside : (n,) bool, optional
        Reference points inside the target's field of view (the others do not pull).
    """
    tree = cKDTree(target)
    x = np.asarray(src, float).copy()
    take = np.ones(len(x), bool) if inside is None else np.asarray(inside, bool)
    for sigma in SIGMAS_MM:
        for _ in range(STEPS):
            d, j = tree.query(x)
            ok = take & (d <= np.quantile(d[take], TRIM))
            pull = np.where(ok[:, None], target[j] - x, 0.0)
            x += _kernel_mean(x, x, pull, ok.astype(float), sigma)
    return x - src


def apply_warp(points: np.ndarray, src: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points (k, 3) mm moved by the field ``u`` known at ``src``: its kernel mean of width
    :data:`APPLY_SIGMA_MM` (a seed lies 2.5–10 mm inside its bone, below the surface points
    that carry the field)."""
    pts = np.atleast_2d(np.asarray(points, float))
    return pts + _kernel_mean(pts, src, u, np.ones(len(src)), APPLY_SIGMA_MM, floor=1e-9)

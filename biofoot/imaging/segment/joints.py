"""Joint-space enhancement: Hessian "sheetness" of thin dark gaps between bright cortices.

A joint space on CT is a thin sheet of soft tissue (1–2 mm) between two bright cortical
plates. Across the sheet the image has a strong positive second derivative, along it almost
none, so of the Hessian eigenvalues ``l1 <= l2 <= l3`` of the Gaussian-smoothed image, ``l3``
is large and positive and ``|l2|`` small. Cancellous pores are dark *blobs* (all eigenvalues
positive and similar) and score low, which is what separates a joint from the hollow,
low-HU interior of osteopenic bone (Descoteaux et al., "Bone enhancement filtering",
MICCAI 2005, use the same eigenvalue ratios for the bright-sheet case).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

#: HU range the image is clipped to before differentiation: keeps the fat/air edges and
#: very dense cortex from dominating the response (HU).
CLIP_HU = (-100.0, 1200.0)
#: Gaussian scale of the Hessian (mm): matched to a 1–2 mm joint space.
SIGMA_MM = 0.8
#: Width of the "flat along the sheet" penalty on |l2| / l3 (dimensionless).
SHEET_RATIO = 0.5
#: Sheetness below which a voxel is not tested further (HU).
MIN_SHEET = 5.0
#: Distance either side of the sheet where the bone must be bright (mm): half a joint space
#: plus a cortex.
SIDE_MM = 1.5
#: Two-sided contrast (HU) at which a sheet counts fully as a joint; less scales it down.
CONTRAST_HU = 200.0


def sheetness(
    hu: np.ndarray,
    spacing: tuple[float, float, float],
    *,
    sigma_mm: float = SIGMA_MM,
    mask: np.ndarray | None = None,
    normals: bool = False,
) -> tuple[np.ndarray, ...]:
    """Dark-sheet response of a CT block.

    Parameters
    ----------
    hu : (planes, rows, cols) float or int
        Hounsfield units.
    spacing : (3,) float
        Voxel size (mm).
    sigma_mm : float
        Gaussian scale (mm).
    mask : (planes, rows, cols) bool, optional
        Only these voxels are evaluated (0 elsewhere) — the eigen-decomposition is the cost.
    normals : bool
        Also return the sheet normal per voxel.

    Returns
    -------
    raw : (planes, rows, cols) float32
        ``l3 * exp(-(|l2| / l3)^2 / (2 r^2))`` where ``l3 > 0``, else 0; scale-normalised
        (multiplied by ``sigma^2``), so in HU.
    gated : (planes, rows, cols) float32
        ``raw`` scaled down by the two-sided contrast
        ``min(I(x + d n), I(x - d n)) - I(x)`` along the sheet normal ``n`` (``d`` =
        :data:`SIDE_MM`), so a step edge (inner face of a cortex) scores zero.
    normal : (planes, rows, cols, 3) float32
        Unit sheet normal (eigenvector of ``l3``) in index axes; only with ``normals=True``.
    """
    img = np.clip(np.asarray(hu, np.float32), *CLIP_HU)
    sel = np.ones(img.shape, bool) if mask is None else np.asarray(mask, bool)
    where = np.nonzero(sel)
    ev, vec = _hessian_eig(img, spacing, sigma_mm, where)
    l2, l3 = np.abs(ev[:, 1]), ev[:, 2]
    val = np.where(
        l3 > 0, l3 * np.exp(-((l2 / np.maximum(l3, 1e-6)) ** 2) / (2 * SHEET_RATIO**2)), 0
    )
    raw = np.zeros(img.shape, np.float32)
    raw[where] = val
    # two-sided contrast along the sheet normal: a joint has bright bone on BOTH sides
    gated = np.zeros(img.shape, np.float32)
    c = np.flatnonzero(val > MIN_SHEET)
    if c.size:
        cand = np.stack([w[c] for w in where], axis=1).astype(float)
        n = vec[c, :, 2] * (SIDE_MM / np.asarray(spacing))
        smooth = ndimage.gaussian_filter(img, [0.5 / s for s in spacing], mode="nearest")
        ic = tuple(w[c] for w in where)
        here = smooth[ic]
        plus = ndimage.map_coordinates(smooth, (cand + n).T, order=1, mode="nearest")
        minus = ndimage.map_coordinates(smooth, (cand - n).T, order=1, mode="nearest")
        gate = np.clip((np.minimum(plus, minus) - here) / CONTRAST_HU, 0.0, 1.0)
        gated[ic] = val[c] * gate
    if normals:
        normal = np.zeros((*img.shape, 3), np.float32)
        normal[where] = vec[:, :, 2]
        return raw, gated, normal
    return raw, gated


def _hessian_eig(img, spacing, sigma_mm, where):
    """Eigenvalues (n, 3) ascending and eigenvectors (n, 3, 3) of the scale-normalised
    Hessian at the voxels ``where`` (tuple of index arrays)."""
    sig = [sigma_mm / s for s in spacing]
    h = np.zeros((where[0].size, 3, 3), np.float32)
    for i in range(3):
        for j in range(i, 3):
            order = [0, 0, 0]
            order[i] += 1
            order[j] += 1
            d = ndimage.gaussian_filter(img, sig, order=order, mode="nearest")[where]
            d *= sigma_mm**2 / (spacing[i] * spacing[j])
            h[:, i, j] = d
            h[:, j, i] = d
    return np.linalg.eigh(h)

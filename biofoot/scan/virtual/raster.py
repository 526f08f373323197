"""Exact z-buffer rasterisation of triangle meshes for pinhole devices (no distortion).

For a pinhole a triangle projects to a triangle, so the pixel centres inside the projected
triangle are exactly the camera rays that hit it; depth is interpolated perspective-correctly
(``1/z`` is linear in the image). This replaces per-ray casting for whole pixel grids (the
virtual scanner's camera view and the projector's shadow map): tens of thousands of faces
in well under a second, vectorised over (face, pixel) pairs.
"""

from __future__ import annotations

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera

MAX_PAIRS = 30_000_000  # (face, pixel) candidates held at once; beyond this, split the faces


def rasterize(vertices: np.ndarray, faces: np.ndarray, dev: Camera):
    """Nearest face and its depth at every pixel of ``dev``.

    Parameters
    ----------
    vertices : (n, 3) float, world mm
    faces : (m, 3) int

    Returns
    -------
    depth : (rows, cols) float, device z in mm (inf where no face)
    face : (rows, cols) int, face index (-1 where none)
    """
    if np.any(dev.dist):
        raise InputError("rasterize: devices with lens distortion are not supported")
    w, h = dev.size
    uv, z = dev.project(vertices)
    faces = np.asarray(faces, np.int64)
    tuv, tz = uv[faces], z[faces]
    ok = (tz > 1e-6).all(axis=1) & np.isfinite(tuv).all(axis=(1, 2))
    umin = np.ceil(tuv[..., 0].min(axis=1)).clip(0, w)
    umax = np.floor(tuv[..., 0].max(axis=1)).clip(-1, w - 1)
    vmin = np.ceil(tuv[..., 1].min(axis=1)).clip(0, h)
    vmax = np.floor(tuv[..., 1].max(axis=1)).clip(-1, h - 1)
    nu = np.where(ok, umax - umin + 1, 0).clip(0).astype(np.int64)
    nv = np.where(ok, vmax - vmin + 1, 0).clip(0).astype(np.int64)
    count = nu * nv
    depth = np.full(h * w, np.inf)
    face = np.full(h * w, -1, np.int64)
    idx_all = np.nonzero(count > 0)[0]
    csum = np.cumsum(count[idx_all])
    start = 0
    while start < idx_all.size:
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + MAX_PAIRS, side="right"))
        stop = max(stop, start + 1)
        _raster_chunk(idx_all[start:stop], tuv, tz, umin, vmin, nu, count, w, depth, face)
        start = stop
    return depth.reshape(h, w), face.reshape(h, w)


def _raster_chunk(idx, tuv, tz, umin, vmin, nu, count, w, depth, face):
    c = count[idx]
    rep = np.repeat(idx, c)
    offs = np.repeat(np.cumsum(c) - c, c)
    local = np.arange(rep.size) - offs
    pu = umin[rep] + local % nu[rep]
    pv = vmin[rep] + local // nu[rep]
    a, b, cc = tuv[rep, 0], tuv[rep, 1], tuv[rep, 2]
    area = (b[:, 0] - a[:, 0]) * (cc[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (cc[:, 0] - a[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        w0 = ((b[:, 0] - pu) * (cc[:, 1] - pv) - (b[:, 1] - pv) * (cc[:, 0] - pu)) / area
        w1 = ((cc[:, 0] - pu) * (a[:, 1] - pv) - (cc[:, 1] - pv) * (a[:, 0] - pu)) / area
    w2 = 1.0 - w0 - w1
    tol = -1e-9
    inside = (w0 >= tol) & (w1 >= tol) & (w2 >= tol) & (np.abs(area) > 1e-12)
    zi = tz[rep]
    inv_z = w0 / zi[:, 0] + w1 / zi[:, 1] + w2 / zi[:, 2]
    zz = np.where(inside, 1.0 / inv_z, np.inf)
    pix = (pv * w + pu).astype(np.int64)
    sel = np.nonzero(inside)[0]
    order = np.lexsort((zz[sel], pix[sel]))
    sel = sel[order]
    first = np.unique(pix[sel], return_index=True)[1]
    best = sel[first]
    p = pix[best]
    closer = zz[best] < depth[p]
    depth[p[closer]] = zz[best][closer]
    face[p[closer]] = rep[best][closer]

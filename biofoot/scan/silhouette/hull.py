"""Visual hull by octree voxel carving of a signed silhouette-distance field.

Every view contributes a signed distance to its silhouette's outline, in pixels (positive
inside, zero on the first background ring: conservative by one pixel) converted to mm at
the sample's depth (``px * z / f``). The hull field is the minimum over views. A sample that
projects outside an image, or behind the camera, gets no constraint from that view (a voxel
that projects outside an image is never carved), but a sample seen by fewer than
``min_views`` images is carved: nothing vouches for it.

Octree: cells of ``2**levels`` fine voxels are tested first; a cell whose bounding sphere
projects entirely outside one silhouette is carved, one entirely inside every silhouette is
kept solid, the rest are split into eight, down to single samples, where the field is
evaluated exactly (and on their neighbours, so marching cubes interpolates true values).

Grid axes are ``(x, y, z)``: sample ``(i, j, k)`` is at ``origin + (i, j, k) * voxel`` mm.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera

log = logging.getLogger(__name__)

SLACK_PX = 1.0  # bilinear lookup of a 1-Lipschitz distance map: one pixel of safety


@dataclass(frozen=True)
class Hull:
    """A carved visual hull.

    Attributes
    ----------
    field : (nx, ny, nz) float32, mm (positive inside; clipped to +-2 voxels far from the
        surface)
    origin : (3,) float, mm, position of sample (0, 0, 0)
    voxel : float, mm
    evaluated : int, samples whose field was computed exactly (the rest decided by the
        octree)
    """

    field: np.ndarray
    origin: np.ndarray
    voxel: float
    evaluated: int

    @property
    def solid(self) -> np.ndarray:
        """``(nx, ny, nz) bool`` samples inside the hull."""
        return self.field > 0

    def points(self, index: np.ndarray) -> np.ndarray:
        return self.origin + np.asarray(index, float) * self.voxel


def signed_distance_px(mask: np.ndarray) -> np.ndarray:
    """``(rows, cols) float32``: distance to the background inside, ``1 - distance`` to the
    silhouette outside (zero on the first background ring: conservative by one pixel, so
    bilinear lookups never cut a pixel that is inside the silhouette)."""
    import cv2

    m = np.asarray(mask, np.uint8)
    d_in = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_out = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(m > 0, d_in, 1.0 - d_out).astype(np.float32)


def _lookup(sd: np.ndarray, cam: Camera, pts: np.ndarray):
    """Signed distance (px) at the projections of ``pts (n, 3)``, their depth, and the
    distance of the projection inside the image border (px, negative outside, -inf behind
    the camera). ``val`` is +inf where the projection is outside the image."""
    import cv2

    uv, z = cam.project(pts)
    h, w = sd.shape
    border = np.minimum(
        np.minimum(uv[:, 0], w - 1 - uv[:, 0]), np.minimum(uv[:, 1], h - 1 - uv[:, 1])
    )
    border = np.where(z > 0, border, -np.inf)
    ok = border >= 0
    val = np.full(len(pts), np.inf)
    if ok.any():
        q = uv[ok].astype(np.float32)
        n = len(q)
        cols = 1024  # cv2.remap maps must stay below 32767 px per side
        pad = np.zeros(((n + cols - 1) // cols * cols, 2), np.float32)
        pad[:n] = q
        grid = pad.reshape(-1, cols, 2)
        v = cv2.remap(
            sd, grid[..., 0], grid[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        val[ok] = v.ravel()[:n]
    return val, z, border


def field_at(
    views: list[tuple[Camera, np.ndarray]], pts: np.ndarray, min_views: int = 1
) -> np.ndarray:
    """Hull field (mm, positive inside all silhouettes) at ``pts (n, 3)``; ``-inf`` where
    fewer than ``min_views`` images see the point."""
    f = np.full(len(pts), np.inf)
    seen = np.zeros(len(pts), int)
    for cam, sd in views:
        val, z, _ = _lookup(sd, cam, pts)
        seen += np.isfinite(val)
        f = np.minimum(f, np.where(np.isfinite(val), val * z / cam.K[0, 0], np.inf))
    return np.where(seen >= min_views, f, -np.inf)


def carve(
    views: list[tuple[Camera, np.ndarray]],
    bounds: np.ndarray,
    voxel: float,
    *,
    levels: int = 3,
    min_views: int = 2,
) -> Hull:
    """Carve the visual hull of silhouettes inside ``bounds``.

    Parameters
    ----------
    views : list of (camera, mask (rows, cols) bool); the mask's shape must match the
        camera's image size
    bounds : (2, 3) float, mm, min and max corners of the search box
    voxel : float, mm, fine sample spacing
    levels : octree depth (coarse cells of ``2**levels`` voxels)
    min_views : a sample seen by fewer images is carved (nothing vouches for it)
    """
    bounds = np.asarray(bounds, float)
    if bounds.shape != (2, 3) or not (bounds[1] > bounds[0]).all():
        raise InputError(
            f"carve: bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {bounds.tolist()}"
        )
    if not voxel > 0:
        raise InputError(f"carve: voxel must be > 0 mm, got {voxel}")
    if not views:
        raise InputError("carve: no views")
    sds = []
    for k, (cam, mask) in enumerate(views):
        if tuple(mask.shape[::-1]) != cam.size:
            raise InputError(f"carve: view {k} mask is {mask.shape[::-1]}, camera {cam.size}")
        sds.append((cam, signed_distance_px(mask)))
    s = 2**levels
    n_coarse = np.ceil((bounds[1] - bounds[0]) / (voxel * s)).astype(int) + 1
    n = n_coarse * s
    origin = bounds[0]
    status = np.zeros(tuple(n), np.int8)  # -1 carved, +1 solid, 0 undecided
    cells = np.indices(tuple(n_coarse)).reshape(3, -1).T
    for level in range(levels + 1):
        size = s >> level
        c = origin + (cells * size + (size - 1) / 2) * voxel
        radius = np.sqrt(3) * (size - 1) / 2 * voxel
        carved = np.zeros(len(cells), bool)
        full = np.ones(len(cells), bool)
        touch = np.zeros(len(cells), int)  # views that may see part of the cell
        inside = np.zeros(len(cells), int)  # views that see all of it
        for cam, sd in sds:
            val, z, border = _lookup(sd, cam, c)
            r_px = cam.K[0, 0] * radius / np.maximum(z - radius, 1e-6) + SLACK_PX
            in_image = border > r_px  # the cell's whole footprint is inside the image
            carved |= in_image & (val + r_px < 0)
            full &= (border < -r_px) | (in_image & (val - r_px > 0))
            touch += border >= -r_px
            inside += in_image
        carved |= touch < min_views
        full &= inside >= min_views
        full &= ~carved
        coarse = np.zeros(tuple(n // size), np.int8)
        coarse[tuple(cells[carved].T)] = -1
        coarse[tuple(cells[full].T)] = 1
        if size > 1:
            coarse = coarse.repeat(size, 0).repeat(size, 1).repeat(size, 2)
        status = np.where(status == 0, coarse, status)
        rest = cells[~carved & ~full]
        if level == levels or not len(rest):
            break
        cells = (rest[:, None, :] * 2 + np.indices((2, 2, 2)).reshape(3, -1).T[None]).reshape(-1, 3)
    from scipy.ndimage import binary_dilation

    ball = np.ones((3, 3, 3), bool)
    need = binary_dilation(status == 0, ball)
    need |= binary_dilation(status > 0, ball) & (status < 0)
    need |= binary_dilation(status < 0, ball) & (status > 0)
    idx = np.argwhere(need)
    field = np.where(status > 0, 2 * voxel, -2 * voxel).astype(np.float32)
    if len(idx):
        f = field_at(sds, origin + idx * voxel, min_views)
        field[tuple(idx.T)] = np.clip(f, -2 * voxel, 2 * voxel)
    # samples past the search box (the grid is rounded up to whole coarse cells): outside
    beyond = (np.indices(field.shape).T * voxel + origin > bounds[1]).any(axis=-1).T
    field[beyond] = -2 * voxel
    log.info("carve: %s samples, %d evaluated exactly", field.shape, len(idx))
    return Hull(field, origin, float(voxel), len(idx))

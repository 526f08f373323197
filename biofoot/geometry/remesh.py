"""A fold-free watertight surface of a rebuilt bone, for the tet mesher.

The loft surface holds every section exactly, but where two sections a fraction of a millimetre
apart differ by millimetres (a ledge, the refined planes of
:func:`biofoot.geometry.rebuild.refined_sections`) the strip between them can fold over itself
by a few hundredths of a millimetre. Invisible in the deviation figures, such folds make the
tessellation self-intersecting, and decimating it for the mesher turns them into crossings
that no repair undoes. :func:`fold_free_surface` re-derives the surface from the solid
instead: it cuts the tessellation by planes along the bone axis every ``voxel`` mm, fills the
cuts (even-odd, so a fold's small overlap cancels) on a voxel grid in the bone frame, and takes
the volume-keeping iso-surface of that indicator
(:func:`biofoot.imaging.surfaces.mask_surface`). The result is a manifold, watertight,
non-self-intersecting surface within about a third of a voxel of the solid.
"""

from __future__ import annotations

import logging

import numpy as np

from biofoot.errors import StageError
from biofoot.geometry.axes import BoneAxis
from biofoot.geometry.sections import slice_loops

log = logging.getLogger(__name__)

#: Default voxel size of the re-derived surface (mm).
DEFAULT_VOXEL_MM = 0.3
#: Grid margin around the solid (voxels).
MARGIN_VOX = 3
#: The iso-surface is decimated to triangles of about this many voxels' edge length (its own
#: marching-cubes triangles are a fraction of a voxel: far more than a mesher needs).
EDGE_VOX = 2.5


def even_odd_fill(planes: list, shape: tuple) -> np.ndarray:
    """Voxels inside closed polygons by the even-odd rule, one scanline pass for all planes.

    Parameters
    ----------
    planes : list of list of (p, 2) float
        Per plane, its polygons as (column, row) coordinates in voxel units (voxel centres
        at integer coordinates).
    shape : (planes, rows, cols)

    Returns
    -------
    (planes, rows, cols) bool
        True where a voxel centre lies inside an odd number of polygons (holes and a fold's
        double cover come out empty).
    """
    k_all, a_all, b_all = [], [], []
    for k, polys in enumerate(planes):
        for p in polys:
            a_all.append(p)
            b_all.append(np.roll(p, -1, axis=0))
            k_all.append(np.full(len(p), k))
    out = np.zeros(shape, bool)
    if not a_all:
        return out
    a, b, kk = np.vstack(a_all), np.vstack(b_all), np.concatenate(k_all)
    y0, y1 = a[:, 1], b[:, 1]
    r0 = np.ceil(np.minimum(y0, y1)).astype(np.int64)  # rows with min <= r < max
    r1 = np.ceil(np.maximum(y0, y1)).astype(np.int64)
    cnt = np.maximum(r1 - r0, 0)
    e = np.repeat(np.arange(len(a)), cnt)
    r = r0[e] + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    t = (r - y0[e]) / (y1[e] - y0[e])
    x = a[e, 0] + t * (b[e, 0] - a[e, 0])
    plane = kk[e]
    order = np.lexsort((x, r, plane))
    x, r, plane = x[order], r[order], plane[order]
    # every closed polygon crosses a scanline an even number of times: pair them up in order
    xs, xe = x[0::2], x[1::2]
    rr, pp = r[0::2], plane[0::2]
    c0 = np.clip(np.ceil(xs).astype(np.int64), 0, shape[2])
    c1 = np.clip(np.ceil(xe).astype(np.int64), 0, shape[2])
    ok = (rr >= 0) & (rr < shape[1]) & (c1 > c0)
    diff = np.zeros((shape[0], shape[1], shape[2] + 1), np.int32)
    np.add.at(diff, (pp[ok], rr[ok], c0[ok]), 1)
    np.add.at(diff, (pp[ok], rr[ok], c1[ok]), -1)
    return np.cumsum(diff, axis=2)[..., :-1] > 0


def fold_free_surface(mesh, axis: BoneAxis, voxel: float = DEFAULT_VOXEL_MM, name: str = ""):
    """Watertight, non-self-intersecting surface of a closed, possibly folded, triangle mesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed tessellation of the solid (mm), e.g. :func:`biofoot.geometry.surface.tessellate`.
    axis : BoneAxis
        Frame of the grid: planes across ``axis.axis``, rows along ``e2``, columns along ``e1``.
    voxel : float
        Grid spacing (mm).
    name : str
        For messages.

    Returns
    -------
    trimesh.Trimesh
        Outward, watertight surface (mm), decimated to edges of about :data:`EDGE_VOX` voxels;
        ``metadata["voxel_mm"]`` holds the spacing.
    """
    from biofoot.imaging.surfaces import mask_surface

    if not voxel > 0:
        raise ValueError(f"voxel must be > 0, got {voxel}")
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces)
    local = axis.to_local(v)
    lo = local.min(axis=0) - MARGIN_VOX * voxel
    hi = local.max(axis=0) + MARGIN_VOX * voxel
    n = np.ceil((hi - lo) / voxel).astype(int) + 1  # (x, y, z) counts
    heights = lo[2] + voxel * np.arange(n[2])
    planes = []
    for loops in slice_loops(v, f, axis.origin, axis.axis, heights):
        planes.append([(axis.to_local(p)[:, :2] - lo[:2]) / voxel for p in loops])
    mask = even_odd_fill(planes, (n[2], n[1], n[0]))  # (plane, row = e2, col = e1)
    if not mask.any():
        raise StageError(f"{name or 'bone'}: no voxel inside the rebuilt surface at {voxel} mm")
    affine = np.eye(4)
    affine[:3, 0] = axis.axis * voxel
    affine[:3, 1] = axis.e2 * voxel
    affine[:3, 2] = axis.e1 * voxel
    affine[:3, 3] = axis.origin + lo[0] * axis.e1 + lo[1] * axis.e2 + lo[2] * axis.axis
    target = int(mesh.area / (np.sqrt(3.0) / 4.0 * (EDGE_VOX * voxel) ** 2))
    out = mask_surface(mask, affine, name=name, close_radius=0, fill=False, target_faces=target)
    out.metadata["voxel_mm"] = float(voxel)
    return out

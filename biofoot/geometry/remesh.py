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
from biofoot.geometry.sections import even_odd_fill, slice_loops

log = logging.getLogger(__name__)

#: Default voxel size of the re-derived surface (mm).
DEFAULT_VOXEL_MM = 0.3
#: Grid margin around the solid (voxels).
MARGIN_VOX = 3
#: The iso-surface is decimated to triangles of about this many voxels' edge length (its own
#: marching-cubes triangles are a fraction of a voxel: far more than a mesher needs).
EDGE_VOX = 2.5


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

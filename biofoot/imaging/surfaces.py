"""Label masks to watertight triangle surfaces in patient mm (marching cubes + trimesh).

The voxel-index → patient-mm step uses the volume's affine (one place); if the affine flips
handedness (e.g. (plane, row, col) → (z, y, x)), face winding is flipped so normals still
point outward.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy import ndimage

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Gaussian blur (voxels) of the mask indicator before marching cubes: removes the
#: non-manifold edge/corner contacts of a binary mask; at the 0.5 level it moves a surface of
#: curvature radius R by about sigma^2 / (2 R) (< 0.03 mm for R >= 4 voxels).
PRESMOOTH_VOX = 0.35


def mask_surface(
    mask: np.ndarray,
    affine: np.ndarray,
    *,
    smooth_iterations: int = 10,
    target_faces: int | None = None,
    name: str = "",
):
    """Watertight, outward-oriented surface of a binary mask.

    Parameters
    ----------
    mask : (planes, rows, cols) bool
        The object; it is padded by one voxel so objects touching the border are closed.
    affine : (4, 4) float
        Voxel index (plane, row, col) → patient mm.
    smooth_iterations : int
        Taubin (lambda/mu, volume-preserving) smoothing iterations; 0 disables.
    target_faces : int, optional
        Decimate to about this many faces (quadric decimation) if the mesh has more.
    name : str
        Used in messages and stored in ``mesh.metadata["name"]``.

    Returns
    -------
    trimesh.Trimesh
        Vertices in mm, watertight with outward normals (``mesh.volume > 0``).
    """
    import trimesh
    from skimage.measure import marching_cubes

    mask = np.asarray(mask, bool)
    if mask.ndim != 3:
        raise InputError(f"{name or 'mask'}: must be 3-D, got shape {mask.shape}")
    if mask.sum() < 8:
        raise InputError(f"{name or 'mask'}: only {int(mask.sum())} voxels, too small to mesh")
    idx = np.argwhere(mask)
    lo = np.maximum(idx.min(axis=0) - 2, 0)
    hi = idx.max(axis=0) + 3
    sub = np.pad(mask[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]], 1).astype(np.float32)
    # a slightly blurred indicator gives a manifold iso-surface (a raw binary mask makes
    # non-manifold edges where voxels touch only along an edge or a corner)
    sub = ndimage.gaussian_filter(sub, PRESMOOTH_VOX, mode="constant")
    verts, faces, _, _ = marching_cubes(sub, level=0.5, allow_degenerate=False)
    verts = verts - 1.0 + lo  # back to full-volume voxel indices
    a = np.asarray(affine, float)
    verts = verts @ a[:3, :3].T + a[:3, 3]
    if np.linalg.det(a[:3, :3]) < 0:
        faces = faces[:, ::-1]
    mesh = trimesh.Trimesh(verts, faces, process=True)
    if smooth_iterations:
        trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=0.53, iterations=smooth_iterations)
    if target_faces is not None and len(mesh.faces) > target_faces:
        dec = mesh.simplify_quadric_decimation(face_count=int(target_faces))
        if dec.is_watertight or not mesh.is_watertight:
            mesh = dec
        else:  # decimation broke the surface: keep the finer, closed one (no slow repair)
            log.debug("%s: decimation not watertight, keeping %d faces", name, len(mesh.faces))
    mesh = repair(mesh, name=name)
    mesh.metadata["name"] = name
    return mesh


def repair(mesh, name: str = ""):
    """Make a mesh watertight with outward normals (trimesh, then pymeshfix if needed).

    Raises
    ------
    InputError
        If the mesh cannot be made watertight.
    """
    import trimesh

    mesh = mesh.copy()
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight or not mesh.is_winding_consistent:
        import pymeshfix

        v, f = pymeshfix.clean_from_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces))
        mesh = trimesh.Trimesh(v, f, process=True)
    if mesh.body_count > 1:
        parts = mesh.split(only_watertight=False)
        mesh = max(parts, key=lambda m: abs(m.volume))
    trimesh.repair.fix_normals(mesh)
    if not mesh.is_watertight:
        raise InputError(f"{name or 'surface'}: could not be repaired to a watertight surface")
    if mesh.volume < 0:
        mesh.invert()
    return mesh

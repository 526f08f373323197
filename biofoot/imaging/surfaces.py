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

#: Gaussian blur (voxels) of the mask indicator before marching cubes. A 1-mm binary mask of
#: bone is a staircase with one-voxel pits and bumps; sections of such a surface are jagged and
#: break into several loops. A blur of one voxel removes that voxel noise (and the non-manifold
#: edge/corner contacts of a binary mask) while keeping every feature wider than ~2 voxels.
PRESMOOTH_VOX = 1.0
#: Radius (voxels) of the morphological closing of the mask before meshing (0: none).
CLOSE_RADIUS_VOX = 0
#: Fill the mask's cavities and the holes of its 2-D slices before meshing (bone is solid: a
#: hole inside a slice is cancellous bone the threshold missed, not anatomy).
FILL_SOLID = True
#: Bounds on the iso-level of the blurred indicator, relative tolerance on the volume it
#: encloses and the number of secant steps to find it (see :func:`iso_surface`).
LEVEL_RANGE = (0.2, 0.8)
LEVEL_VOLUME_TOL = 0.002
LEVEL_ITERATIONS = 4


def solid_fill(mask: np.ndarray) -> np.ndarray:
    """``mask`` (3-D bool) with its cavities and the holes of every 2-D slice (along each of
    the three array axes) filled."""
    out = ndimage.binary_fill_holes(mask)
    for axis in range(3):
        planes = np.moveaxis(out, axis, 0)
        filled = np.stack([ndimage.binary_fill_holes(p) for p in planes])
        out = out | np.moveaxis(filled, 0, axis)
    return out


def ball(radius: int) -> np.ndarray:
    """Ball structuring element (2 r + 1, 2 r + 1, 2 r + 1) bool of radius ``r`` voxels."""
    g = np.mgrid[-radius : radius + 1, -radius : radius + 1, -radius : radius + 1]
    return (g**2).sum(axis=0) <= radius * radius + 0.5


def _mc_volume(field: np.ndarray, level: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Enclosed volume (voxels^3) of the ``level`` iso-surface, and its vertices and faces."""
    from skimage.measure import marching_cubes

    verts, faces, _, _ = marching_cubes(field, level=level, allow_degenerate=False)
    t = verts[faces]
    vol = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0
    return abs(float(vol)), verts, faces


def iso_surface(field: np.ndarray, n_voxels: int, iterations: int = LEVEL_ITERATIONS):
    """Marching cubes of a blurred indicator at the level that encloses ``n_voxels`` voxels.

    At the plain 0.5 level a blur shrinks thin parts (a rod 5 voxels across loses ~25 % of its
    volume at sigma = 1 voxel; a metatarsal shaft 5-8 %); the level is found by secant steps
    on the enclosed volume, starting at 0.5, clipped to :data:`LEVEL_RANGE` and below the
    field's maximum.

    Returns
    -------
    verts : (n, 3) float
        Vertices in voxel index coordinates.
    faces : (m, 3) int
    level : float
    """
    top = min(LEVEL_RANGE[1], 0.9 * float(field.max()))
    lo_hi = (min(LEVEL_RANGE[0], top), top)
    l0 = float(np.clip(0.5, *lo_hi))
    v0, verts, faces = _mc_volume(field, l0)
    best = (abs(v0 - n_voxels), l0, verts, faces)
    l1 = float(np.clip(l0 - 0.05 if v0 < n_voxels else l0 + 0.05, *lo_hi))
    for _ in range(iterations):
        if l1 == l0:
            break
        v1, verts, faces = _mc_volume(field, l1)
        if abs(v1 - n_voxels) < best[0]:
            best = (abs(v1 - n_voxels), l1, verts, faces)
        if abs(v1 - n_voxels) <= LEVEL_VOLUME_TOL * n_voxels or v1 == v0:
            break
        l0, v0, l1 = l1, v1, float(np.clip(l1 + (n_voxels - v1) * (l1 - l0) / (v1 - v0), *lo_hi))
    _, level, verts, faces = best
    return verts, faces, level


def mask_surface(
    mask: np.ndarray,
    affine: np.ndarray,
    *,
    smooth_iterations: int = 10,
    target_faces: int | None = None,
    name: str = "",
    sigma: float = PRESMOOTH_VOX,
    close_radius: int = CLOSE_RADIUS_VOX,
    fill: bool = FILL_SOLID,
):
    """Watertight, outward-oriented surface of a binary mask.

    Steps: fill cavities and slice holes (``fill``), close (``close_radius``), blur the
    indicator (``sigma``), marching cubes at the volume-keeping level (:func:`iso_surface`), Taubin
    smoothing, optional decimation, repair.

    Parameters
    ----------
    mask : (planes, rows, cols) bool
        The object; it is padded so objects touching the border are closed.
    affine : (4, 4) float
        Voxel index (plane, row, col) → patient mm.
    smooth_iterations : int
        Taubin (lambda/mu, volume-preserving) smoothing iterations; 0 disables.
    target_faces : int, optional
        Decimate to about this many faces (quadric decimation) if the mesh has more.
    name : str
        Used in messages and stored in ``mesh.metadata["name"]``.
    sigma : float
        Gaussian blur of the indicator (voxels), >= 0.
    close_radius : int
        Radius (voxels) of a morphological closing with a ball, >= 0 (0: none).
    fill : bool
        Fill cavities and the holes of 2-D slices first (:func:`solid_fill`).

    Returns
    -------
    trimesh.Trimesh
        Vertices in mm, watertight with outward normals (``mesh.volume > 0``); its volume is
        that of the filled, closed mask within about 1 % (``metadata["mask_volume_mm3"]``,
        ``metadata["iso_level"]``).
    """
    import trimesh
    from skimage.measure import marching_cubes

    mask = np.asarray(mask, bool)
    if mask.ndim != 3:
        raise InputError(f"{name or 'mask'}: must be 3-D, got shape {mask.shape}")
    if mask.sum() < 8:
        raise InputError(f"{name or 'mask'}: only {int(mask.sum())} voxels, too small to mesh")
    if sigma < 0 or close_radius < 0:
        raise InputError(
            f"{name or 'mask'}: sigma = {sigma} and close_radius = {close_radius} must be >= 0"
        )
    idx = np.argwhere(mask)
    lo = np.maximum(idx.min(axis=0) - 2, 0)
    hi = idx.max(axis=0) + 3
    pad = 1 + int(close_radius) + int(np.ceil(3 * sigma))
    sub = np.pad(mask[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]], pad)
    if fill:
        sub = solid_fill(sub)
    if close_radius:
        sub = ndimage.binary_fill_holes(ndimage.binary_closing(sub, ball(int(close_radius))))
    field = sub.astype(np.float32)
    if sigma:
        field = ndimage.gaussian_filter(field, sigma, mode="constant")
    n_voxels = int(mask.sum())
    if sigma:
        verts, faces, level = iso_surface(field, n_voxels)
    else:
        level = 0.5
        verts, faces, _, _ = marching_cubes(field, level=level, allow_degenerate=False)
    verts = verts - pad + lo  # back to full-volume voxel indices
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
    mesh.metadata["iso_level"] = level
    mesh.metadata["mask_volume_mm3"] = n_voxels * abs(float(np.linalg.det(a[:3, :3])))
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

        from biofoot.capture import library_output

        with library_output("meshfix"):  # "MeshFix could not fix everything": to the debug log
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

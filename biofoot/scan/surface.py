"""Surfaces from scanner outputs: marching cubes on voxel fields, Delaunay of point sets,
screened-Poisson-free watertight closure, and the mesh / cloud writers every scanner uses.

Meshes travel as :class:`trimesh.Trimesh` (vertices ``(n, 3)`` mm, faces ``(m, 3)``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.io.atomic import atomic_path, write_json, write_text
from biofoot.scan import cloud


def marching_cubes(field: np.ndarray, origin, voxel: float, level: float = 0.0):
    """Closed surface ``field == level`` of a ``(nx, ny, nz)`` grid (positive inside).

    Sample ``(i, j, k)`` sits at ``origin + (i, j, k) * voxel`` mm. The grid is padded with
    an outside layer, so a solid touching the grid's faces is capped and the mesh is
    watertight.
    """
    import trimesh
    from skimage.measure import marching_cubes as mc

    f = np.asarray(field, np.float32)
    if f.ndim != 3 or min(f.shape) < 2:
        raise InputError(f"marching_cubes: field must be 3-D with >= 2 samples, got {f.shape}")
    if not (f > level).any():
        raise InputError("marching_cubes: the field has no inside sample (empty solid)")
    lo = min(float(f.min()), level) - abs(voxel)
    pad = np.pad(f, 1, constant_values=lo)
    verts, faces, _, _ = mc(pad, level=level, spacing=(voxel, voxel, voxel))
    verts = verts - voxel + np.asarray(origin, float)
    mesh = trimesh.Trimesh(verts, faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def delaunay_surface(points: np.ndarray, *, max_edge: float | None = None):
    """Triangulated surface over points by 2-D Delaunay in their principal plane.

    The points are projected onto the plane of their two largest principal axes (a foot
    sole, a patch of skin seen by the cameras) and triangulated there with
    :class:`scipy.spatial.Delaunay`; triangles with an edge longer than ``max_edge`` mm
    are dropped (concave outlines).

    Returns
    -------
    faces : (m, 3) int into ``points``
    """
    from scipy.spatial import Delaunay

    p = np.asarray(points, float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3:
        raise InputError(f"delaunay_surface: need (n >= 3, 3) points, got {p.shape}")
    c = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    tri = Delaunay(c @ vt[:2].T).simplices
    if max_edge is not None:
        e = np.linalg.norm(p[tri] - p[np.roll(tri, 1, axis=1)], axis=2).max(axis=1)
        tri = tri[e <= max_edge]
    return np.asarray(tri, np.int64)


def write_mesh(path: str | os.PathLike[str], mesh) -> Path:
    """STL or PLY (binary, from the suffix) through trimesh, written atomically."""
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in ("stl", "ply"):
        raise InputError(f"{path}: mesh files must end in .stl or .ply")
    data = mesh.export(file_type=kind)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


def write_outputs(out: Path, points: np.ndarray, mesh, summary: dict, manifest: Path) -> dict:
    """The common outputs of a scanner route: points.ply, mesh.ply, mesh.stl (when a mesh
    exists), summary.json and a copy of the manifest that made them."""
    from biofoot import __version__

    out = Path(out)
    cloud.write_ply(out / "points.ply", cloud.PointCloud(np.asarray(points, float)))
    if mesh is not None:
        write_mesh(out / "mesh.ply", mesh)
        write_mesh(out / "mesh.stl", mesh)
    summary = {"manifest": str(manifest), "biofoot_version": __version__, **summary}
    write_text(out / "manifest.toml", Path(manifest).read_text())
    write_json(out / "summary.json", summary)
    return summary

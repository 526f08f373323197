"""Bone and skin surfaces for meshing: read, resample to the mesh size, keep bones apart.

Inputs are closed triangle surfaces in patient mm (``trimesh.Trimesh``), e.g. the per-bone STLs
of ``biofoot segment`` (``<name>.stl``, ``skin.stl``, ``bones.json``) or the phantom's truth.
TetGen needs a piecewise linear complex whose surfaces do not intersect, so after decimation
every pair of surfaces closer than ``min_gap`` is pushed apart along the vertex normals.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Area of an equilateral triangle of unit edge (mm^2 per mm^2 of edge squared).
_EQUI_AREA = np.sqrt(3.0) / 4.0
#: Shrink steps and limit (fractions) for a bone that still crosses a neighbour.
SHRINK_STEP, MAX_SHRINK = 0.01, 0.08
#: Surfaces closer than this (mm) count as touching after separation.
TOUCH_MM = 0.1
#: Fewest faces a resampled surface keeps (small bones stay closed and smooth).
MIN_FACES = 160
#: Two adjacent triangles whose normals differ by more than this (deg) fold onto each other.
FOLD_DEG = 150.0


def read_surfaces(folder: str | Path) -> tuple[dict, object]:
    """Read per-bone STLs and ``skin.stl`` from a segmentation folder.

    Parameters
    ----------
    folder : path
        Holds ``skin.stl`` and one ``<bone>.stl`` per bone; when ``bones.json`` exists (a list
        of ``{"name", "stl", ...}``) it names the bone files, otherwise every STL but the skin
        and ``capsule*`` files is a bone.

    Returns
    -------
    bones : dict
        name -> ``trimesh.Trimesh`` (mm).
    skin : trimesh.Trimesh
    """
    from biofoot.geometry.checks import load_surface

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder}: is a file, expected a segmentation folder")
    skin_path = folder / "skin.stl"
    if not skin_path.is_file():
        raise InputError(f"{folder}: no skin.stl (the soft-tissue envelope is needed to mesh)")
    index = folder / "bones.json"
    files: dict[str, Path] = {}
    if index.is_file():
        for name, stl in _index_entries(index):
            files[name] = stl if stl.is_absolute() else folder / stl.name
    else:
        for p in sorted(folder.glob("*.stl")):
            if p.stem != "skin" and not p.stem.startswith("capsule"):
                files[p.stem] = p
    if not files:
        raise InputError(f"{folder}: no bone STLs found")
    bones = {}
    for name, p in files.items():
        if not p.is_file():
            raise InputError(f"{index}: bone {name!r} names {p}, which does not exist")
        bones[name] = _checked(load_surface(p), p, MAX_BONE_MM)
    return bones, _checked(load_surface(skin_path), skin_path, MAX_FOOT_MM)


#: Largest extent (mm) of one bone and of the skin of a foot: above it the file is not in mm.
MAX_BONE_MM = 350.0
MAX_FOOT_MM = 600.0
#: Smallest extent (mm) of any bone or skin surface.
MIN_EXTENT_MM = 1.0


def _index_entries(index: Path) -> list[tuple[str, Path]]:
    try:
        entries = json.loads(index.read_text(encoding="utf-8"))
    except (ValueError, OSError) as exc:
        raise InputError(f"{index}: not a readable JSON file ({exc})") from exc
    if isinstance(entries, dict):
        entries = entries.get("bones", [])
    if not isinstance(entries, list):
        raise InputError(f"{index}: expected a list of {{name, stl}} entries")
    out = []
    for i, e in enumerate(entries):
        if isinstance(e, dict) and e.get("status") == "absent":  # outside the CT's field of view
            continue
        name = e.get("name") if isinstance(e, dict) else None
        stl = e.get("stl") if isinstance(e, dict) else None
        if not isinstance(name, str) or not name or not isinstance(stl, str | None):
            raise InputError(f"{index}: entry {i} must have a 'name' string (and 'stl'), got {e!r}")
        out.append((name, Path(stl or f"{name}.stl")))
    return out


def _checked(mesh, path: Path, max_mm: float):
    """Refuse a surface whose extent shows it is not in mm (before any meshing allocates)."""
    import numpy as np

    v = np.asarray(mesh.vertices, float)
    if len(v) == 0 or not np.all(np.isfinite(v)):
        raise InputError(f"{path}: vertices must be finite numbers")
    ext = float(np.ptp(v, axis=0).max())
    if not MIN_EXTENT_MM <= ext <= max_mm:
        raise InputError(
            f"{path}: largest extent {ext:.4g} is outside {MIN_EXTENT_MM:g}..{max_mm:g} mm: "
            "is the surface in mm?"
        )
    return mesh


def resample(mesh, edge_mm: float, name: str = ""):
    """Decimate a closed surface to triangles of about ``edge_mm`` (never refines).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    edge_mm : float
        Target edge length (mm).

    Returns
    -------
    trimesh.Trimesh
        Watertight, outward normals.
    """
    from biofoot.imaging.surfaces import repair

    target = max(MIN_FACES, int(mesh.area / (_EQUI_AREA * edge_mm**2)))
    out = mesh
    if len(mesh.faces) > target:
        out = mesh.simplify_quadric_decimation(face_count=target)
    return unfold(repair(out, name=name), name)


def unfold(mesh, name: str = ""):
    """Remove folded-over triangles (two neighbours turned back onto each other).

    A watertight surface can still overlap itself where two adjacent triangles fold by more
    than :data:`FOLD_DEG` (a trim cap through nearly collinear loft vertices: the VHF tibia of
    ``cases/vhf_right_loft.toml``); Gmsh refuses it ("Invalid boundary mesh (overlapping
    facets)"). Such a surface goes through MeshFix's self-intersection removal, kept when that
    leaves fewer folds; others are returned unchanged.
    """
    import pymeshfix
    import trimesh

    from biofoot.imaging.surfaces import repair

    folds = int((mesh.face_adjacency_angles > np.radians(FOLD_DEG)).sum())
    if folds == 0:
        return mesh
    v, f = pymeshfix.clean_from_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    out = repair(trimesh.Trimesh(v, f, process=True), name=name)
    left = int((out.face_adjacency_angles > np.radians(FOLD_DEG)).sum())
    if left >= folds:
        log.info("%s: %d folded triangle pair(s) that MeshFix does not remove, kept", name, folds)
        return mesh
    log.info(
        "%s: %d folded triangle pair(s) removed by MeshFix (%d left), volume %.1f -> %.1f mm^3",
        name or "surface",
        folds,
        left,
        mesh.volume,
        out.volume,
    )
    return out


def _signed_distance(mesh, points: np.ndarray) -> np.ndarray:
    """Signed distance (n,) mm of points to a closed mesh, positive inside (VTK implicit
    distance via :func:`biofoot.geometry.deviation.signed_distance`, ~100x faster than
    trimesh's)."""
    from biofoot.geometry.deviation import signed_distance

    return -signed_distance(np.asarray(mesh.vertices), np.asarray(mesh.faces), points)


def _close_pairs(meshes: dict, margin: float) -> list[tuple[str, str]]:
    names = list(meshes)
    lo = np.array([meshes[n].bounds[0] for n in names]) - margin
    hi = np.array([meshes[n].bounds[1] for n in names]) + margin
    pairs = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if np.all(lo[i] <= hi[j]) and np.all(lo[j] <= hi[i]):
                pairs.append((names[i], names[j]))
    return pairs


def _push(mesh, other, gap: float, outside: bool):
    """Move vertices of ``mesh`` closer than ``gap`` to ``other`` away from it along the normals.

    ``outside=True``: ``mesh`` must stay outside ``other`` (two bones); ``False``: ``mesh`` must
    stay inside ``other`` (a bone in the skin). Returns (new mesh, number of vertices moved).
    """
    import trimesh
    from scipy.spatial import cKDTree

    v = np.asarray(mesh.vertices)
    lo, hi = other.bounds[0] - gap, other.bounds[1] + gap
    near = np.flatnonzero(np.all((v >= lo) & (v <= hi), axis=1))
    if near.size == 0:
        return mesh, 0
    # only vertices near the other surface need the exact (slow) signed distance: one farther
    # than gap + its longest edge from all of its vertices is clear of it (deep overlaps of
    # two bones are a segmentation error that the mesher reports)
    reach = gap + float(other.edges_unique_length.max())
    dv, _ = cKDTree(np.asarray(other.vertices)).query(v[near], distance_upper_bound=reach)
    near = near[np.isfinite(dv)]
    if near.size == 0:
        return mesh, 0
    d = _signed_distance(other, v[near])  # > 0 inside other
    clearance = -d if outside else d
    bad = clearance < gap
    if not bad.any():
        return mesh, 0
    idx = near[bad]
    # move each offending vertex to the closest point of the other surface, offset by the gap
    # along that face's outward normal (outside) or against it (inside the skin)
    c, _, tri = trimesh.proximity.closest_point(other, v[idx])
    nrm = np.asarray(other.face_normals)[tri]
    sign = 1.0 if outside else -1.0
    v = v.copy()
    v[idx] = c + sign * (gap * 1.05 + 1e-3) * nrm
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False), int(idx.size)


def separate(bones: dict, skin, gap_mm: float, iterations: int = 10) -> dict:
    """Keep bones at least ``gap_mm`` apart from each other and inside the skin.

    Vertices of one bone that are closer than ``gap_mm`` to (or inside) a neighbour are moved
    inward along their normals; both bones of a pair share the correction. Repeated until no
    pair is too close.

    Parameters
    ----------
    bones : dict
        name -> closed ``trimesh.Trimesh`` (mm).
    skin : trimesh.Trimesh
    gap_mm : float
        Smallest surface-to-surface distance kept (mm), measured at the vertices.

    Returns
    -------
    dict
        name -> separated mesh (new objects; inputs unchanged).

    Raises
    ------
    InputError
        If the surfaces still overlap after ``iterations`` passes.
    """
    out = _vertex_passes(dict(bones), skin, gap_mm, iterations)
    # vertices clear of each other can still leave crossing triangles: cut the overlap out of
    # the second bone of each overlapping pair (exact booleans) and push apart again
    clash = [(a, b) for a, b in _close_pairs(out, gap_mm) if _overlap(out[a], out[b]) > 0]
    if clash:
        for a, b in clash:
            out[b] = _difference(out[b], out[a])
        log.info("bone overlaps cut away: %s", ", ".join(f"{a}/{b}" for a, b in clash))
        out = _vertex_passes(out, skin, gap_mm, iterations)
    # last resort: shrink the smaller bone of a still-crossing pair about its centroid
    for a, b in [(a, b) for a, b in _close_pairs(out, gap_mm) if _overlap(out[a], out[b]) > 0]:
        small = a if out[a].volume < out[b].volume else b
        other = b if small == a else a
        base = out[small]
        for k in range(1, int(MAX_SHRINK / SHRINK_STEP) + 1):
            c = np.asarray(base.vertices).mean(axis=0)
            f = 1.0 - k * SHRINK_STEP
            cand = base.copy()
            cand.vertices = c + (np.asarray(base.vertices) - c) * f
            if _overlap(cand, out[other]) == 0:
                out[small] = cand
                log.warning("bone %s shrunk %.0f %% to clear %s", small, 100 * (1 - f), other)
                break
    left = [(a, b) for a, b in _close_pairs(out, gap_mm) if _overlap(out[a], out[b]) > 0]
    if left:
        raise InputError(
            f"bone surfaces still intersect after separation: "
            f"{', '.join(f'{a}/{b}' for a, b in left)}; check the segmentation"
        )
    return out


def _manifold(m):
    import manifold3d as mf

    return mf.Manifold(mf.Mesh64(np.asarray(m.vertices, float), np.asarray(m.faces, np.uint64)))


def _overlap(a, b) -> float:
    """Intersection volume (mm^3) of two closed meshes (manifold3d)."""
    return float((_manifold(a) ^ _manifold(b)).volume())


def _difference(a, b):
    """``a`` minus ``b`` as a closed trimesh (largest piece)."""
    import trimesh

    from biofoot.imaging.surfaces import repair

    m = (_manifold(a) - _manifold(b)).to_mesh64()
    return repair(trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts)))


def _vertex_passes(out: dict, skin, gap_mm: float, iterations: int) -> dict:
    """Vertex pushes until no vertex is closer than the gap (or none touches)."""
    half = gap_mm / 2.0
    for it in range(iterations):
        moved = 0
        for a, b in _close_pairs(out, gap_mm):
            out[a], na = _push(out[a], out[b], half, outside=True)
            out[b], nb = _push(out[b], out[a], half, outside=True)
            moved += na + nb
        for n in out:
            out[n], ns = _push(out[n], skin, gap_mm, outside=False)
            moved += ns
        log.debug("separate pass %d: %d vertices moved", it + 1, moved)
        if moved == 0:
            return out
    # what Gmsh needs is surfaces that do not touch: accept a gap below gap_mm at a few vertices
    touching = sum(
        _push(out[a], out[b], TOUCH_MM, outside=True)[1] for a, b in _close_pairs(out, gap_mm)
    )
    touching += sum(_push(m, skin, TOUCH_MM, outside=False)[1] for m in out.values())
    if touching == 0:
        log.info(
            "bones apart: %d vertices still closer than %.1f mm (none touching)", moved, gap_mm
        )
        return out
    raise InputError(
        f"bone surfaces still closer than {gap_mm} mm after {iterations} passes: "
        "check the segmentation for overlapping or merged bones"
    )


def interior_point(mesh, others=(), rng_seed: int = 0, n: int = 400) -> np.ndarray:
    """A point (3,) inside ``mesh`` and outside every mesh in ``others``, deep inside.

    Candidates are sampled in the volume; the one farthest from all surfaces is returned.
    """
    import trimesh

    pts = trimesh.sample.volume_mesh(mesh, n, seed=rng_seed)
    if len(pts) == 0:
        raise InputError(f"{mesh.metadata.get('name', 'surface')}: no interior point found")
    depth = _signed_distance(mesh, pts)
    for o in others:
        lo, hi = o.bounds
        inbox = np.all((pts >= lo) & (pts <= hi), axis=1)
        if inbox.any():
            d = np.full(len(pts), -np.inf)
            d[inbox] = _signed_distance(o, pts[inbox])
            depth = np.minimum(depth, np.where(inbox, -d, np.inf))
    best = int(np.argmax(depth))
    if depth[best] <= 0:
        raise InputError("no point found inside the envelope and outside the bones")
    return np.asarray(pts[best], float)

"""The insole slab under the sole, sharing its top facets with the foot's plantar surface.

The skin is clipped by a plane ``contact_depth`` mm above the support plane (the tissue that
would be pressed flat by standing); the cut face is the footprint, and the insole is that
footprint extruded ``thickness`` mm down along the plane normal. The foot and the insole share
the footprint triangles, so TetGen meshes them with shared nodes (a bonded interface, as in the
seed's model: "a soft insole under the sole instead of contact elements").
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Footprint patches smaller than this (mm^2) stay skin (a sliver barely below the cut would
#: carry a spurious point load).
MIN_PATCH_MM2 = 60.0
#: Tolerance (mm) for a vertex to lie on the cutting plane.
PLANE_TOL_MM = 1e-4


@dataclass(frozen=True)
class SoleCut:
    """The clipped skin and the insole, as triangle soups sharing the footprint.

    Attributes
    ----------
    skin_vertices, skin_faces : (n, 3) float mm, (m, 3) int
        Clipped skin, closed (its footprint faces included), outward normals.
    insole_vertices, insole_faces : (k, 3) float mm, (l, 3) int
        The insole prism: footprint vertices first (the same coordinates as the skin's).
    footprint_area : float
        mm^2.
    plane_point, normal : (3,) float
        The cut plane (point mm, unit normal into the foot).
    thickness : float
        Insole thickness, mm.
    """

    skin_vertices: np.ndarray
    skin_faces: np.ndarray
    insole_vertices: np.ndarray
    insole_faces: np.ndarray
    footprint_area: float
    plane_point: np.ndarray
    normal: np.ndarray
    thickness: float


#: Skin vertices closer than this to the cut plane are moved to this distance first (mm).
CUT_CLEARANCE_MM = 0.3


def cut_sole(
    skin, point, normal, *, contact_depth: float, thickness: float, edge: float | None = None
) -> SoleCut:
    """Clip the skin at ``contact_depth`` above the plane and build the insole under it.

    Parameters
    ----------
    skin : trimesh.Trimesh
        Closed skin surface (mm).
    point, normal : (3,) float
        Support plane: a point and the unit normal pointing into the foot.
    contact_depth : float
        How far above the plane the sole is cut (mm, > 0).
    thickness : float
        Insole thickness (mm, > 0).
    edge : float, optional
        Re-triangulate the footprint with interior points about ``edge`` mm apart (the cut
        face of a clipped mesh has only its boundary vertices, i.e. long slivers).

    Raises
    ------
    InputError
        If the plane does not touch the foot (no footprint) or cuts it in two.
    """
    import manifold3d as mf

    if contact_depth <= 0 or thickness <= 0:
        raise InputError(
            f"contact_depth and thickness must be > 0 mm, got {contact_depth}, {thickness}"
        )
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    p0 = np.asarray(point, float)
    v = np.asarray(skin.vertices, float)
    low = float(np.min((v - p0) @ n))
    if low > contact_depth:
        raise InputError(
            f"insole plane does not touch the foot: the lowest skin point is {low:.1f} mm above "
            f"it, more than the contact depth {contact_depth} mm"
        )
    cut = p0 + contact_depth * n
    # skin vertices just off the cut plane would leave footprint edges of micrometres (and
    # insole walls of 8 mm by 0.001 mm: degenerate tets); move them CUT_CLEARANCE_MM off it
    hv = (v - cut) @ n
    near = np.abs(hv) < CUT_CLEARANCE_MM
    if near.any():
        v = v.copy()
        side = np.where(hv[near] < 0, -1.0, 1.0)
        v[near] += np.outer(side * CUT_CLEARANCE_MM - hv[near], n)
    m = mf.Manifold(mf.Mesh64(v, np.asarray(skin.faces, np.uint64)))
    clipped = m.trim_by_plane(tuple(n), float(cut @ n))
    mesh = clipped.to_mesh64()
    V = np.array(mesh.vert_properties, float)[:, :3]
    F = np.asarray(mesh.tri_verts, np.int64)
    if len(F) == 0:
        raise InputError("insole plane lies above the whole foot: nothing left after the cut")
    h = (V - cut) @ n
    on = np.abs(h) < 10 * PLANE_TOL_MM + 1e-5 * np.abs(V).max()
    V[on] -= np.outer(h[on], n)  # snap float32 round-off onto the plane
    cap = on[F].all(axis=1)
    if not cap.any():
        raise InputError(
            f"insole plane does not touch the foot: no footprint at {contact_depth} mm depth"
        )
    if edge is not None:
        V, F, cap = _refine_cap(V, F, cap, n, edge)
    cap = _drop_small_patches(V, F, cap)
    if not cap.any():
        raise InputError(
            f"insole plane does not touch the foot: no footprint patch of {MIN_PATCH_MM2} mm^2 "
            f"at {contact_depth} mm depth"
        )
    capF = F[cap]
    tri = V[capF]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    # boundary edges of the footprint, oriented as in the cap faces (outward normal -n)
    e = np.concatenate([capF[:, [0, 1]], capF[:, [1, 2]], capF[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = e[cnt[inv.ravel()] == 1]
    cap_v = np.unique(capF)
    local = -np.ones(len(V), np.int64)
    local[cap_v] = np.arange(len(cap_v))
    top = V[cap_v]
    nt = len(cap_v)
    ins_v = np.vstack([top, top - thickness * n])
    f_top = local[capF][:, ::-1]  # insole top faces point +n (out of the insole)
    f_bot = local[capF] + nt  # bottom faces point -n
    a, b = local[bnd[:, 0]], local[bnd[:, 1]]
    # cap edge a->b runs with the insole's outside on its right seen from -n: wall quads
    walls = np.concatenate([np.c_[a, a + nt, b + nt], np.c_[a, b + nt, b]])
    ins_f = _outward(ins_v, np.vstack([f_top, f_bot, walls]))
    return SoleCut(V, F, ins_v, ins_f, float(area.sum()), p0, n, float(thickness))


def _outward(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Faces (m, 3) with consistent winding and outward normals (trimesh repair)."""
    import trimesh

    m = trimesh.Trimesh(v, f, process=False)
    trimesh.repair.fix_winding(m)
    if m.volume < 0:
        m.invert()
    return np.asarray(m.faces, np.int64)


def _refine_cap(V, F, cap, n, edge):
    """Replace the cap faces by a Delaunay triangulation with interior points.

    Keeps the cap's boundary vertices and edges (shared with the skin). Falls back to the
    original cap if the triangulation does not reproduce every boundary edge.
    """
    from matplotlib.path import Path as MplPath
    from scipy.spatial import Delaunay, cKDTree

    capF = F[cap]
    e = np.concatenate([capF[:, [0, 1]], capF[:, [1, 2]], capF[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = e[cnt[inv.ravel()] == 1]
    bv = np.unique(bnd)
    u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    o = V[bv].mean(axis=0)
    xy = np.c_[(V - o) @ u, (V - o) @ w]
    lo, hi = xy[bv].min(axis=0), xy[bv].max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], edge), np.arange(lo[1], hi[1], edge))
    grid = np.c_[gx.ravel(), gy.ravel()]
    # interior: inside some cap face and away from the boundary
    inside = np.zeros(len(grid), bool)
    for f in capF:
        inside |= MplPath(xy[f]).contains_points(grid)
    seg_pts = np.concatenate(
        [xy[bnd[:, 0]] + t * (xy[bnd[:, 1]] - xy[bnd[:, 0]]) for t in np.linspace(0, 1, 6)]
    )
    d, _ = cKDTree(seg_pts).query(grid)
    pts = grid[inside & (d > 0.6 * edge)]
    if len(pts) == 0:
        return V, F, cap
    allxy = np.vstack([xy[bv], pts])
    tri = Delaunay(allxy).simplices
    cen = allxy[tri].mean(axis=1)
    keep = np.zeros(len(tri), bool)
    for f in capF:
        keep |= MplPath(xy[f]).contains_points(cen)
    tri = tri[keep]
    ids = np.concatenate([bv, len(V) + np.arange(len(pts))])
    newF = ids[tri]
    te = np.sort(np.concatenate([newF[:, [0, 1]], newF[:, [1, 2]], newF[:, [2, 0]]]), axis=1)
    have = {tuple(x) for x in te.tolist()}
    if not all(tuple(x) in have for x in np.sort(bnd, axis=1).tolist()):
        log.info("footprint re-triangulation lost boundary edges: kept the original cap")
        return V, F, cap
    newV = np.vstack([V, o + pts[:, :1] * u + pts[:, 1:] * w])
    # orient like the old cap (normal -n)
    p = newV[newF]
    nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = nrm @ n > 0
    newF[flip] = newF[flip][:, ::-1]
    F2 = np.vstack([F[~cap], newF])
    cap2 = np.r_[np.zeros((~cap).sum(), bool), np.ones(len(newF), bool)]
    return newV, F2, cap2


def _drop_small_patches(V, F, cap):
    """Cap mask without the connected footprint patches smaller than MIN_PATCH_MM2."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    idx = np.flatnonzero(cap)
    f = F[idx]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(V), len(V)))
    _, comp = connected_components(g, directed=False)
    fc = comp[f[:, 0]]
    t = V[f]
    a = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    _, inv = np.unique(fc, return_inverse=True)
    patch = np.bincount(inv, weights=a)
    out = cap.copy()
    out[idx[patch[inv] < MIN_PATCH_MM2]] = False
    return out

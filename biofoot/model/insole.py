"""The insole slab under the sole, sharing its top facets with the foot's plantar surface.

The skin is clipped by a plane ``contact_depth`` mm above the support plane (the tissue that
would be pressed flat by standing); the cut face is the footprint, and the insole is that
footprint extruded ``thickness`` mm down along the plane normal. The foot and the insole share
the footprint triangles, so TetGen meshes them with shared nodes (a bonded interface, as in the
seed's model: "a soft insole under the sole instead of contact elements").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError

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


def cut_sole(skin, point, normal, *, contact_depth: float, thickness: float) -> SoleCut:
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
    m = mf.Manifold(mf.Mesh(v.astype(np.float32), np.asarray(skin.faces, np.uint32)))
    clipped = m.trim_by_plane(tuple(n), float(cut @ n))
    mesh = clipped.to_mesh()
    V = np.asarray(mesh.vert_properties, float)[:, :3]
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
    ins_f = np.vstack([f_top, f_bot, walls])
    return SoleCut(V, F, ins_v, ins_f, float(area.sum()), p0, n, float(thickness))

"""Kinematic measures of a solved foot: navicular drop, arch height change, subtalar slip, MT1 head.

All from the corner-node displacements of named bone regions, in the foot frame (mm):

- navicular drop: downward displacement (along -up) of the navicular's lowest node region
  (nodes within 3 mm of its lowest point), positive = the arch drops;
- arch height change: change of the height of that navicular point above the line joining the
  calcaneal and first-metatarsal-head plantar points (negative = flattening);
- subtalar slip: tangential relative displacement of the talus against the calcaneus at the
  subtalar joint (nodes of each bone within ``JOINT_NEAR_MM`` of the other), tangential to the
  mean joint normal;
- first metatarsal head displacement: mean displacement of the distal 10 mm of metatarsal 1.
"""

from __future__ import annotations

import numpy as np

from biofoot.model.frame import require_bones

#: A node is "at the joint" when it is within this distance of the other bone (mm).
JOINT_NEAR_MM = 4.0
#: Neighbourhood of a landmark node used to average displacements (mm).
LANDMARK_RADIUS_MM = 3.0
#: Distal length of the first metatarsal taken as its head (mm).
HEAD_LENGTH_MM = 10.0
MEASURE_BONES = ("navicular", "calcaneus", "talus", "metatarsal_1")


def _bone_nodes(mesh, name: str) -> np.ndarray:
    rid = mesh.region_id(name)
    corner = mesh.elements[mesh.region == rid][:, :4]
    return np.unique(corner)


def _mean_u(u, nodes_xyz, ids, centre, radius=LANDMARK_RADIUS_MM) -> np.ndarray:
    d = np.linalg.norm(nodes_xyz[ids] - centre, axis=1)
    sel = ids[d <= max(radius, d.min() + 1e-9)]
    return u[sel].mean(axis=0)


def foot_measures(mesh, u: np.ndarray, frame) -> dict:
    """Derived measures (mm) of a displacement field on the foot mesh.

    Parameters
    ----------
    mesh : biofoot.fem.TetMesh
        The solved mesh (region names as in the model).
    u : (n, 3) float
        Nodal displacement, mm.
    frame : biofoot.model.frame.FootFrame
    """
    require_bones(mesh.region_names, MEASURE_BONES, "the foot measures")
    x = mesh.nodes
    up = frame.up
    ids = {b: _bone_nodes(mesh, b) for b in MEASURE_BONES}
    h = {b: frame.height(x[i]) for b, i in ids.items()}
    nav_pt = x[ids["navicular"][np.argmin(h["navicular"])]]
    s_cal = (x[ids["calcaneus"]] - frame.origin) @ frame.forward
    cal_back = ids["calcaneus"][s_cal <= s_cal.min() + 0.3 * np.ptp(s_cal)]
    cal_pt = x[cal_back[np.argmin(frame.height(x[cal_back]))]]
    mt = ids["metatarsal_1"]
    s_mt = (x[mt] - frame.origin) @ frame.forward
    head = mt[s_mt >= s_mt.max() - HEAD_LENGTH_MM]
    mt_pt = x[head[np.argmin(frame.height(x[head]))]]
    u_nav = _mean_u(u, x, ids["navicular"], nav_pt)
    u_cal = _mean_u(u, x, ids["calcaneus"], cal_pt)
    u_mt = _mean_u(u, x, head, mt_pt)

    # arch height: navicular above the calcaneus - MT1 line, before and after
    def arch(p_nav, p_cal, p_mt):
        d = p_mt - p_cal
        t = np.clip((p_nav - p_cal) @ d / (d @ d), 0.0, 1.0)
        return float((p_nav - (p_cal + t * d)) @ up)

    h0 = arch(nav_pt, cal_pt, mt_pt)
    h1 = arch(nav_pt + u_nav, cal_pt + u_cal, mt_pt + u_mt)
    slip, normal = subtalar_slip(x, u, ids["talus"], ids["calcaneus"])
    u_head = u[head].mean(axis=0)
    return {
        "navicular_drop_mm": round(float(-(u_nav @ up)), 4),
        "arch_height_mm": round(h0, 3),
        "arch_height_change_mm": round(h1 - h0, 4),
        "subtalar_slip_mm": round(slip, 4),
        "subtalar_normal": np.round(normal, 4).tolist(),
        "mt1_head_displacement_mm": np.round(u_head, 4).tolist(),
        "mt1_head_displacement_magnitude_mm": round(float(np.linalg.norm(u_head)), 4),
        "max_displacement_mm": round(float(np.linalg.norm(u, axis=1).max()), 4),
    }


def subtalar_slip(x, u, talus_ids, calc_ids) -> tuple[float, np.ndarray]:
    """Tangential relative displacement (mm) of talus against calcaneus and the joint normal."""
    from scipy.spatial import cKDTree

    dt, _ = cKDTree(x[calc_ids]).query(x[talus_ids])
    dc, _ = cKDTree(x[talus_ids]).query(x[calc_ids])
    near_t = talus_ids[dt <= max(JOINT_NEAR_MM, dt.min() + 1.0)]
    near_c = calc_ids[dc <= max(JOINT_NEAR_MM, dc.min() + 1.0)]
    normal = x[near_t].mean(axis=0) - x[near_c].mean(axis=0)
    normal /= max(np.linalg.norm(normal), 1e-12)
    rel = u[near_t].mean(axis=0) - u[near_c].mean(axis=0)
    tang = rel - (rel @ normal) * normal
    return float(np.linalg.norm(tang)), normal

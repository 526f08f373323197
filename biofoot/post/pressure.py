"""Plantar pressure on the insole top, from the insole's own nodal forces.

The insole is bonded to the sole (shared nodes), so the force the foot puts on the insole at each
interface node is the insole's internal force there, ``f = K_insole u`` (the stiffness of the
insole elements alone times the solved displacement). Its component along the insole normal is
the contact force of that node; the nodal forces sum exactly (to solver tolerance) to the load
carried by the insole. Each node has a tributary area (each 6-node facet split into its four
linear sub-triangles, a third of each to its corners); a facet's pressure is the force of its
six nodes over their tributary areas — a local average that stays finite at sliver facets (the
TET10 consistent forces alternate between corner and mid-edge nodes, so single-node ratios are
noisy). The total contact force is the exact nodal sum.
Compressive pressure is positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Pressure above which a facet counts as in contact, kPa (order of the 1-5 kPa thresholds of
#: plantar pressure plates, e.g. Novel emed 1-2 kPa).
CONTACT_THRESHOLD_KPA = 2.0
#: Sub-triangles of a 6-node facet (corners a, b, c; mid-edges ab, bc, ca at 3, 4, 5).
_SUBTRI = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])
#: Sensor pitch of the pressure-plate readout (mm): a square grid of 5 mm cells on the support
#: plane, the resolution of a 4 sensors/cm^2 plate (Novel emed). A cell's pressure is the
#: contact force inside it over its area, as a plate measures it; peaks read on it do not
#: depend on the mesh's facet size (a single facet's value does: the penalty pressure of a
#: quadratic contact surface alternates from facet to facet).
SENSOR_PITCH_MM = 5.0
#: Zones along the foot as fractions of the footprint length from the heel.
HEEL_ZONE = (0.0, 0.3)
FOREFOOT_ZONE = (0.55, 1.0)


@dataclass(frozen=True)
class PlantarPressure:
    """Pressure per insole-top facet.

    Attributes
    ----------
    facets : (f, 6) int
        TET10 facets of the insole top.
    centroids : (f, 3) float
        mm.
    area : (f,) float
        mm^2.
    pressure : (f,) float
        MPa, compression positive.
    node_force : (k,) float
        Normal contact force per interface node, N (compression positive).
    total_force : float
        Sum of the normal contact forces, N.
    corners : (f, 3, 3) float or None
        Corner positions of each facet (mm).
    """

    facets: np.ndarray
    centroids: np.ndarray
    area: np.ndarray
    pressure: np.ndarray
    node_force: np.ndarray
    total_force: float
    corners: np.ndarray | None = None

    def contact_area(self, threshold_kpa: float = CONTACT_THRESHOLD_KPA) -> float:
        """Area (mm^2) of facets with pressure above ``threshold_kpa``."""
        return float(self.area[self.pressure * 1e3 > threshold_kpa].sum())

    def peak(self, mask: np.ndarray | None = None) -> float:
        """Peak pressure (MPa) over all facets or the masked ones."""
        p = self.pressure if mask is None else self.pressure[mask]
        return float(p.max()) if p.size else 0.0


def _tri_area(p: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(
        np.cross(p[..., 1, :] - p[..., 0, :], p[..., 2, :] - p[..., 0, :]), axis=-1
    )


def plantar_pressure(
    result, normal: np.ndarray, insole: str = "insole", top_set: str = "insole_top"
) -> PlantarPressure:
    """Pressure on the insole top of a solved foot model.

    Parameters
    ----------
    result : biofoot.fem.Result
    normal : (3,) float
        Unit insole normal pointing into the foot.
    insole : str
        Region name of the insole.
    top_set : str
        Facet set of the insole / foot interface in the model.
    """
    from biofoot.fem import assemble_stiffness

    model = result.model
    mesh = model.mesh
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    ins = mesh.region == mesh.region_id(insole)
    K = assemble_stiffness(mesh.nodes, mesh.elements[ins], model.E[ins], model.nu[ins])
    u = result.displacement.ravel()
    f_int = (K @ u[: K.shape[1]]).reshape(-1, 3)
    facets = model.sets[top_set].facets
    nodes = np.unique(facets)
    # force of the foot on the insole at each interface node, normal part, compression > 0
    fn = -(f_int[nodes] @ n)
    pos = np.full(mesh.n_nodes, -1)
    pos[nodes] = np.arange(len(nodes))
    sub = facets[:, _SUBTRI]  # (f, 4, 3)
    a_sub = _tri_area(mesh.nodes[sub])  # (f, 4)
    trib = np.zeros(len(nodes))
    np.add.at(trib, pos[sub].reshape(-1), np.repeat(a_sub.reshape(-1) / 3.0, 3))
    # facet pressure: contact force over tributary area of its six nodes (a local average
    # that stays finite at sliver facets); the total force is the exact nodal sum
    facet_force = fn[pos[facets]].sum(axis=1)
    facet_trib = trib[pos[facets]].sum(axis=1)
    area = a_sub.sum(axis=1)
    return PlantarPressure(
        facets,
        mesh.nodes[facets[:, :3]].mean(axis=1),
        area,
        facet_force / np.maximum(facet_trib, 1e-300),
        fn,
        float(fn.sum()),
        mesh.nodes[facets[:, :3]],
    )


def contact_pressure(result, name: str) -> PlantarPressure:
    """Pressure on the skin facets of a solved contact pair (MPa, from the contact forces).

    Each slave facet's pressure is the area-weighted mean of the contact pressure at its
    quadrature points (``p_q = -k g_q`` where the gap is closed); ``node_force`` holds the
    force per point, and ``total_force`` their exact sum (N).
    """
    c = next(k for k in result.model.contacts if k.name == name)
    x = np.concatenate([result.displacement.ravel(), result.anchor_displacement.ravel()])
    active = c.gaps(x) < 0.0
    p = c.pressure(x, active)
    force = c.area * p
    nf = len(c.facets)
    area = np.bincount(c.facet_of, c.area, nf)
    fsum = np.bincount(c.facet_of, force, nf)
    nodes = result.model.mesh.nodes
    return PlantarPressure(
        c.facets,
        nodes[c.facets[:, :3]].mean(axis=1),
        area,
        fsum / np.maximum(area, 1e-300),
        force,
        float(force.sum()),
        nodes[c.facets[:, :3]],
    )


#: Each facet is split into this many squared sub-triangles for the sensor grid: a cell then
#: holds its share of a facet it cuts to about a sub-triangle's size (0.5 mm for 4 mm facets).
SENSOR_SUBDIVISION = 8


def _subtriangle_centres(level: int) -> np.ndarray:
    """Barycentric centres (level^2, 3) of the ``level^2`` equal sub-triangles of a triangle."""
    out = []
    for i in range(level):
        for j in range(level - i):
            out.append([i + 1 / 3, j + 1 / 3, level - i - j - 2 / 3])  # upright
            if i + j < level - 1:
                out.append([i + 2 / 3, j + 2 / 3, level - i - j - 4 / 3])  # inverted
    return np.array(out) / level


def sensor_grid(pp: PlantarPressure, frame, pitch_mm: float = SENSOR_PITCH_MM) -> dict:
    """The contact pressure read on a square sensor grid on the support plane (a pressure plate).

    Cells of ``pitch_mm`` (the frame's forward and medial axes, aligned with the frame origin:
    the same grid for every run of a foot). Each facet's force (its pressure times its area)
    is spread evenly over :data:`SENSOR_SUBDIVISION` ^ 2 equal sub-triangles; a cell's
    pressure is the force of the sub-triangles whose centres project into it over the cell's
    area. The cells' forces sum to the facets' (the contact force of a contact pair).

    Parameters
    ----------
    pp : PlantarPressure
        With ``corners``.
    frame : biofoot.model.frame.FootFrame
        Anything with ``to_local`` (points (n, 3) -> (forward, medial, up) mm).
    pitch_mm : float

    Returns
    -------
    dict
        ``cells`` (c, 2) int cell indices (forward, medial) of the cells that carry force,
        ``centres`` (c, 2) mm in the frame's plane, ``pressure_kPa`` (c,), ``pitch_mm``, and
        ``facet_kPa`` (f,): each facet's cell pressure (the cell of its centroid; 0 where no
        force fell).
    """
    if pp.corners is None:
        raise ValueError("sensor_grid needs a PlantarPressure with corners")
    bary = _subtriangle_centres(SENSOR_SUBDIVISION)
    pts = np.einsum("sk,fkd->fsd", bary, np.asarray(pp.corners, float))  # (f, s, 3)
    load = np.clip(np.asarray(pp.pressure, float), 0.0, None) * np.asarray(pp.area, float)
    frc = np.repeat(load / len(bary), len(bary))

    def cell(x):
        loc = frame.to_local(np.asarray(x, float).reshape(-1, 3))[:, :2]
        return np.floor(loc / pitch_mm).astype(np.int64)

    keys, inv = np.unique(cell(pts), axis=0, return_inverse=True)
    force = np.bincount(inv.ravel(), frc, len(keys))
    keep = force > 0
    keys, force = keys[keep], force[keep]
    p = force / pitch_mm**2 * 1e3
    lookup = {tuple(k): v for k, v in zip(keys.tolist(), p.tolist(), strict=True)}
    facet_kpa = np.array([lookup.get(tuple(k), 0.0) for k in cell(pp.centroids).tolist()])
    return {
        "cells": keys,
        "centres": (keys + 0.5) * pitch_mm,
        "pressure_kPa": p,
        "pitch_mm": float(pitch_mm),
        "facet_kPa": facet_kpa,
    }


def zone_masks(pp: PlantarPressure, frame) -> dict[str, np.ndarray]:
    """Boolean facet masks of the heel and forefoot zones (fractions of footprint length)."""
    s = (pp.centroids - frame.origin) @ frame.forward
    t = (s - s.min()) / max(np.ptp(s), 1e-9)
    return {
        "heel": (t >= HEEL_ZONE[0]) & (t <= HEEL_ZONE[1]),
        "forefoot": (t >= FOREFOOT_ZONE[0]) & (t <= FOREFOOT_ZONE[1]),
    }


def pressure_summary(pp: PlantarPressure, frame, applied_normal_N: float) -> dict:
    """Peak pressures (kPa) overall, heel and forefoot, contact area, force balance."""
    zones = zone_masks(pp, frame)
    err = (pp.total_force - applied_normal_N) / applied_normal_N if applied_normal_N else 0.0
    return {
        "peak_pressure_kPa": round(pp.peak() * 1e3, 2),
        "peak_heel_kPa": round(pp.peak(zones["heel"]) * 1e3, 2),
        "peak_forefoot_kPa": round(pp.peak(zones["forefoot"]) * 1e3, 2),
        "mean_pressure_kPa": round(pp.total_force / max(pp.contact_area(), 1e-9) * 1e3, 2),
        "contact_area_mm2": round(pp.contact_area(), 1),
        "contact_threshold_kPa": CONTACT_THRESHOLD_KPA,
        "contact_force_N": round(pp.total_force, 3),
        "applied_load_N": round(applied_normal_N, 3),
        "force_balance_rel_error": float(err),
        "footprint_islands": footprint_islands(pp),
    }


def footprint_islands(pp: PlantarPressure, threshold_kPa: float | None = None) -> int:
    """Number of connected contact regions: facets above ``threshold_kPa`` (default
    :data:`CONTACT_THRESHOLD_KPA`) joined when they share a corner node."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    thr = CONTACT_THRESHOLD_KPA if threshold_kPa is None else threshold_kPa
    on = np.flatnonzero(np.asarray(pp.pressure) * 1e3 > thr)
    if len(on) == 0:
        return 0
    corners = np.asarray(pp.facets)[on, :3]
    _, node = np.unique(corners.ravel(), return_inverse=True)
    rows = np.repeat(np.arange(len(on)), 3)
    inc = csr_matrix((np.ones(len(rows)), (rows, node)), shape=(len(on), node.max() + 1))
    count, _ = connected_components(inc @ inc.T, directed=False)
    return int(count)

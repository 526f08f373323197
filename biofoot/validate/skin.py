"""The model's skin from a solved case: the outer surface of the foot (not the insole), its
FE displacement, and zones (heel, midfoot, forefoot, dorsum, malleoli, leg).

The skin is the boundary of the non-insole tets (corner nodes, outward triangles), the
footprint included and the top cut of the leg left out; the deformed skin is the same triangles
moved by the FE displacement.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import InputError

#: Zones of the skin, in the order of their integer codes.
ZONES = ("heel", "midfoot", "forefoot", "dorsum", "malleoli", "leg")
#: Footprint-length fractions: heel < 0.30 <= midfoot < 0.55 <= forefoot (as post.pressure).
HEEL_END, FOREFOOT_START = 0.30, 0.55
#: Skin within this distance (mm) of the distal tip of the tibia / fibula is "malleoli".
MALLEOLUS_RADIUS_MM = 22.0
#: Skin with an upward normal (cosine above this) over the mid- and forefoot is "dorsum".
DORSUM_COS = 0.35
#: Skin higher than this above the malleoli tips (mm) is "leg".
LEG_ABOVE_MALLEOLI_MM = 25.0
#: Faces within this of the highest node (mm, along up) with an upward normal: the leg's cut.
TOP_CUT_MM = 1.0


@dataclass(frozen=True)
class Skin:
    """The model's skin.

    Attributes
    ----------
    vertices : (n, 3) float
        Undeformed skin vertices, mm.
    faces : (m, 3) int
        Outward triangles.
    displacement : (n, 3) float
        FE displacement of the vertices, mm.
    zone : (n,) int
        Index into :data:`ZONES`.
    up, forward, medial : (3,) float
        Foot frame directions (model.json).
    """

    vertices: np.ndarray
    faces: np.ndarray
    displacement: np.ndarray
    zone: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    medial: np.ndarray

    @property
    def deformed(self) -> np.ndarray:
        """Deformed vertices (n, 3) mm."""
        return self.vertices + self.displacement

    def with_displacement(self, u: np.ndarray) -> Skin:
        return Skin(self.vertices, self.faces, u, self.zone, self.up, self.forward, self.medial)


def boundary_faces(tets: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Faces (k, 3) that belong to one tet only, wound outward.

    Parameters
    ----------
    tets : (m, 4) int
        Positively oriented linear tets (corner nodes).
    nodes : (n, 3) float
    """
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    f = tets[:, local].reshape(-1, 3)
    key = np.sort(f, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    f = f[cnt[inv.ravel()] == 1]
    # orient outward: the opposite corner of the owning tet is on the negative side
    p = nodes[f]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    c = nodes[tets].mean(axis=1)
    owner = np.repeat(np.arange(len(tets)), 4)[cnt[inv.ravel()] == 1]
    flip = np.einsum("ij,ij->i", n, p[:, 0] - c[owner]) < 0
    f[flip] = f[flip][:, ::-1]
    return f


def read_skin(result_vtu: str | Path, model_json: str | Path) -> Skin:
    """The skin of a solved foot case.

    Parameters
    ----------
    result_vtu : path
        ``result.vtu`` of the solve stage (TET10 cells, point data ``displacement``, cell
        data ``region``).
    model_json : path
        ``model.json`` of the mesh stage (frame, region names).
    """
    import meshio

    result_vtu, model_json = Path(result_vtu), Path(model_json)
    for p in (result_vtu, model_json):
        if not p.is_file():
            raise InputError(f"{p}: file not found")
    res = meshio.read(result_vtu)
    if "displacement" not in res.point_data:
        raise InputError(f"{result_vtu}: no point data 'displacement' (not an FE result?)")
    blocks = [i for i, c in enumerate(res.cells) if c.type.startswith("tetra")]
    if not blocks or "region" not in res.cell_data:
        raise InputError(f"{result_vtu}: expected tetra cells with cell data 'region'")
    tets = np.concatenate([res.cells[i].data[:, :4] for i in blocks])
    region = np.concatenate([np.asarray(res.cell_data["region"][i]) for i in blocks]).astype(int)
    info = json.loads(model_json.read_text())
    names = {int(k): v for k, v in info["regions"].items()}
    fr = info["frame"]
    up, fwd, med = (np.asarray(fr[k], float) for k in ("up", "forward", "medial"))
    nodes = np.asarray(res.points, float)
    u = np.asarray(res.point_data["displacement"], float)
    insole = [k for k, v in names.items() if v == "insole"]
    foot = ~np.isin(region, insole)
    faces = boundary_faces(tets[foot], nodes)
    p = nodes[faces]
    nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    top = float((nodes[np.unique(tets[foot])] @ up).max())
    cap = np.all(p @ up > top - TOP_CUT_MM, axis=1) & (nrm @ up > 0.9)
    faces = faces[~cap]
    used = np.unique(faces)
    remap = np.full(len(nodes), -1)
    remap[used] = np.arange(len(used))
    v = nodes[used]
    f = remap[faces]
    bone_tips = {}
    for bone in ("tibia", "fibula"):
        ids = [k for k, n in names.items() if n == bone]
        if ids:
            bn = nodes[np.unique(tets[np.isin(region, ids)])]
            bone_tips[bone] = bn[np.argmin(bn @ up)]
    zone = skin_zones(v, f, up, fwd, bone_tips)
    return Skin(v, f, u[used], zone, up, fwd, med)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3)."""
    p = vertices[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def skin_zones(vertices: np.ndarray, faces: np.ndarray, up, forward, bone_tips: dict) -> np.ndarray:
    """Zone index (n,) per skin vertex (see :data:`ZONES`).

    Malleoli: within :data:`MALLEOLUS_RADIUS_MM` of the distal tip of the tibia or fibula;
    leg: above the malleoli tips by :data:`LEG_ABOVE_MALLEOLI_MM`; dorsum: upward normal over
    the mid- and forefoot; the rest by footprint-length fraction (heel, midfoot, forefoot).
    """
    s = vertices @ forward
    h = vertices @ up
    frac = (s - s.min()) / max(float(np.ptp(s)), 1e-9)
    zone = np.where(frac < HEEL_END, 0, np.where(frac < FOREFOOT_START, 1, 2))
    vn = vertex_normals(vertices, faces)
    zone = np.where((vn @ up > DORSUM_COS) & (frac >= HEEL_END), 3, zone)
    if bone_tips:
        tips = np.array(list(bone_tips.values()))
        d = np.linalg.norm(vertices[:, None, :] - tips[None], axis=2).min(axis=1)
        zone = np.where(h > float((tips @ up).max()) + LEG_ABOVE_MALLEOLI_MM, 5, zone)
        zone = np.where(d < MALLEOLUS_RADIUS_MM, 4, zone)
    return zone.astype(int)

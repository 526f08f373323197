"""Conforming multi-region tet mesh of the foot with Gmsh, written as VTU.

Every closed surface becomes a discrete Gmsh surface: the clipped skin (split into the rest and
the footprint), the insole prism (its top is the same footprint triangles), each bone and
optional capsules. Volumes are built from surface loops (soft tissue = skin minus bones and
capsules; one insole volume per footprint patch; one volume per bone/capsule) and meshed at once
by Gmsh's 3-D Delaunay with Netgen optimisation, so regions share nodes on every interface and
the surface triangles are kept. Joint gaps between two bones closer than ``cartilage_gap_mm``
become ``cartilage`` (see :func:`mark_cartilage`).

Mesher choice, measured on the phantom foot (contended 2-core machine, coarse surfaces,
bone edge 4 mm / skin 6 mm): TetGen ``pq1.8/12`` 8.4 s, 271k tets (refines the 1 mm joint
gaps hard), ``pQ`` 0.2 s but slivers (1 % of tets under 0.6 deg); Gmsh Delaunay + Netgen
6 s, 40k tets, 1 % under 4.9 deg; pytetwild was ruled out (skin alone at 3 mm: 478 s).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.model.insole import SoleCut
from biofoot.model.quality import push_slivers, relocate_slivers

log = logging.getLogger(__name__)

SOFT_TISSUE = "soft_tissue"
INSOLE = "insole"
CARTILAGE = "cartilage"
#: Seed of the bone-surface samples that find joint gaps (bone k uses seed + k).
CARTILAGE_SAMPLE_SEED = 0


@dataclass(frozen=True)
class SizePreset:
    """Mesh size: surface edge lengths and the largest tet edge (mm)."""

    bone_edge: float
    skin_edge: float
    max_size: float


#: Presets, tuned on the phantom foot (tiny ~10k for the demo and tests, coarse ~40k,
#: standard ~200k tets); medium (~100k tets on the VHF foot) is the real foot's contact
#: model (coarse leaves degenerate tets between the VHF's close bones).
PRESETS = {
    "tiny": SizePreset(bone_edge=6.0, skin_edge=10.0, max_size=10.0),
    "coarse": SizePreset(bone_edge=4.0, skin_edge=6.0, max_size=6.0),
    "medium": SizePreset(bone_edge=3.0, skin_edge=4.5, max_size=5.0),
    "standard": SizePreset(bone_edge=2.2, skin_edge=3.2, max_size=3.5),
}


@dataclass(frozen=True)
class FootMesh:
    """A multi-region linear tet mesh.

    Attributes
    ----------
    nodes : (n, 3) float
        mm.
    elements : (m, 4) int
        Linear tets, positive orientation.
    region : (m,) int
        Region id per element.
    region_names : dict
        id -> name.
    meta : dict
        Free-form provenance (preset, timings, counts).
    """

    nodes: np.ndarray
    elements: np.ndarray
    region: np.ndarray
    region_names: dict
    meta: dict = field(default_factory=dict)

    def region_id(self, name: str) -> int:
        for k, v in self.region_names.items():
            if v == name:
                return k
        raise InputError(f"mesh has no region {name!r} (regions: {', '.join(self.names())})")

    def names(self) -> list[str]:
        return [self.region_names[k] for k in sorted(self.region_names)]

    def counts(self) -> dict[str, int]:
        ids, c = np.unique(self.region, return_counts=True)
        return {self.region_names[int(i)]: int(n) for i, n in zip(ids, c, strict=True)}


def tet_mesh(
    bones: dict,
    sole: SoleCut,
    *,
    preset: SizePreset,
    capsules: dict | None = None,
    cartilage_gap_mm: float = 0.0,
    what: str = "the foot",
) -> FootMesh:
    """Mesh the foot: bones, capsules, soft tissue and insole as one conforming tet mesh.

    Parameters
    ----------
    bones : dict
        name -> closed ``trimesh.Trimesh`` (mm), already resampled and separated, inside the
        clipped skin of ``sole``.
    sole : SoleCut
        Clipped skin and insole (:func:`biofoot.model.insole.cut_sole`).
    preset : SizePreset
    capsules : dict, optional
        name -> closed ``trimesh.Trimesh`` not intersecting bones or skin.
    cartilage_gap_mm : float
        When > 0, soft-tissue elements in joint gaps narrower than this become ``cartilage``.

    Returns
    -------
    FootMesh
        Linear tets; the FE engine promotes them to TET10.
    """
    from biofoot.model.mesher import GmshJob, mesh_in_child

    closed = {**bones, **(capsules or {})}
    V, surfaces, insoles = _surface_sets(sole, closed)
    names = {1: SOFT_TISSUE, 2: INSOLE}
    keys = list(surfaces)
    tags = {key: k for k, key in enumerate(keys, start=1)}
    prints = [tags[("print", i)] for i in range(len(insoles))]
    holes = [[tags[("closed", n)]] for n in closed]
    volumes = [(1, [[tags[("skin", 0)], *prints], *holes], "soft tissue")]
    vol_region = {1: 1}
    for i in range(len(insoles)):
        loop = [tags[("insole", i)], tags[("print", i)]]
        volumes.append((1000 + i, [loop], f"insole block {i}"))
        vol_region[1000 + i] = 2
    for k, name in enumerate(closed, start=10):
        volumes.append((k, [[tags[("closed", name)]]], _label(("closed", name), bones)))
        vol_region[k] = k
        names[k] = name
    job = GmshJob(
        V,
        [(_label(key, bones), surfaces[key]) for key in keys],
        volumes,
        preset.max_size,
        what=what,
    )
    log.info(
        "gmsh: %d surface triangles, %d volumes, max size %.1f mm",
        sum(len(f) for f in surfaces.values()),
        len(volumes),
        preset.max_size,
    )
    nodes, elem, vtag = mesh_in_child(job)
    lut = np.zeros(max(vol_region) + 1, np.int64)
    lut[list(vol_region)] = list(vol_region.values())
    region = lut[vtag]
    if len(elem) == 0:
        raise InputError("Gmsh produced no tetrahedra: check that the surfaces are closed")
    elem = _orient(nodes, elem)
    nodes, moved = relocate_slivers(nodes, elem, region)
    if moved:
        log.info("sliver repair: %d interior node move(s)", moved)
    nodes, pushed, max_move = push_slivers(nodes, elem, frozen=_insole_outside(elem, region))
    if pushed:
        log.info("sliver repair: %d surface node move(s), largest %.3f mm", pushed, max_move)
    if cartilage_gap_mm > 0:
        region, names = mark_cartilage(nodes, elem, region, names, bones, cartilage_gap_mm)
    repair = {
        "interior_moves": int(moved),
        "surface_moves": int(pushed),
        "surface_max_move_mm": round(max_move, 4),
    }
    meta = {"mesher": "gmsh", "preset": preset.__dict__, "repair": repair}
    return FootMesh(nodes, elem, region, names, meta)


def _insole_outside(elem: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Node ids on the outer boundary of the insole (its planar bottom and sides stay put)."""

    def faces(t):
        return np.sort(
            np.concatenate([t[:, [0, 1, 2]], t[:, [0, 1, 3]], t[:, [0, 2, 3]], t[:, [1, 2, 3]]]),
            axis=1,
        )

    uf, cnt = np.unique(faces(elem), axis=0, return_counts=True)
    # an outer face of the insole is in both the outer boundary and the insole's faces
    both = np.concatenate([uf[cnt == 1], np.unique(faces(elem[region == 2]), axis=0)])
    u2, c2 = np.unique(both, axis=0, return_counts=True)
    return np.unique(u2[c2 == 2])


def _surface_sets(sole: SoleCut, closed: dict):
    """Global vertices and the face sets of every discrete surface.

    Returns ``(V (n, 3), {key: faces (k, 3) into V}, insole component list)``; keys are
    ``("skin", 0)``, ``("print", i)``, ``("insole", i)``, ``("closed", name)``.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    V, F = sole.skin_vertices, sole.skin_faces
    nt = len(sole.insole_vertices) // 2
    if nt == 0:  # no bonded insole (contact models): the whole skin, closed
        surfaces, parts, off = {("skin", 0): F}, [V], len(V)
        for name, m in closed.items():
            surfaces[("closed", name)] = np.asarray(m.faces, np.int64) + off
            parts.append(np.asarray(m.vertices, float))
            off += len(m.vertices)
        return np.vstack(parts), surfaces, []
    d, idx = cKDTree(V).query(sole.insole_vertices[:nt])
    if d.max() > 1e-6:
        raise InputError("insole footprint does not match the clipped skin (internal error)")
    imap = np.concatenate([idx, len(V) + np.arange(nt)])
    IF = imap[sole.insole_faces]
    top = np.all(sole.insole_faces < nt, axis=1)
    # connected components of the insole (vertex graph)
    e = np.concatenate([IF[:, [0, 1]], IF[:, [1, 2]]])
    n_all = len(V) + nt
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_all, n_all))
    _, comp = connected_components(g, directed=False)
    fcomp = comp[IF[:, 0]]
    ids = np.unique(fcomp)
    # the footprint faces of the skin are exactly the insole's top faces (same vertex ids)
    skin_key = _face_keys(F)
    top_comp = dict(zip(_face_keys(IF[top]), fcomp[top], strict=True))
    in_comp = np.array([top_comp.get(k, -1) for k in skin_key])
    surfaces = {("skin", 0): F[in_comp < 0]}
    insoles = []
    for i, c in enumerate(ids):
        sel = fcomp == c
        surfaces[("print", i)] = F[in_comp == c]
        surfaces[("insole", i)] = IF[sel & ~top]
        insoles.append(int(c))
    parts, off = [V, sole.insole_vertices[nt:]], n_all
    for name, m in closed.items():
        surfaces[("closed", name)] = np.asarray(m.faces, np.int64) + off
        parts.append(np.asarray(m.vertices, float))
        off += len(m.vertices)
    return np.vstack(parts), surfaces, insoles


def _face_keys(f: np.ndarray) -> list[tuple[int, int, int]]:
    """Orientation-free keys of triangles (k, 3)."""
    return [tuple(t) for t in np.sort(f, axis=1).tolist()]


def _label(key: tuple, bones: dict) -> str:
    """Readable name of a discrete surface key (for Gmsh's messages)."""
    kind, ident = key
    if kind == "skin":
        return "the skin around the footprint"
    if kind == "print":
        return f"footprint patch {ident} (skin on the insole)"
    if kind == "insole":
        return f"insole block {ident} (sides and bottom)"
    return f"bone {ident!r}" if ident in bones else f"capsule {ident!r}"


def _orient(nodes: np.ndarray, elem: np.ndarray) -> np.ndarray:
    """Reorder tets (m, 4) to positive signed volume."""
    p = nodes[elem]
    vol = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    out = elem.copy()
    neg = vol < 0
    out[neg, 1], out[neg, 2] = elem[neg, 2], elem[neg, 1]
    return out


def mark_cartilage(nodes, elem, region, names, bones, gap_mm):
    """Relabel soft-tissue tets lying in a joint gap (within ``gap_mm`` of two bones).

    A joint-space filler standing in for articular cartilage and capsules when no capsule
    surfaces are given: an element whose centroid is closer than ``gap_mm`` to two different
    bones (distance to densely sampled bone surface points) becomes ``cartilage``.
    """
    import trimesh
    from scipy.spatial import cKDTree

    soft = np.flatnonzero(region == 1)
    c = nodes[elem[soft]].mean(axis=1)
    pts, owner = [], []
    for k, m in enumerate(bones.values()):
        # seeded: the same bones give the same cartilage (an unseeded sample changed the
        # cartilage count run to run: 10,641 vs 10,629 tets on the VHF foot)
        count = max(2000, int(m.area / 1.0))
        s = np.asarray(trimesh.sample.sample_surface(m, count, seed=CARTILAGE_SAMPLE_SEED + k)[0])
        pts.append(s)
        owner.append(np.full(len(s), k))
    tree = cKDTree(np.vstack(pts))
    owner = np.concatenate(owner)
    d, i = tree.query(c, k=24, distance_upper_bound=gap_mm)
    ok = np.isfinite(d)
    own = np.where(ok, owner[np.minimum(i, len(owner) - 1)], -1)
    first = own[:, 0]
    other = (own >= 0) & (own != first[:, None]) & (first[:, None] >= 0)
    joint = other.any(axis=1)
    region = region.copy()
    cid = 3
    region[soft[joint]] = cid
    names = {**names, cid: CARTILAGE}
    log.info("cartilage: %d soft-tissue tets in joint gaps < %.1f mm", int(joint.sum()), gap_mm)
    return region, names


def write_mesh(path, mesh: FootMesh) -> None:
    """Write the mesh (meshio ``tetra``): ``.vtu`` with cell data ``region``; ``.msh`` (Gmsh 2.2)
    with ``gmsh:physical`` ids and region names as field data (what the FE engine reads);
    a ``<stem>.regions.json`` sidecar names the regions for both."""
    import json

    import meshio

    from biofoot.io.atomic import atomic_path, write_text

    path = Path(path)
    reg = mesh.region.astype(np.int32)
    if path.suffix == ".msh":
        cell_data = {"gmsh:physical": [reg], "gmsh:geometrical": [reg]}
    else:
        cell_data = {"region": [reg]}
    m = meshio.Mesh(
        mesh.nodes,
        [("tetra", mesh.elements)],
        cell_data=cell_data,
        field_data={name: np.array([k, 3]) for k, name in mesh.region_names.items()},
    )
    with atomic_path(path) as tmp:
        if path.suffix == ".msh":
            m.write(tmp, file_format="gmsh22", binary=True)
        else:
            m.write(tmp)
    names = {str(k): v for k, v in mesh.region_names.items()}
    write_text(path.with_suffix(".regions.json"), json.dumps(names, indent=1) + "\n")


def read_mesh(path) -> FootMesh:
    """Read a mesh written by :func:`write_mesh` (region names from the sidecar)."""
    import json

    from biofoot.io.meshfile import read_meshio

    path = Path(path)
    m = read_meshio(path)
    key = "gmsh:physical" if path.suffix == ".msh" else "region"
    if key not in m.cell_data or len(m.cell_data[key]) != len(m.cells):
        raise InputError(f"{path}: no {key!r} cell data for every cell block")
    tets, region = [], []
    for c, d in zip(m.cells, m.cell_data[key], strict=True):
        if c.type == "tetra":
            tets.append(c.data)
            region.append(d)
    if not tets:
        raise InputError(f"{path}: no 'tetra' cells")
    side = path.with_suffix(".regions.json")
    if side.is_file():
        names = {int(k): v for k, v in json.loads(side.read_text()).items()}
    else:
        names = {int(v[0]): k for k, v in m.field_data.items()}
    return FootMesh(
        np.asarray(m.points, float), np.vstack(tets), np.concatenate(region).astype(np.int64), names
    )

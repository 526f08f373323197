"""Named node and facet sets: from the mesh file or selected by geometry.

A facet is a 6-node triangle (a TET10 face) ordered so that its normal points out of the
element it bounds: corners a, b, c, then the mid-edge nodes of ab, bc, ca (scikit-fem
``ElementTriP2`` order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.config import Table
from biofoot.errors import ConfigError, InputError
from biofoot.fem.mesh import TetMesh

#: the four faces of a TET10, outward for a positively oriented element
LOCAL_FACES = np.array(
    [[0, 2, 1, 6, 5, 4], [0, 1, 3, 4, 8, 7], [1, 2, 3, 5, 9, 8], [0, 3, 2, 7, 9, 6]]
)
#: default plane tolerance, mm
PLANE_TOL = 1e-3

KINDS = (
    "plane",
    "box",
    "sphere",
    "boundary",
    "interface",
    "file",
    "nodes",
    "nearest",
    "intersection",
    "union",
    "difference",
    "surface",
)
#: what a geometric kind (plane, box, sphere, surface) selects
ENTITIES = ("facets", "nodes", "edges")
#: default distance (mm) for ``kind = "surface"``: points this close to the surface file
SURFACE_TOL = 1e-2


@dataclass(frozen=True)
class FaceTable:
    """All element faces: ``faces`` (4m, 6) node ids, ``owner`` (4m,), ``twin`` (4m,) (-1: none)."""

    faces: np.ndarray
    owner: np.ndarray
    twin: np.ndarray


@dataclass(frozen=True)
class Selection:
    """A named set: ``nodes`` (k,) sorted ids; ``facets`` (f, 6) or None for a node set."""

    name: str
    nodes: np.ndarray
    facets: np.ndarray | None = None

    @property
    def is_facets(self) -> bool:
        return self.facets is not None


def face_table(mesh: TetMesh) -> FaceTable:
    """Faces of every element with the neighbouring element across each face."""
    m = mesh.n_elements
    faces = mesh.elements[:, LOCAL_FACES].reshape(-1, 6)
    owner = np.repeat(np.arange(m), 4)
    key = np.sort(faces[:, :3], axis=1)
    order = np.lexsort(key.T[::-1])
    k = key[order]
    same = np.all(k[1:] == k[:-1], axis=1)
    twin = np.full(len(faces), -1, dtype=np.int64)
    i = np.flatnonzero(same)
    twin[order[i]] = owner[order[i + 1]]
    twin[order[i + 1]] = owner[order[i]]
    return FaceTable(faces, owner, twin)


def region_boundary(mesh: TetMesh, ft: FaceTable, region: int | None) -> np.ndarray:
    """Indices into ``ft`` of the boundary faces of a region (None: outer boundary)."""
    if region is None:
        return np.flatnonzero(ft.twin < 0)
    mine = mesh.region[ft.owner] == region
    other = np.where(ft.twin >= 0, mesh.region[np.maximum(ft.twin, 0)], -(2**62))
    return np.flatnonzero(mine & ((ft.twin < 0) | (other != region)))


def selection_from_facets(name: str, facets: np.ndarray) -> Selection:
    facets = np.asarray(facets, dtype=np.int64).reshape(-1, 6)
    return Selection(name, np.unique(facets), facets)


def select(
    name: str,
    spec: Table,
    mesh: TetMesh,
    ft: FaceTable,
    defined: dict[str, Selection],
) -> Selection:
    """Select one named set from its case-file table (see docs/fe_case.md)."""
    kind = spec.string("kind", choices=KINDS)
    where = f"{spec.where}: "
    p = mesh.nodes
    entity = "facets"
    if kind in ("plane", "box", "sphere", "surface"):
        entity = spec.string("entity", "facets", choices=ENTITIES)
    if entity != "facets":
        reg = spec.string("region", None)
        own = np.ones(mesh.n_elements, bool)
        if reg is not None:
            own = mesh.region == mesh.region_id(reg, where)
        if entity == "nodes":
            ids = np.unique(mesh.elements[own])
            sel = Selection(name, ids[_inside(kind, spec, p[ids][:, None, :])[:, 0]])
        else:  # edges: corner, mid-edge node, corner all inside
            e = np.unique(_edges(mesh.elements[own]), axis=0)
            keep = np.all(_inside(kind, spec, p[e]), axis=1)
            sel = Selection(name, np.unique(e[keep]))
    elif kind in ("plane", "box", "sphere", "boundary", "surface"):
        reg = spec.string("region", None)
        rid = None if reg is None else mesh.region_id(reg, where)
        cand = region_boundary(mesh, ft, rid)
        if kind == "boundary":
            keep = np.ones(len(cand), bool)
        else:
            test = spec.string("test", "all", choices=("all", "centroid"))
            corners = p[ft.faces[cand, :3]]  # (f, 3, 3)
            pts = corners.mean(axis=1, keepdims=True) if test == "centroid" else corners
            keep = np.all(_inside(kind, spec, pts), axis=1)
        keep &= _facing(spec, p, ft.faces[cand])
        sel = selection_from_facets(name, ft.faces[cand[keep]])
    elif kind == "interface":
        regs = spec.raw("regions")
        if not (
            isinstance(regs, list) and len(regs) == 2 and all(isinstance(r, str) for r in regs)
        ):
            raise ConfigError(f"{where}'regions' must be a list of two region names, got {regs!r}")
        a, b = (mesh.region_id(r, where) for r in regs)
        idx = np.flatnonzero(
            (mesh.region[ft.owner] == a)
            & (ft.twin >= 0)
            & (mesh.region[np.maximum(ft.twin, 0)] == b)
        )
        sel = selection_from_facets(name, ft.faces[idx])
    elif kind == "file":
        fname = spec.string("name")
        if fname not in mesh.file_sets:
            known = ", ".join(sorted(mesh.file_sets)) or "none"
            raise InputError(f"{where}the mesh file has no set {fname!r}; it has: {known}")
        arr = mesh.file_sets[fname]
        sel = _file_selection(name, arr, ft) if arr.ndim == 2 else Selection(name, np.unique(arr))
    elif kind == "nodes":
        ids = spec.raw("ids")
        ok = isinstance(ids, list) and all(
            isinstance(i, int) and not isinstance(i, bool) for i in ids
        )
        if not ok:
            raise ConfigError(f"{where}'ids' must be a list of node indices, got {ids!r}")
        ids = np.asarray(ids, dtype=np.int64)
        if len(ids) and (ids.min() < 0 or ids.max() >= mesh.n_nodes):
            raise InputError(
                f"{where}node ids must be in [0, {mesh.n_nodes - 1}], got {ids.tolist()[:10]}"
            )
        sel = Selection(name, np.unique(ids))
    elif kind == "nearest":
        at = np.asarray(spec.vector("at", 3))
        sel = Selection(name, np.array([int(np.argmin(np.linalg.norm(p - at, axis=1)))]))
    else:  # intersection / union / difference
        names = spec.raw("sets")
        if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
            raise ConfigError(f"{where}'sets' must be a list of set names, got {names!r}")
        parts = [_lookup(n, defined, where) for n in names]
        sel = _combine(name, parts, kind)
    spec.done()
    if len(sel.nodes) == 0:
        raise InputError(f"{where}set {name!r} ({kind}) selects nothing (empty selection)")
    return sel


def _lookup(name: str, defined: dict[str, Selection], where: str) -> Selection:
    if name not in defined:
        known = ", ".join(sorted(defined)) or "none"
        raise InputError(f"{where}unknown set {name!r} (define it before use); known: {known}")
    return defined[name]


def _combine(name: str, parts: list[Selection], kind: str) -> Selection:
    """Union, intersection or difference (first minus all the others) of sets.

    All facet sets: the result is a facet set (facets compared by their corner nodes). Any node
    set among them: the node sets of all of them are combined.
    """
    if all(s.is_facets for s in parts):
        keys = [np.sort(s.facets[:, :3], axis=1) for s in parts]
        allf = np.vstack([s.facets for s in parts])
        allk = np.vstack(keys)
        _, first, inv, counts = np.unique(
            allk, axis=0, return_index=True, return_inverse=True, return_counts=True
        )
        # a facet appears once per set it is in (facets are unique within a set)
        if kind == "union":
            keep = first
        elif kind == "intersection":
            keep = first[counts == len(parts)]
        else:
            n0 = len(keys[0])
            in_rest = np.zeros(len(first), bool)
            in_rest[inv.ravel()[n0:]] = True
            keep = first[(first < n0) & ~in_rest]
        return selection_from_facets(name, allf[np.sort(keep)])
    op = {"union": np.union1d, "intersection": np.intersect1d, "difference": np.setdiff1d}[kind]
    nodes = parts[0].nodes
    for s in parts[1:]:
        nodes = op(nodes, s.nodes)
    return Selection(name, nodes)


def _edges(elements: np.ndarray) -> np.ndarray:
    """Element edges (6m, 3) as (corner, mid-edge node, corner), corners sorted."""
    from biofoot.fem.mesh import TET10_EDGES

    ends = np.sort(elements[:, TET10_EDGES], axis=2)  # (m, 6, 2)
    mid = elements[:, 4:10]
    return np.stack([ends[:, :, 0], mid, ends[:, :, 1]], axis=2).reshape(-1, 3)


def _facing(spec: Table, p: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Mask (f,) of facets (f, 6) whose normal is within ``facing_angle`` of ``facing``."""
    direction = spec.vector("facing", 3, None)
    angle = spec.number("facing_angle", 30.0, check=lambda v: 0 <= v <= 180, expect="in 0..180 deg")
    if direction is None:
        return np.ones(len(facets), bool)
    d = np.asarray(direction, float)
    if np.linalg.norm(d) == 0:
        raise ConfigError(f"{spec.where}: 'facing' must not be zero")
    c = p[facets[:, :3]]
    n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    cos = n @ d / np.maximum(np.linalg.norm(n, axis=1) * np.linalg.norm(d), 1e-300)
    return cos >= np.cos(np.radians(angle))


def _surface_distance(spec: Table, pts: np.ndarray) -> np.ndarray:
    """Unsigned distance (...,) mm of points (..., 3) to the surface file of ``spec``."""
    import trimesh

    from biofoot.geometry.deviation import signed_distance

    path = spec.path("file", must_exist=True)
    try:
        surf = trimesh.load_mesh(path, process=True)
    except Exception as exc:  # trimesh raises many kinds on a bad file
        raise InputError(f"{spec.where}: cannot read surface {path}: {exc}") from exc
    if not isinstance(surf, trimesh.Trimesh) or len(surf.faces) == 0:
        raise InputError(f"{spec.where}: {path} holds no triangle surface")
    scale = spec.number("scale", 1.0, check=lambda v: v > 0, expect="> 0")
    flat = pts.reshape(-1, 3)
    d = signed_distance(np.asarray(surf.vertices) * scale, np.asarray(surf.faces), flat)
    return np.abs(d).reshape(pts.shape[:-1])


def _inside(kind: str, spec: Table, pts: np.ndarray) -> np.ndarray:
    """Boolean (f, k) of points (f, k, 3) inside the plane slab / box / sphere of ``spec``, or
    within ``distance`` of its surface file."""
    if kind == "surface":
        tol = spec.number("distance", SURFACE_TOL, check=lambda v: v > 0, expect="> 0 mm")
        return _surface_distance(spec, pts) <= tol
    if kind == "plane":
        point = np.asarray(spec.vector("point", 3))
        normal = np.asarray(spec.vector("normal", 3))
        tol = spec.number("tol", PLANE_TOL, check=lambda v: v > 0, expect="> 0 mm")
        if np.linalg.norm(normal) == 0:
            raise ConfigError(f"{spec.where}: 'normal' must not be zero")
        normal = normal / np.linalg.norm(normal)
        return np.abs((pts - point) @ normal) <= tol
    if kind == "box":
        lo, hi = np.asarray(spec.vector("min", 3)), np.asarray(spec.vector("max", 3))
        if np.any(hi < lo):
            raise ConfigError(f"{spec.where}: 'max' must be >= 'min', got {lo} and {hi}")
        return np.all((pts >= lo) & (pts <= hi), axis=-1)
    center = np.asarray(spec.vector("center", 3))
    radius = spec.number("radius", check=lambda v: v > 0, expect="> 0 mm")
    return np.linalg.norm(pts - center, axis=-1) <= radius


def _file_selection(name: str, tri: np.ndarray, ft: FaceTable) -> Selection:
    """Facets of the mesh whose corner triples match triangles stored in the file."""
    want = {tuple(t) for t in np.sort(tri[:, :3], axis=1).tolist()}
    key = np.sort(ft.faces[:, :3], axis=1)
    hit = np.array([tuple(k) in want for k in key.tolist()], bool)
    # keep one face per triple: prefer boundary faces, else the first owner
    idx = np.flatnonzero(hit & (ft.twin < 0))
    if len(idx) == 0:
        idx = np.flatnonzero(hit)
    return selection_from_facets(name, ft.faces[idx])


# ---- facet integration ----------------------------------------------------------------------


def facet_quadrature(nodes: np.ndarray, facets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quadratic-triangle basis and scaled normals at quadrature points.

    Returns
    -------
    N : (nq, 6) float
        ``ElementTriP2`` basis values at the degree-4 quadrature points.
    nA : (f, nq, 3) float
        Outward normal times the area weight (mm^2) of each quadrature point.
    """
    from skfem import ElementTriP2
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTri

    X, w = get_quadrature(RefTri, 4)
    e = ElementTriP2()
    vals, grads = zip(*(e.lbasis(X, i) for i in range(6)), strict=True)
    N = np.stack(vals, axis=1)  # (nq, 6)
    dN = np.stack(grads, axis=0).transpose(2, 0, 1)  # (nq, 6, 2)
    x = nodes[facets]  # (f, 6, 3)
    t = np.einsum("fai,qak->fqki", x, dN)  # tangents (f, nq, 2, 3)
    nA = np.cross(t[:, :, 0], t[:, :, 1]) * w[None, :, None]
    return N, nA


def facet_area(nodes: np.ndarray, facets: np.ndarray) -> float:
    """Total area (mm^2) of facets (f, 6)."""
    _, nA = facet_quadrature(nodes, facets)
    return float(np.linalg.norm(nA, axis=-1).sum())


def node_weights(nodes: np.ndarray, sel: Selection) -> tuple[np.ndarray, np.ndarray]:
    """Weights (k,) summing to 1 on ``sel.nodes``: area-consistent for facets, equal for nodes.

    For a facet set, ``sum_i w_i u_i`` is the area average of a TET10 displacement field over
    the set and ``w_i F`` are the consistent nodal loads of the uniform traction ``F / A``.
    """
    if not sel.is_facets:
        return sel.nodes, np.full(len(sel.nodes), 1.0 / len(sel.nodes))
    N, nA = facet_quadrature(nodes, sel.facets)
    share = np.einsum("fq,qa->fa", np.linalg.norm(nA, axis=-1), N)  # (f, 6)
    w = np.bincount(np.searchsorted(sel.nodes, sel.facets.ravel()), share.ravel(), len(sel.nodes))
    return sel.nodes, w / w.sum()

"""TET10 meshes: reading any tetrahedral mesh with meshio, promoting TET4 to TET10.

Node order of a TET10 element is meshio's (= VTK's and scikit-fem's ``ElementTetP2``): the four
corners, then the mid-edge nodes of edges (0,1), (1,2), (0,2), (0,3), (1,3), (2,3).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: local corner pairs of the six TET10 mid-edge nodes 4..9 (meshio / VTK / skfem order)
TET10_EDGES = np.array([[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]])

#: cell-data names tried, in order, when the requested region array is absent
REGION_FALLBACKS = ("region", "gmsh:physical", "medit:ref", "CellEntityIds", "gmsh:geometrical")

#: a mid-edge node farther than this fraction of its edge length from the edge midpoint
#: means a wrong node order (curved TET10 edges stay far below it)
MIDNODE_TOL = 0.35


@dataclass(frozen=True)
class TetMesh:
    """A TET10 mesh with regions and the named sets stored in its file.

    Attributes
    ----------
    nodes : (n, 3) float
        Node coordinates, mm.
    elements : (m, 10) int
        TET10 connectivity (meshio node order).
    region : (m,) int
        Region id of each element.
    region_names : dict str -> int
        Region name to id (every id present has a name; unnamed ids are ``region_<id>``).
    file_sets : dict str -> (k, 3) int or (k,) int
        Sets stored in the mesh file: facets as corner-node triples, or node ids.
    """

    nodes: np.ndarray
    elements: np.ndarray
    region: np.ndarray
    region_names: dict[str, int] = field(default_factory=dict)
    file_sets: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def n_elements(self) -> int:
        return int(self.elements.shape[0])

    def region_id(self, name: str, where: str = "") -> int:
        """Id of a region by name; an unknown name is an InputError listing the known ones."""
        if name not in self.region_names:
            known = ", ".join(sorted(self.region_names))
            raise InputError(f"{where}unknown region {name!r}; the mesh has: {known}")
        return self.region_names[name]

    @classmethod
    def from_arrays(
        cls,
        nodes: np.ndarray,
        elements: np.ndarray,
        region: np.ndarray | None = None,
        region_names: dict[str, int] | None = None,
        file_sets: dict[str, np.ndarray] | None = None,
    ) -> TetMesh:
        """Build a TET10 mesh from arrays; ``elements`` (m, 4) are promoted to TET10."""
        nodes = np.ascontiguousarray(nodes, dtype=float)
        elements = np.asarray(elements)
        if nodes.ndim != 2 or nodes.shape[1] != 3:
            raise InputError(f"nodes must have shape (n, 3), got {nodes.shape}")
        if not np.all(np.isfinite(nodes)):
            bad = np.flatnonzero(~np.all(np.isfinite(nodes), axis=1))[:10]
            raise InputError(f"node coordinates must be finite; bad node ids {bad.tolist()}")
        if elements.ndim != 2 or elements.shape[1] not in (4, 10):
            raise InputError(f"elements must have shape (m, 4) or (m, 10), got {elements.shape}")
        if elements.shape[0] == 0:
            raise InputError("the mesh has no tetrahedra")
        if elements.min() < 0 or elements.max() >= len(nodes):
            raise InputError(
                f"element node ids must be in [0, {len(nodes) - 1}], "
                f"got [{elements.min()}, {elements.max()}]"
            )
        if elements.shape[1] == 4:
            nodes, elements = promote_tet4(nodes, elements)
        region = np.zeros(len(elements), int) if region is None else np.asarray(region, int)
        if region.shape != (len(elements),):
            raise InputError(f"region must have shape ({len(elements)},), got {region.shape}")
        names = dict(region_names or {})
        for rid in np.unique(region):
            if int(rid) not in names.values():
                names[f"region_{int(rid)}"] = int(rid)
        names = {k: v for k, v in names.items() if v in set(np.unique(region).tolist())}
        _check_midnodes(nodes, elements)
        return cls(nodes, elements.astype(np.int64), region, names, dict(file_sets or {}))


def promote_tet4(nodes: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Add one mid-edge node per unique edge; returns (nodes (n', 3), elements (m, 10))."""
    tets = np.asarray(tets, dtype=np.int64)
    edges = tets[:, TET10_EDGES].reshape(-1, 2)
    edges.sort(axis=1)
    key = edges[:, 0] * len(nodes) + edges[:, 1]
    uniq, inv = np.unique(key, return_inverse=True)
    a, b = uniq // len(nodes), uniq % len(nodes)
    mid = 0.5 * (nodes[a] + nodes[b])
    elements = np.hstack([tets, len(nodes) + inv.reshape(-1, 6)])
    return np.vstack([nodes, mid]), elements


def _check_midnodes(nodes: np.ndarray, elements: np.ndarray) -> None:
    ends = nodes[elements[:, TET10_EDGES]]  # (m, 6, 2, 3)
    mid = 0.5 * (ends[:, :, 0] + ends[:, :, 1])
    length = np.linalg.norm(ends[:, :, 1] - ends[:, :, 0], axis=-1)
    off = np.linalg.norm(nodes[elements[:, 4:]] - mid, axis=-1)
    bad = np.flatnonzero(np.any(off > MIDNODE_TOL * np.maximum(length, 1e-300), axis=1))
    if len(bad):
        raise InputError(
            f"{len(bad)} TET10 element(s) have mid-edge nodes far from their edge midpoints "
            f"(wrong node order?); element ids {bad[:10].tolist()}"
        )


def load_mesh(
    path: str | os.PathLike[str], region_data: str = "region", scale: float = 1.0
) -> TetMesh:
    """Read a tetrahedral mesh with meshio as a TET10 :class:`TetMesh`.

    Parameters
    ----------
    path : path
        Any meshio format (VTU, MSH, INP, MEDIT ...).
    region_data : str
        Integer cell data holding region ids; if absent the usual names are tried
        (:data:`REGION_FALLBACKS`), else all elements are region 0.
    scale : float
        Factor applied to coordinates to obtain mm.
    """
    from biofoot.io.meshfile import read_meshio

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: mesh file not found")
    m = read_meshio(path)
    kinds = {b.type for b in m.cells}
    if "tetra" in kinds and "tetra10" in kinds:
        raise InputError(f"{path}: mixes tetra and tetra10 cells; use one kind")
    kind = "tetra10" if "tetra10" in kinds else "tetra"
    blocks = [i for i, b in enumerate(m.cells) if b.type == kind]
    if not blocks:
        raise InputError(f"{path}: no tetra or tetra10 cells (found {sorted(kinds)})")
    key = next(
        (k for k in (region_data, *REGION_FALLBACKS) if k in m.cell_data),
        None,
    )
    if key is None and region_data != "region":
        raise InputError(f"{path}: no cell data {region_data!r}; found {sorted(m.cell_data)}")
    elements = np.vstack([m.cells[i].data for i in blocks])
    if key is None:
        region = np.zeros(len(elements), int)
    else:
        region = np.concatenate([np.asarray(m.cell_data[key][i]).ravel() for i in blocks])
        if not np.all(np.isfinite(region)) or np.any(region != np.round(region)):
            raise InputError(f"{path}: cell data {key!r} must hold integer region ids")
        region = region.astype(int)
    names = {
        str(n): int(v[0])
        for n, v in m.field_data.items()
        if np.size(v) >= 1 and (np.size(v) < 2 or int(np.ravel(v)[1]) == 3)
    }
    file_sets = _file_sets(m, key)
    nodes = np.asarray(m.points, float)[:, :3] * float(scale)
    mesh = TetMesh.from_arrays(nodes, elements, region, names, file_sets)
    log.info(
        "mesh %s: %d %s -> %d TET10 elements, %d nodes, regions %s",
        path.name,
        len(elements),
        kind,
        mesh.n_elements,
        mesh.n_nodes,
        sorted(mesh.region_names),
    )
    return mesh


def _file_sets(m, key: str | None) -> dict[str, np.ndarray]:
    """Facet sets (tagged triangle cells named in field_data) and node sets (point data)."""
    sets: dict[str, np.ndarray] = {}
    surf_names = {
        int(np.ravel(v)[0]): str(n)
        for n, v in m.field_data.items()
        if np.size(v) >= 2 and int(np.ravel(v)[1]) == 2
    }
    for i, b in enumerate(m.cells):
        if b.type not in ("triangle", "triangle6") or key is None:
            continue
        tags = np.asarray(m.cell_data[key][i]).ravel().astype(int)
        for tag in np.unique(tags):
            name = surf_names.get(int(tag))
            if name is not None:
                tri = b.data[tags == tag, :3]
                sets[name] = np.vstack([sets[name], tri]) if name in sets else tri
    for name, arr in m.point_data.items():
        arr = np.asarray(arr)
        if arr.ndim == 1 and arr.dtype.kind in "biu":
            sets[str(name)] = np.flatnonzero(arr)
    return sets


def orient_tet4(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Copy of linear tets (m, 4) with nodes 1 and 2 swapped where the volume is negative."""
    tets = np.array(tets, dtype=np.int64)
    p = np.asarray(nodes, float)
    d = p[tets[:, 1:]] - p[tets[:, :1]]
    neg = np.einsum("ij,ij->i", np.cross(d[:, 0], d[:, 1]), d[:, 2]) < 0
    tets[neg, 1], tets[neg, 2] = tets[neg, 2].copy(), tets[neg, 1].copy()
    return tets


def box_mesh(
    lengths: tuple[float, float, float],
    divisions: tuple[int, int, int],
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Structured tetrahedral box (scikit-fem ``init_tensor``), positively oriented.

    Returns nodes (n, 3) mm and linear tets (m, 4); promote with :meth:`TetMesh.from_arrays`.
    """
    from skfem import MeshTet

    axes = [
        o + np.linspace(0.0, L, d + 1) for o, L, d in zip(origin, lengths, divisions, strict=True)
    ]
    m = MeshTet.init_tensor(*axes)
    nodes = m.p.T.copy()
    return nodes, orient_tet4(nodes, m.t.T)

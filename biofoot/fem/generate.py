"""Generated meshes for examples, tests and benchmarks (no binary files in the repository)."""

from __future__ import annotations

import numpy as np

from biofoot.config import Table
from biofoot.errors import ConfigError
from biofoot.fem.mesh import TetMesh, box_mesh


def box_with_inclusion(
    lengths: tuple[float, float, float],
    divisions: tuple[int, int, int],
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    center: tuple[float, float, float] | None = None,
    radius: float = 0.0,
    whole_cells: bool = False,
) -> TetMesh:
    """A structured TET10 box (6 tets per cell) with a spherical inclusion.

    Elements whose centroid lies within ``radius`` of ``center`` form region ``inclusion``
    (id 2), the rest ``matrix`` (id 1). With ``whole_cells`` a grid cell's six tets go
    together (by the cell centre): the inclusion is then a face-connected staircase, as a
    conforming mesher would give, whereas tagging single tets leaves some inclusion tets
    hanging on the rest by one edge or vertex (mechanisms at the stiff scale that slow
    iterative solvers; see docs/fe_case.md). Lengths and radius in mm.
    """
    nodes, tets = box_mesh(lengths, divisions, origin)
    region = np.ones(len(tets), int)
    names = {"matrix": 1}
    if center is not None and radius > 0:
        cen = nodes[tets].mean(axis=1)
        if whole_cells:
            h = np.asarray(lengths, float) / np.asarray(divisions, float)
            o = np.asarray(origin, float)
            cen = o + (np.floor((cen - o) / h) + 0.5) * h
        inside = np.linalg.norm(cen - np.asarray(center), axis=1) <= radius
        if inside.any():
            region[inside] = 2
            names["inclusion"] = 2
    return TetMesh.from_arrays(nodes, tets, region, names)


def box_for_elements(n_elements: int, aspect=(1.0, 1.0, 1.0)) -> tuple[int, int, int]:
    """Divisions of a box with about ``n_elements`` TET10 (6 per cell)."""
    a = np.asarray(aspect, float)
    s = (n_elements / 6 / np.prod(a)) ** (1 / 3)
    return tuple(max(1, round(float(v))) for v in s * a)


#: Peak bytes per TET10 element of a box case through the solve (measured 12 KB per element on
#: a 24^3 box: 82,944 TET10, 352,950 DOFs, 1.26 GB peak RSS; rounded up).
BYTES_PER_TET10 = 16 * 1024
#: TET10 elements per box cell.
TETS_PER_CELL = 6


def mesh_from_table(t: Table) -> TetMesh:
    """``[mesh.box]`` of a case file: lengths, divisions, origin, optional inclusion sphere."""
    lengths = t.vector("lengths", 3)
    div = t.raw("divisions")
    if not (
        isinstance(div, list) and len(div) == 3 and all(isinstance(d, int) and d > 0 for d in div)
    ):
        raise ConfigError(f"{t.where}: 'divisions' must be 3 positive integers, got {div!r}")
    origin = t.vector("origin", 3, (0.0, 0.0, 0.0))
    center = t.vector("inclusion_center", 3, None)
    radius = t.number("inclusion_radius", 0.0, check=lambda v: v >= 0, expect=">= 0 mm")
    t.done()
    if min(lengths) <= 0:
        raise ConfigError(f"{t.where}: 'lengths' must be > 0 mm, got {lengths}")
    from biofoot.guards import check_memory

    n_el = TETS_PER_CELL * float(np.prod(np.asarray(div, float)))
    check_memory(
        n_el * BYTES_PER_TET10,
        f"{t.where}: divisions {div} ({n_el:.3g} TET10 elements)",
        "use fewer divisions",
    )
    return box_with_inclusion(lengths, tuple(div), origin, center, radius)


def sphere_shell_octant(a: float, b: float, n_angle: int, n_radial: int) -> TetMesh:
    """Curved TET10 mesh of the octant x, y, z >= 0 of a thick spherical shell a <= r <= b.

    Three gnomonic cube-sphere patches (where x, y or z is the largest coordinate), each a
    structured box in (s, t, rho); every TET10 node (mid-edge nodes included) is mapped exactly,
    so the curved surfaces are represented isoparametrically.
    """
    from biofoot.fem.mesh import orient_tet4, promote_tet4

    p, tets = box_mesh((1.0, 1.0, 1.0), (n_angle, n_angle, n_radial))
    p10, el10 = promote_tet4(p, tets)
    all_nodes, all_el, off = [], [], 0
    for axis in range(3):
        s, t, rho = p10.T
        d = np.zeros((len(p10), 3))
        d[:, axis] = 1.0
        d[:, (axis + 1) % 3] = s
        d[:, (axis + 2) % 3] = t
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        x = d * (a + (b - a) * rho)[:, None]
        all_nodes.append(x)
        all_el.append(el10 + off)
        off += len(x)
    nodes = np.vstack(all_nodes)
    el = np.vstack(all_el)
    key = np.round(nodes / (b * 1e-9)).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    nodes, el = nodes[first], inv.ravel()[el]
    fixed = orient_tet4(nodes, el[:, :4])
    flip = fixed[:, 1] != el[:, 1]
    # swapping corners 1 and 2 swaps mid-edge nodes (0,1)<->(0,2) and (1,3)<->(2,3)
    el = el.copy()
    el[flip] = el[flip][:, [0, 2, 1, 3, 6, 5, 4, 7, 9, 8]]
    return TetMesh.from_arrays(nodes, el, np.ones(len(el), int), {"shell": 1})

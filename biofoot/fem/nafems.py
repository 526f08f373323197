"""NAFEMS LE10 (thick plate under pressure): the standard benchmark as a biofoot model.

NAFEMS, "The Standard NAFEMS Benchmarks" (1990), test LE10: a quarter of an elliptic plate
with an elliptic hole, inner ellipse semi-axes 2000 x 1000 mm, outer 3250 x 2750 mm, 600 mm
thick (z in -300 .. 300), E = 210 GPa, nu = 0.3, a 1 MPa pressure on the upper face z = 300.
Supports: x = 0 face u_x = 0, y = 0 face u_y = 0, outer curved face u_x = u_y = 0, the outer
face's mid-line (z = 0) u_z = 0. Target: sigma_yy at D = (2000, 0, 300) mm is -5.38 MPa.
"""

from __future__ import annotations

import numpy as np

from biofoot.fem.mesh import TetMesh, orient_tet4
from biofoot.fem.model import Model, SolverOptions, add_facet_traction, dofs_of, merge_constraints
from biofoot.fem.sets import Selection, face_table, region_boundary, selection_from_facets

#: the published reference value (NAFEMS LE10), MPa
LE10_SIGMA_YY_D = -5.38
#: point D, mm
LE10_D = np.array([2000.0, 0.0, 300.0])
INNER = (2000.0, 1000.0)
OUTER = (3250.0, 2750.0)
HALF_T = 300.0
E_STEEL, NU_STEEL = 210e3, 0.3


def le10_mesh(size: float = 150.0, size_at_d: float = 50.0) -> TetMesh:
    """Linear tets of the LE10 quarter plate (Gmsh OCC), promoted to TET10 (straight edges).

    The plate is meshed as two layers (z < 0 and z > 0) so the mid-line E-E' is a mesh edge.
    ``size`` is the element size (mm), graded to ``size_at_d`` at point D.
    """
    import gmsh

    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.RandomSeed", 1.0)
        occ = gmsh.model.occ
        outer = occ.addDisk(0, 0, 0, *OUTER)
        inner = occ.addDisk(0, 0, 0, *INNER)
        ring, _ = occ.cut([(2, outer)], [(2, inner)])
        box = occ.addRectangle(0, 0, 0, OUTER[0] + 10, OUTER[1] + 10)
        quarter, _ = occ.intersect(ring, [(2, box)])
        up = occ.extrude(quarter, 0, 0, HALF_T)
        down = occ.extrude(quarter, 0, 0, -HALF_T)
        vols = [d for d in up + down if d[0] == 3]
        occ.fragment(vols[:1], vols[1:])
        occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        f = gmsh.model.mesh.field
        d = f.add("Distance")
        pid = [t for _, t in gmsh.model.getEntities(0)]
        xyz = np.array([gmsh.model.getValue(0, t, []) for t in pid])
        f.setNumbers(d, "PointsList", [pid[int(np.argmin(np.linalg.norm(xyz - LE10_D, axis=1)))]])
        th = f.add("Threshold")
        f.setNumber(th, "InField", d)
        f.setNumber(th, "SizeMin", size_at_d)
        f.setNumber(th, "SizeMax", size)
        f.setNumber(th, "DistMin", 2 * size_at_d)
        f.setNumber(th, "DistMax", 1500.0)
        f.setAsBackgroundMesh(th)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.model.mesh.generate(3)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        nodes = np.asarray(coords).reshape(-1, 3)
        _, _, conn = gmsh.model.mesh.getElements(3)
        tets = np.asarray(conn[0], np.int64).reshape(-1, 4)
    finally:
        gmsh.finalize()
    index = np.zeros(int(np.max(tags)) + 1, np.int64)
    index[np.asarray(tags, np.int64)] = np.arange(len(tags))
    tets = index[tets]
    used = np.unique(tets)
    remap = np.zeros(len(nodes), np.int64)
    remap[used] = np.arange(len(used))
    nodes = nodes[used]
    return TetMesh.from_arrays(nodes, orient_tet4(nodes, remap[tets]), None, {"plate": 0})


def le10_model(mesh: TetMesh, solver: str = "auto") -> Model:
    """The LE10 load case on ``mesh`` (from :func:`le10_mesh`)."""
    ft = face_table(mesh)
    bnd = ft.faces[region_boundary(mesh, ft, None)]
    p = mesh.nodes
    c = p[bnd[:, :3]]  # (f, 3, 3) corners
    tol = 1e-6 * OUTER[0]
    on_outer = np.all(
        np.abs((c[..., 0] / OUTER[0]) ** 2 + (c[..., 1] / OUTER[1]) ** 2 - 1) < 1e-6, 1
    )
    sets = {
        "x0": selection_from_facets("x0", bnd[np.all(np.abs(c[..., 0]) < tol, axis=1)]),
        "y0": selection_from_facets("y0", bnd[np.all(np.abs(c[..., 1]) < tol, axis=1)]),
        "outer": selection_from_facets("outer", bnd[on_outer]),
        "top": selection_from_facets("top", bnd[np.all(np.abs(c[..., 2] - HALF_T) < tol, 1)]),
    }
    outer_nodes = sets["outer"].nodes
    sets["mid_line"] = Selection("mid_line", outer_nodes[np.abs(p[outer_nodes, 2]) < tol])
    parts = [
        ("x0", dofs_of(sets["x0"].nodes, [0]), None),
        ("y0", dofs_of(sets["y0"].nodes, [1]), None),
        ("outer", dofs_of(outer_nodes, [0, 1]), None),
        ("mid_line", dofs_of(sets["mid_line"].nodes, [2]), None),
    ]
    parts = [(n, d, np.zeros(len(d))) for n, d, _ in parts]
    fixed, vals = merge_constraints(parts)
    f = np.zeros(3 * mesh.n_nodes)
    add_facet_traction(f, mesh.nodes, sets["top"].facets, None, pressure=1.0)
    return Model(
        mesh,
        np.full(mesh.n_elements, E_STEEL),
        np.full(mesh.n_elements, NU_STEEL),
        sets,
        fixed_dofs=fixed,
        fixed_values=vals,
        bc_dofs={n: d for n, d, _ in parts},
        load=f,
        solver=SolverOptions(solver),
        name="nafems_le10",
        region_material={"plate": "steel"},
    )


def node_at_d(mesh: TetMesh) -> int:
    """Index of the mesh node at point D."""
    return int(np.argmin(np.linalg.norm(mesh.nodes - LE10_D, axis=1)))

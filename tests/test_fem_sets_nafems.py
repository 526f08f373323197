"""NAFEMS LE10 written in the case schema alone (geometric node, edge and surface sets, set
algebra), reactions counting each DOF once, and the TET10 Jacobian check at the nodes.

LE10 (NAFEMS, *The Standard NAFEMS Benchmarks*, 1990): a quarter of a thick elliptic plate
with an elliptic hole (inner ellipse semi-axes 2.0 x 1.0 m, outer 3.25 x 2.75 m, thickness
0.6 m; here mm), E = 210 GPa, nu = 0.3, 1 MPa pressure on the upper face. Supports: y = 0 face
u_y = 0, x = 0 face u_x = 0, the outer curved face u_x = u_y = 0, the outer face's mid-plane
line u_z = 0. Target: sigma_yy = -5.38 MPa at D = (2.0, 0, 0.3).
"""

from __future__ import annotations

import numpy as np
import pytest

from biofoot.errors import InputError
from biofoot.fem import build_model
from biofoot.fem.assembly import check_elements
from biofoot.fem.case import read_case
from biofoot.fem.mesh import TetMesh
from biofoot.fem.solve import solve

#: NAFEMS LE10 target, MPa, at D
LE10_SIGMA_YY_D = -5.38
INNER, OUTER, THICK = (2.0, 1.0), (3.25, 2.75), 0.6


def _le10_mesh(path, size=0.3, size_d=0.08):
    """Gmsh OCC mesh of the LE10 quarter plate in two layers (a node line at z = 0)."""
    import gmsh
    import meshio

    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        occ = gmsh.model.occ
        gmsh.model.add("le10")
        outer = occ.addDisk(0, 0, -THICK / 2, *OUTER)
        inner = occ.addDisk(0, 0, -THICK / 2, *INNER)
        quarter = occ.addRectangle(0, 0, -THICK / 2, 4.0, 4.0)
        ring, _ = occ.cut([(2, outer)], [(2, inner)])
        plate, _ = occ.intersect(ring, [(2, quarter)])
        lower = occ.extrude(plate, 0, 0, THICK / 2)
        top = next(d for d in lower if d[0] == 2)
        occ.extrude([top], 0, 0, THICK / 2)
        occ.removeAllDuplicates()
        occ.synchronize()
        gmsh.model.mesh.field.add("Ball", 1)
        for k, v in {"XCenter": 2.0, "YCenter": 0.0, "ZCenter": 0.3, "Radius": 0.35}.items():
            gmsh.model.mesh.field.setNumber(1, k, v)
        gmsh.model.mesh.field.setNumber(1, "VIn", size_d)
        gmsh.model.mesh.field.setNumber(1, "VOut", size)
        gmsh.model.mesh.field.setAsBackgroundMesh(1)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.model.mesh.generate(3)
        tags, xyz, _ = gmsh.model.mesh.getNodes()
        _, _, conn = gmsh.model.mesh.getElements(3)
    finally:
        gmsh.finalize()
    pos = np.zeros(int(tags.max()) + 1, np.int64)
    pos[tags.astype(np.int64)] = np.arange(len(tags))
    tets = pos[np.asarray(conn[0], np.int64).reshape(-1, 4)]
    region = {"region": [np.zeros(len(tets), np.int32)]}
    meshio.Mesh(xyz.reshape(-1, 3), [("tetra", tets)], cell_data=region).write(path)


def _ellipse_cylinder_stl(path, a, b, n=360):
    """Closed STL of the elliptic cylinder x^2/a^2 + y^2/b^2 = 1, z in -1..1 (its chords lie
    within 2e-4 mm of the ellipse at n = 360)."""
    import trimesh

    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([a * np.cos(t), b * np.sin(t)], axis=1)
    v = np.vstack(
        [np.c_[ring, -np.ones(n)], np.c_[ring, np.ones(n)], [[0, 0, -1.0]], [[0, 0, 1.0]]]
    )
    k = np.arange(n)
    k1 = (k + 1) % n
    faces = np.vstack(
        [
            np.c_[k, k1, n + k1],
            np.c_[k, n + k1, n + k],
            np.c_[np.full(n, 2 * n), k1, k],
            np.c_[np.full(n, 2 * n + 1), n + k, n + k1],
        ]
    )
    trimesh.Trimesh(v, faces, process=False).export(path)


CASE = """
[case]
name = "le10"
[mesh]
file = "le10.vtu"
[materials.inline.steel]
E = 210000.0
nu = 0.3
[regions]
"*" = "steel"
[sets.face_y0]
kind = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
[sets.face_x0]
kind = "plane"
point = [0.0, 0.0, 0.0]
normal = [1.0, 0.0, 0.0]
[sets.outer_face]                 # the curved face, selected by distance to a surface file
kind = "surface"
file = "outer.stl"
distance = 0.01
[sets.all_boundary]
kind = "boundary"
[sets.bottom]
kind = "plane"
point = [0.0, 0.0, -0.3]
normal = [0.0, 0.0, 1.0]
[sets.near_hole]                  # the inner curved face: within 2.05 mm of the centre
kind = "sphere"
center = [0.0, 0.0, 0.0]
radius = 2.1
[sets.top]                        # the upper face, by normal
kind = "box"
min = [-1.0, -1.0, 0.29]
max = [4.0, 4.0, 0.31]
facing = [0.0, 0.0, 1.0]
facing_angle = 5.0
[sets.outer_sides]                # the same face as the boundary minus the flat faces
kind = "difference"
sets = ["all_boundary", "face_y0", "face_x0", "top", "bottom", "near_hole"]
[sets.mid_plane_edges]            # edges (corner, mid-edge node, corner) lying in z = 0
kind = "plane"
entity = "edges"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
[sets.outer_nodes]
kind = "surface"
entity = "nodes"
file = "outer.stl"
distance = 0.01
[sets.outer_mid_line]
kind = "intersection"
sets = ["mid_plane_edges", "outer_nodes"]
[[bc]]
set = "face_y0"
fix = ["y"]
[[bc]]
set = "face_x0"
fix = ["x"]
[[bc]]
set = "outer_face"
fix = ["x", "y"]
[[bc]]
set = "outer_mid_line"
fix = ["z"]
[[load]]
kind = "pressure"
set = "top"
pressure = 1.0
[solver]
name = "amg"
tol = 1e-10
[output]
vtu = false
"""


@pytest.fixture(scope="module")
def le10(tmp_path_factory):
    d = tmp_path_factory.mktemp("le10")
    _le10_mesh(d / "le10.vtu")
    _ellipse_cylinder_stl(d / "outer.stl", *OUTER)
    (d / "le10.toml").write_text(CASE)
    model = build_model(read_case(d / "le10.toml"))
    return model, solve(model)


def test_le10_sigma_yy_at_D_from_the_case_schema_alone(le10):
    model, res = le10
    p = model.mesh.nodes
    d = int(np.argmin(np.linalg.norm(p - [2.0, 0.0, 0.3], axis=1)))
    assert np.linalg.norm(p[d] - [2.0, 0.0, 0.3]) < 1e-9
    # straight-edged TET10 (Gmsh TET4 promoted), 0.08 mm near D, 1490 tets: -5.47 MPa (+1.7 %)
    assert res.stress[d, 1] == pytest.approx(LE10_SIGMA_YY_D, rel=0.03)


def test_le10_sets_curved_face_by_surface_equals_set_difference(le10):
    model, _ = le10
    a, b = model.sets["outer_face"], model.sets["outer_sides"]
    ka = {tuple(r) for r in np.sort(a.facets[:, :3], axis=1).tolist()}
    kb = {tuple(r) for r in np.sort(b.facets[:, :3], axis=1).tolist()}
    assert len(ka) > 50 and ka == kb
    # the mid-line: nodes on the outer ellipse at z = 0, mid-edge nodes of its edges included,
    # none of the mid-edge nodes of edges crossing z = 0 on the face
    line = model.mesh.nodes[model.sets["outer_mid_line"].nodes]
    assert np.abs(line[:, 2]).max() < 1e-9
    r = (line[:, 0] / OUTER[0]) ** 2 + (line[:, 1] / OUTER[1]) ** 2
    assert np.abs(r - 1).max() < 4e-3  # mid-edge nodes on 0.3 mm chords: sagitta 4e-3 mm
    corners = np.isin(model.sets["outer_mid_line"].nodes, model.mesh.elements[:, :4])
    assert 0 < corners.sum() < len(line)  # corners and mid-edge nodes


def test_reactions_count_a_dof_shared_by_two_sets_once(le10):
    model, res = le10
    applied = model.f.reshape(-1, 3).sum(axis=0)
    total = sum(res.reactions.values())
    # each DOF once: the per-set reactions sum to the total, which balances the load
    np.testing.assert_allclose(total, res.reaction_total, atol=1e-9 * np.abs(applied).max())
    np.testing.assert_allclose(res.reaction_total + applied, 0.0, atol=1e-8 * np.abs(applied).max())
    # the x = 0 face and the outer face share the nodes of their common edge
    assert res.reaction_shared_dofs.get("outer_face", 0) > 0


def test_a_quarter_point_mid_edge_node_is_refused_naming_the_element():
    corners = 10.0 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [1, 1, 1.0]])
    mesh = TetMesh.from_arrays(corners, np.array([[0, 1, 2, 3], [1, 2, 3, 4]]))
    nodes = mesh.nodes.copy()
    assert check_elements(nodes, mesh.elements).min() > 0  # straight edges pass
    # element 1's mid-edge node of its edge (1, 4) (local 0-3, not in element 0) moved to the
    # quarter point nearest node 1: det J = 0 at that corner, > 0 at the quadrature points
    e = mesh.elements[1]
    nodes[e[7]] = 0.75 * nodes[e[0]] + 0.25 * nodes[e[3]]
    with pytest.raises(InputError, match=r"element ids \[1\]"):
        check_elements(nodes, mesh.elements)

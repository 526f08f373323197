"""Mesh input (meshio, TET4 promotion, sets), the CLI and the example (issue 5)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import meshio
import numpy as np
import pytest

from biofoot.cli.main import main as cli
from biofoot.config import Table
from biofoot.fem import TetMesh, face_table, load_mesh, select, write_mesh
from biofoot.fem.generate import box_with_inclusion
from biofoot.fem.io import add_vtu_field_data
from biofoot.fem.mesh import TET10_EDGES, box_mesh
from biofoot.fem.sets import facet_area

ROOT = Path(__file__).resolve().parents[1]


def test_tet4_file_is_promoted_with_shared_midnodes(tmp_path):
    p, t = box_mesh((2.0, 1.0, 1.0), (2, 1, 1))
    meshio.write(
        tmp_path / "lin.vtu",
        meshio.Mesh(p, [("tetra", t)], cell_data={"region": [np.full(len(t), 4)]}),
    )
    mesh = load_mesh(tmp_path / "lin.vtu")
    n_edges = len(np.unique(np.sort(t[:, TET10_EDGES].reshape(-1, 2), axis=1), axis=0))
    assert mesh.n_nodes == len(p) + n_edges
    assert mesh.elements.shape == (len(t), 10)
    assert mesh.region_names == {"region_4": 4}
    mid = 0.5 * (mesh.nodes[mesh.elements[:, 0]] + mesh.nodes[mesh.elements[:, 1]])
    assert np.allclose(mesh.nodes[mesh.elements[:, 4]], mid)


def test_tetra10_round_trip_keeps_names_and_input(tmp_path):
    mesh = box_with_inclusion((4.0, 4.0, 4.0), (4, 4, 4), center=(2, 2, 2), radius=1.0)
    nodes0 = mesh.nodes.copy()
    write_mesh(mesh, tmp_path / "m.vtu")
    back = load_mesh(tmp_path / "m.vtu")
    assert back.region_names == {"matrix": 1, "inclusion": 2}
    assert np.array_equal(back.elements, mesh.elements)
    assert np.allclose(back.nodes, mesh.nodes, atol=0, rtol=0)
    assert np.array_equal(mesh.nodes, nodes0)


def test_file_facet_and_node_sets(tmp_path):
    p, t = box_mesh((1.0, 1.0, 1.0), (2, 2, 2))
    mesh = TetMesh.from_arrays(p, t)
    ft = face_table(mesh)
    bottom = select(
        "b", Table({"kind": "plane", "point": [0, 0, 0], "normal": [0, 0, 1]}, "t"), mesh, ft, {}
    )
    tri = bottom.facets[:, :3]
    pts = mesh.nodes
    m = meshio.Mesh(
        pts,
        [("tetra10", mesh.elements), ("triangle", tri)],
        cell_data={"region": [np.ones(mesh.n_elements, int), np.full(len(tri), 7)]},
        point_data={"pin": (np.arange(len(pts)) == 0).astype(np.int32)},
    )
    meshio.write(tmp_path / "s.vtu", m)
    add_vtu_field_data(tmp_path / "s.vtu", {"solid": np.array([1, 3]), "sole": np.array([7, 2])})
    back = load_mesh(tmp_path / "s.vtu")
    sel = select("s", Table({"kind": "file", "name": "sole"}, "t"), back, face_table(back), {})
    assert facet_area(back.nodes, sel.facets) == pytest.approx(1.0)
    assert back.region_names == {"solid": 1}
    pin = select("p", Table({"kind": "file", "name": "pin"}, "t"), back, face_table(back), {})
    assert pin.nodes.tolist() == [0] and not pin.is_facets


def test_geometric_selections():
    mesh = box_with_inclusion((4.0, 4.0, 4.0), (8, 8, 8), center=(2, 2, 2), radius=1.2)
    ft = face_table(mesh)
    defined = {}
    for name, spec in {
        "iface": {"kind": "interface", "regions": ["inclusion", "matrix"]},
        "incl": {"kind": "boundary", "region": "inclusion"},
        "cap": {"kind": "sphere", "region": "inclusion", "center": [2, 2, 3.2], "radius": 1.0},
        "top": {"kind": "box", "min": [-1, -1, 3.999], "max": [5, 5, 5]},
        "both": {"kind": "intersection", "sets": ["incl", "cap"]},
        "outer": {"kind": "boundary"},
    }.items():
        defined[name] = select(name, Table(spec, name), mesh, ft, defined)
    assert len(defined["iface"].facets) == len(defined["incl"].facets)
    assert 0 < len(defined["cap"].facets) < len(defined["incl"].facets)
    assert len(defined["both"].facets) == len(defined["cap"].facets)
    assert facet_area(mesh.nodes, defined["top"].facets) == pytest.approx(16.0)
    assert facet_area(mesh.nodes, defined["outer"].facets) == pytest.approx(96.0)
    # facet normals of the outer boundary point outwards
    from biofoot.fem.sets import facet_quadrature

    _, nA = facet_quadrature(mesh.nodes, defined["top"].facets)
    assert np.all(nA[..., 2] > 0)


def test_cli_solve_writes_vtu_and_summary(tmp_path, capsys):
    out = tmp_path / "res"
    assert cli(["-q", "solve", str(ROOT / "cases" / "fe_block.toml"), "--out", str(out)]) == 0
    assert "fe_block:" in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    m = meshio.read(out / "result.vtu")
    assert m.cells[0].type == "tetra10"
    assert m.point_data["displacement"].shape == (s["nodes"], 3)
    assert m.point_data["stress"].shape == (s["nodes"], 6)
    assert m.point_data["von_mises"].shape == (s["nodes"],)
    assert set(np.unique(m.cell_data["region"][0])) == {1, 2}
    applied = np.array(s["applied_force_N"])
    total = applied + sum(np.array(v) for v in s["reactions_N"].values())
    assert np.abs(total).max() < 1e-8 * np.abs(applied).max()
    assert s["spring_active"]["tendon"] and s["spring_forces_N"]["tendon"] > 0
    assert (out / "case.toml").exists()


def test_cli_bad_case_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[mesh]\nfile = "none.vtu"\n[regions]\n')
    assert cli(["-q", "solve", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "biofoot solve: error:" in err and "none.vtu does not exist" in err


def test_example_fe_block_runs(tmp_path):
    spec = importlib.util.spec_from_file_location("fe_block", ROOT / "examples" / "fe_block.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    umax = mod.main(str(tmp_path / "out"))
    assert 0.05 < umax < 5.0

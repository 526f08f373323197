"""Bad FE input gets a clear error naming the region / set / key / element (issue 5)."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from biofoot.errors import ConfigError, InputError
from biofoot.fem import TetMesh, build_model, load_mesh, read_case, solve, write_mesh
from biofoot.fem.materials import load_material_set
from biofoot.fem.mesh import box_mesh

GOOD = """
[materials.inline.soft]
E = 1.0
nu = 0.3
[regions]
block = "soft"
[sets.bottom]
kind = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
[sets.top]
kind = "plane"
point = [0.0, 0.0, 1.0]
normal = [0.0, 0.0, 1.0]
[[bc]]
set = "bottom"
fix = "all"
[[load]]
kind = "force"
set = "top"
force = [0.0, 0.0, -1.0]
"""


@pytest.fixture
def block(tmp_path):
    p, t = box_mesh((1.0, 1.0, 1.0), (2, 2, 2))
    write_mesh(TetMesh.from_arrays(p, t, np.ones(len(t), int), {"block": 1}), tmp_path / "m.vtu")
    return tmp_path


def case(tmp_path, body=GOOD, mesh='file = "m.vtu"'):
    path = tmp_path / "case.toml"
    path.write_text(f"[mesh]\n{mesh}\n" + textwrap.dedent(body))
    return path


def build(tmp_path, body=GOOD):
    return build_model(read_case(case(tmp_path, body)))


def test_good_case_solves(block):
    res = solve(build(block))
    assert res.reactions["bottom"][2] == pytest.approx(1.0, rel=1e-9)


def test_nu_at_half_is_rejected(block):
    with pytest.raises(
        ConfigError, match=r"\[materials\.inline\.soft\].*'nu' must be in \(-1, 0.5\)"
    ):
        build(block, GOOD.replace("nu = 0.3", "nu = 0.5"))


def test_nonpositive_E_is_rejected(block):
    with pytest.raises(ConfigError, match=r"soft\].*'E' must be > 0 MPa, got -5"):
        build(block, GOOD.replace("E = 1.0", "E = -5.0"))


def test_material_set_file_checked(tmp_path):
    (tmp_path / "set.toml").write_text("[materials.bone]\nE = 7300.0\nnu = 0.3\nG = 3.0\n")
    with pytest.raises(ConfigError, match=r"set.toml \[materials.bone\]: unknown key\(s\) 'G'"):
        load_material_set(tmp_path / "set.toml")


def test_region_without_material(block):
    p, t = box_mesh((1.0, 1.0, 1.0), (2, 2, 2))
    region = np.where(np.arange(len(t)) % 2 == 0, 1, 2)
    mesh = TetMesh.from_arrays(p, t, region, {"block": 1, "insert": 2})
    write_mesh(mesh, block / "m.vtu")
    with pytest.raises(ConfigError, match=r"region 'insert' \(id 2\) has no material"):
        build(block)


def test_unknown_region_name(block):
    with pytest.raises(InputError, match=r"unknown region 'blok'; the mesh has: block"):
        build(block, GOOD.replace('block = "soft"', 'blok = "soft"'))


def test_unknown_set_name(block):
    with pytest.raises(
        InputError, match=r"\[\[bc\]\] #1: unknown set 'botom'; defined sets: bottom, top"
    ):
        build(block, GOOD.replace('set = "bottom"', 'set = "botom"'))


def test_unknown_key_is_an_error(block):
    with pytest.raises(ConfigError, match=r"\[\[load\]\] #2: unknown key\(s\) 'forse'"):
        build(block, GOOD + '[[load]]\nkind = "force"\nset = "top"\nforce = [0, 0, 1]\nforse = 1\n')


def test_inverted_elements_are_named(tmp_path):
    p, t = box_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    t = t.copy()
    t[[2, 4], 1], t[[2, 4], 2] = t[[2, 4], 2], t[[2, 4], 1].copy()
    write_mesh(TetMesh.from_arrays(p, t, np.ones(len(t), int), {"block": 1}), tmp_path / "m.vtu")
    with pytest.raises(
        InputError, match=r"2 inverted element\(s\) \(negative Jacobian\); element ids \[2, 4\]"
    ):
        build(tmp_path)


def test_degenerate_element_is_named(tmp_path):
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], float)
    t = np.array([[0, 1, 2, 3], [0, 1, 4, 2]])  # the second one is flat (z = 0)
    write_mesh(TetMesh.from_arrays(p, t, np.ones(2, int), {"block": 1}), tmp_path / "m.vtu")
    with pytest.raises(
        InputError, match=r"degenerate element\(s\) \(zero volume\); element ids \[1\]"
    ):
        build(tmp_path)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_load_is_rejected(block, bad):
    with pytest.raises(
        ConfigError, match=r"\[\[load\]\] #1: key 'force' must be a list of 3 finite"
    ):
        build(block, GOOD.replace("force = [0.0, 0.0, -1.0]", f"force = [0.0, {bad}, -1.0]"))


def test_under_constrained_model_names_free_modes(block):
    body = GOOD.replace('fix = "all"', 'fix = ["z"]')
    model = build(block, body)
    with pytest.raises(
        InputError,
        match=r"under-constrained model: 3 free rigid-body mode\(s\): part 1 \(regions block\): "
        r"translation x, translation y, rotation about z",
    ):
        solve(model)


def test_free_anchor_sideways_is_under_constrained(block):
    body = GOOD + (
        '[anchors.pull]\nat = [0.5, 0.5, 5.0]\n[[spring]]\na = "top"\nb = "pull"\nstiffness = 1.0\n'
    )
    with pytest.raises(InputError, match=r"anchor 'pull': translation x, translation y"):
        solve(build(block, body))


def test_empty_facet_selection(block):
    body = GOOD.replace("point = [0.0, 0.0, 1.0]", "point = [0.0, 0.0, 7.0]")
    with pytest.raises(InputError, match=r"\[sets.top\]: set 'top' \(plane\) selects nothing"):
        build(block, body)


def test_conflicting_prescribed_values(block):
    body = GOOD + '[[bc]]\nset = "bottom"\ndisplacement = { z = 0.1 }\n'
    with pytest.raises(InputError, match=r"component z is prescribed twice with different values"):
        build(block, body)


def test_pressure_needs_facet_set(block):
    body = (
        GOOD
        + '[sets.p]\nkind = "nearest"\nat = [0, 0, 1]\n'
        + '[[load]]\nkind = "pressure"\nset = "p"\npressure = 0.1\n'
    )
    with pytest.raises(InputError, match=r"pressure needs a facet set; 'p' is a node set"):
        build(block, body)


def test_missing_mesh_file(tmp_path):
    with pytest.raises(ConfigError, match=r"\[mesh\]: key 'file'.*nope.vtu does not exist"):
        read_case(case(tmp_path, mesh='file = "nope.vtu"'))


def test_mesh_without_tetrahedra(tmp_path):
    import meshio

    meshio.write(
        tmp_path / "tri.vtu", meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))])
    )
    with pytest.raises(
        InputError, match=r"tri.vtu: no tetra or tetra10 cells \(found \['triangle'\]\)"
    ):
        load_mesh(tmp_path / "tri.vtu")


def test_wrong_tet10_node_order_is_detected():
    p, t = box_mesh((1.0, 1.0, 1.0), (1, 1, 1))
    mesh = TetMesh.from_arrays(p, t)
    el = mesh.elements.copy()
    el[0, [4, 9]] = el[0, [9, 4]]
    with pytest.raises(InputError, match=r"mid-edge nodes far from their edge midpoints.*\[0\]"):
        TetMesh.from_arrays(mesh.nodes, el)


def test_unknown_material_in_regions(block):
    with pytest.raises(
        ConfigError, match=r"region 'block' uses unknown material 'bone'; known: soft"
    ):
        build(block, GOOD.replace('block = "soft"', 'block = "bone"'))

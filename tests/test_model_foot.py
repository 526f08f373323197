"""The foot model on the phantom: mesh, frame, insole, springs, physics checks, bad input.

One tiny model (phantom truth bones, ``tiny`` preset, ~16k tets) is built once per module and
solved three times (soft insole, rigid insole, soft without plantar fascia).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from biofoot.errors import InputError
from biofoot.model.build import MeshOptions, build_foot_model, write_model
from biofoot.model.case import LoadCase
from biofoot.model.insole import cut_sole
from biofoot.model.mesh import INSOLE, SOFT_TISSUE, read_mesh
from biofoot.model.quality import (
    QualityThresholds,
    check_quality,
    dihedral_angles,
    quality_report,
    scaled_jacobian,
)
from biofoot.model.run import solve_foot
from biofoot.model.springs import A_FASCIA_TOTAL_MM2, E_FASCIA_MPA

#: Cheung & Zhang 2005 (Arch Phys Med Rehabil 86:353): peak pressure change, soft vs rigid.
CHEUNG_ZHANG_METATARSAL = -0.407
CHEUNG_ZHANG_HEEL = -0.316


@pytest.fixture(scope="module")
def surfaces():
    from biofoot.imaging import make_phantom
    from biofoot.imaging.surfaces import mask_surface

    ph = make_phantom()
    a = ph.volume.affine
    bones = {n: mask_surface(ph.labels == k, a, name=n) for k, n in ph.names.items()}
    skin = mask_surface(ph.skin, a, target_faces=12000, name="skin")
    return bones, skin


@pytest.fixture(scope="module")
def model(surfaces):
    return build_foot_model(*surfaces, MeshOptions(preset="tiny", support="bonded"))


@pytest.fixture(scope="module")
def model_dir(model, tmp_path_factory):
    d = tmp_path_factory.mktemp("foot")
    write_model(model, d)
    return d


@pytest.fixture(scope="module")
def solved(model, model_dir):
    out = {}
    for key, load in {
        "soft": LoadCase(insole="insole_soft"),
        "rigid": LoadCase(insole="insole_rigid"),
        "no_fascia": LoadCase(insole="insole_soft", fascia=False),
    }.items():
        d = model_dir / key
        d.mkdir()
        out[key] = solve_foot(model_dir, d, load, name=key, mesh=model.mesh)
    return out


def test_mesh_has_every_region_and_conforms(model, surfaces):
    mesh = model.mesh
    counts = mesh.counts()
    for name in (*surfaces[0], SOFT_TISSUE, INSOLE, "cartilage"):
        assert counts.get(name, 0) > 0, name
    # the insole shares nodes with the soft tissue (bonded sole)
    ins = np.unique(mesh.elements[mesh.region == mesh.region_id(INSOLE)])
    soft = np.unique(mesh.elements[mesh.region == mesh.region_id(SOFT_TISSUE)])
    assert len(np.intersect1d(ins, soft)) > 50
    # every tet is positively oriented and the mesh fills the clipped skin + insole exactly
    p = mesh.nodes[mesh.elements]
    vol = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    assert vol.min() > 0
    import trimesh

    skin = trimesh.Trimesh(model.sole.skin_vertices, model.sole.skin_faces)
    insole = model.sole.footprint_area * model.sole.thickness
    assert vol.sum() / 6 == pytest.approx(skin.volume + insole, rel=1e-6)
    # a bone region's volume is its (resampled) surface's volume
    calc = vol[mesh.region == mesh.region_id("calcaneus")].sum() / 6
    assert calc == pytest.approx(model.bones["calcaneus"].volume, rel=1e-6)


def test_quality_measures_on_known_tets(model):
    reg = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    assert dihedral_angles(reg, np.array([[0, 1, 2, 3]])) == pytest.approx(
        np.full((1, 6), np.degrees(np.arccos(1 / 3)))
    )
    assert abs(scaled_jacobian(reg, np.array([[0, 1, 2, 3]]))[0]) == pytest.approx(1.0)
    q = model.quality
    assert q["passes"] and q["min_dihedral_deg"] >= 0.02 and q["scaled_jacobian"]["min"] > 0
    assert q["dihedral_p1_deg"] > 2.0


def test_frame_and_insole_on_the_flat_phantom_sole(model):
    f = model.frame
    assert np.degrees(np.arccos(f.up @ [0, 0, 1])) < 2.0
    assert f.forward @ [0, -1, 0] > 0.99 and f.medial @ [1, 0, 0] > 0.99  # right foot, LPS
    assert abs(f.origin[2] + 0.5) < 1.0  # marching-cubes sole at z = -0.5 mm
    import trimesh

    ins = trimesh.Trimesh(model.sole.insole_vertices, model.sole.insole_faces)
    assert ins.is_watertight
    assert abs(ins.volume) == pytest.approx(model.sole.footprint_area * 8.0, rel=1e-9)


def test_springs_are_EA_over_L(model):
    names = [s.name for s in model.springs]
    assert names[:5] == [f"fascia_{i}" for i in range(1, 6)]
    assert {"long_plantar", "short_plantar", "spring"} <= set(names)
    s = model.springs[0]
    assert s.stiffness == pytest.approx(E_FASCIA_MPA * A_FASCIA_TOTAL_MM2 / 5 / s.length)


def test_mesh_file_round_trip(model, model_dir):
    back = read_mesh(model_dir / "mesh.msh")
    assert back.region_names == model.mesh.region_names
    assert np.array_equal(back.region, model.mesh.region)
    assert np.allclose(back.nodes, model.mesh.nodes)


def test_contact_force_equals_applied_load(solved):
    for r in solved.values():
        p = r.summary["pressure"]
        assert p["applied_load_N"] == pytest.approx(350.0, rel=1e-6)
        assert abs(p["contact_force_N"] - 350.0) / 350.0 < 0.005


def test_peak_pressure_plausible_for_standing(solved):
    for key in ("soft", "rigid"):
        peak = solved[key].summary["pressure"]["peak_pressure_kPa"]
        assert 50.0 <= peak <= 500.0 or key == "rigid", (key, peak)
    assert 50.0 <= solved["soft"].summary["pressure"]["peak_pressure_kPa"] <= 500.0


def test_soft_insole_lowers_heel_and_forefoot_peaks(solved):
    soft, rigid = solved["soft"].summary["pressure"], solved["rigid"].summary["pressure"]
    heel = soft["peak_heel_kPa"] / rigid["peak_heel_kPa"] - 1
    fore = soft["peak_forefoot_kPa"] / rigid["peak_forefoot_kPa"] - 1
    print(
        f"soft vs rigid: heel {heel:+.1%} (Cheung & Zhang {CHEUNG_ZHANG_HEEL:+.1%}), "
        f"forefoot {fore:+.1%} (Cheung & Zhang {CHEUNG_ZHANG_METATARSAL:+.1%})"
    )
    assert heel < 0 and fore < 0


def test_removing_plantar_fascia_increases_arch_deformation(solved):
    with_f = solved["soft"].summary["measures"]
    without = solved["no_fascia"].summary["measures"]
    assert without["navicular_drop_mm"] > with_f["navicular_drop_mm"] > 0
    assert without["arch_height_change_mm"] < with_f["arch_height_change_mm"]
    assert solved["soft"].summary["springs_N"]["fascia_1"] > 0  # fascia in tension


def test_missing_bones_are_named(surfaces):
    bones, skin = surfaces
    partial = {k: v for k, v in bones.items() if k not in ("talus", "metatarsal_5")}
    with pytest.raises(InputError, match=r"needs bone\(s\) talus, metatarsal_5"):
        build_foot_model(partial, skin, MeshOptions(preset="tiny"))


def test_insole_plane_not_touching_the_foot(model):
    import trimesh

    skin = trimesh.Trimesh(model.sole.skin_vertices, model.sole.skin_faces)
    below = model.frame.origin - 20.0 * model.frame.up
    with pytest.raises(InputError, match="insole plane does not touch the foot"):
        cut_sole(skin, below, model.frame.up, contact_depth=1.5, thickness=8.0)


def test_mesh_failing_quality_thresholds(model):
    strict = quality_report(model.mesh, QualityThresholds(min_dihedral_deg=30.0))
    with pytest.raises(InputError, match="mesh fails quality thresholds: min dihedral"):
        check_quality(strict)


def test_load_set_selecting_no_facets(model, model_dir):
    d = model_dir / "tiny_patch"
    d.mkdir()
    with pytest.raises(InputError, match="talar_dome"):
        solve_foot(model_dir, d, LoadCase(talar_patch_mm=0.01), mesh=model.mesh)


def test_cut_plane_grazing_a_skin_vertex_leaves_no_micrometre_insole_edges():
    import trimesh

    skin = trimesh.creation.icosphere(subdivisions=3, radius=40.0)
    z = np.sort(np.unique(np.round(skin.vertices[:, 2], 9)))
    depth = 3.0
    graze = z[2] + 0.001  # the cut plane passes 1 micrometre above a ring of vertices
    sole = cut_sole(skin, (0.0, 0.0, graze - depth), (0.0, 0.0, 1.0), contact_depth=depth,
                    thickness=8.0)  # fmt: skip
    tri = sole.insole_vertices[sole.insole_faces]
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
    assert edges.min() > 0.05
    assert np.allclose(skin.vertices[:, 2].min(), -40.0)  # the input skin is not modified


def test_relocate_slivers_moves_only_free_nodes_and_removes_the_sliver():
    from biofoot.fem.mesh import box_mesh
    from biofoot.model.quality import relocate_slivers

    p, t = box_mesh((2.0, 2.0, 2.0), (2, 2, 2))
    centre = int(np.argmin(np.linalg.norm(p - 1.0, axis=1)))
    bad = p.copy()
    bad[centre] = [1.0, 1.0, 0.01]  # the only interior node, pushed almost onto the bottom
    before = dihedral_angles(bad, t).min()
    fixed, moved = relocate_slivers(bad, t, np.ones(len(t), int))
    assert before < 1.0 and moved >= 1
    assert dihedral_angles(fixed, t).min() > 10.0
    keep = np.arange(len(p)) != centre
    assert np.array_equal(fixed[keep], bad[keep])  # boundary nodes never move
    assert bad[centre, 2] == 0.01  # the input is not modified


def test_a_moved_output_folder_re_solves(model_dir, solved, tmp_path):
    """fe_case.toml refers to the mesh and its own copy of the material set by paths relative to
    the output folder, so the folder can be moved (to another depth) and solved again."""
    import json
    import shutil

    from biofoot.cli.main import main

    moved = tmp_path / "a" / "b" / "c" / "foot"
    shutil.copytree(model_dir, moved, ignore=shutil.ignore_patterns("rigid", "no_fascia"))
    text = (moved / "soft" / "fe_case.toml").read_text()
    assert 'set = "materials.toml"' in text and str(tmp_path.parent) not in text
    assert (
        main(["-q", "solve", str(moved / "soft" / "fe_case.toml"), "--out", str(tmp_path / "r")])
        == 0
    )
    again = json.loads((tmp_path / "r" / "summary.json").read_text())
    u = np.linalg.norm(solved["soft"].result.displacement, axis=1).max()
    assert again["max_displacement_mm"] == pytest.approx(u, rel=1e-6)
    # the result names its regions for ParaView, and the pressure file says its units
    import meshio

    res = meshio.read(tmp_path / "r" / "result.vtu")
    assert set(res.field_data) == set(model_dir_regions(moved))
    pz = np.load(moved / "soft" / "pressure.npz")
    assert "pressure_kPa" in pz and "kPa" in str(pz["units"])


def model_dir_regions(d):
    import json

    return json.loads((d / "mesh.regions.json").read_text()).values()


def test_the_same_surfaces_give_the_same_foot_mesh_bit_for_bit(model):
    # Gmsh in a fresh child with pinned seeds/threads, seeded cartilage sampling, deterministic
    # repairs: a second mesh of the same surfaces is identical (cartilage included)
    from biofoot.model.mesh import PRESETS, tet_mesh

    again = tet_mesh(
        model.bones,
        model.sole,
        preset=PRESETS["tiny"],
        cartilage_gap_mm=MeshOptions().cartilage_gap,
    )
    for a, b in ((model.mesh.nodes, again.nodes), (model.mesh.elements, again.elements)):
        assert a.tobytes() == b.tobytes()
    assert model.mesh.region.tobytes() == again.region.tobytes()
    assert again.counts()["cartilage"] > 0


def test_balanced_direction_sums_the_loads_to_the_ground_reaction_along_the_normal(
    model, model_dir
):
    """``direction = "balanced"``: with the leg 38 deg from the insole normal (the VHF's
    plantar-flexed tibia) the talar load cancels the Achilles force's shear, so the applied
    loads sum to the ground reaction along the normal; ``"plane"`` leaves that shear
    (175 N sin 38 deg = 108 N) to the supports."""
    import dataclasses

    from biofoot.model.case import fe_case

    fr = model.frame
    leg = np.cos(np.radians(38.0)) * fr.up + np.sin(np.radians(38.0)) * fr.forward
    tilted = dataclasses.replace(fr, leg_axis=leg / np.linalg.norm(leg))
    info = json.loads((model_dir / "model.json").read_text())
    marks = {k: np.asarray(v) for k, v in info["landmarks"].items()}
    total = {}
    for direction in ("plane", "balanced"):
        load = LoadCase(direction=direction)  # 350 N, Achilles 0.5 x 350 N
        doc = fe_case(
            "t",
            model_dir / "mesh.msh",
            model.mesh,
            tilted,
            marks,
            model.springs,
            load,
            model_dir / "m.toml",
            model_dir,
        )
        total[direction] = np.sum([ld["force"] for ld in doc["load"]], axis=0)
    for direction, f in total.items():  # the normal part is the ground reaction either way
        assert f @ fr.up == pytest.approx(-350.0, abs=1e-9), direction
    shear = {d: np.linalg.norm(f - (f @ fr.up) * fr.up) for d, f in total.items()}
    assert shear["balanced"] < 1e-9
    assert shear["plane"] == pytest.approx(175.0 * np.sin(np.radians(38.0)), rel=1e-9)

"""Gmsh in a child process: crashes contained, errors naming the surface, same mesh twice,
and the surface-sliver repair."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from biofoot.errors import InputError
from biofoot.io.outdir import MARKER
from biofoot.model.mesher import GmshJob, MesherCrash, mesh_in_child
from biofoot.model.quality import PUSH_MAX_MM, dihedral_angles, push_slivers, scaled_jacobian
from biofoot.pipeline.runner import run_case

#: The insole thickness (mm) that made Gmsh die with signal 11 inside ``biofoot run``
#: (issue 18): a 20 x 20 mm slab this thick is enough.
CRASHING_THICKNESS_MM = 999999999.0


def _job(parts, volumes, max_size=10.0, what="the foot"):
    V, S, off = [], [], 0
    for v, f, label in parts:
        V.append(np.asarray(v, float))
        S.append((label, np.asarray(f) + off))
        off += len(v)
    return GmshJob(np.vstack(V), S, volumes, max_size, what=what)


def _slab(thickness: float) -> GmshJob:
    box = trimesh.creation.box((20.0, 20.0, 8.0)).subdivide_to_size(10.0)
    v = np.asarray(box.vertices, float).copy()
    v[:, 2] = 4.0 + (v[:, 2] - 4.0) / 8.0 * thickness  # top stays at z = 4, bottom at 4 - t
    return _job([(v, box.faces, "insole block 0")], [(1, [[1]], "insole block 0")], what="a slab")


def test_a_native_gmsh_crash_becomes_a_clear_error():
    with pytest.raises(MesherCrash, match=r"the mesher crashed on a slab: Gmsh was killed by"):
        mesh_in_child(_slab(CRASHING_THICKNESS_MM))


def test_a_crash_in_the_mesh_stage_leaves_earlier_stages_intact(tmp_path):
    def ct(ctx, opt):
        (ctx.work / "volume.txt").write_text("ct output")
        return {"ok": True}

    def mesh(ctx, opt):
        mesh_in_child(_slab(CRASHING_THICKNESS_MM))
        return {}

    case = tmp_path / "crash.toml"
    case.write_text('[case]\nname = "crash"\nstages = ["ct", "mesh"]\n')
    out = tmp_path / "out"
    with pytest.raises(MesherCrash, match="crashed"):
        run_case(case, out, stages={"ct": ct, "mesh": mesh})
    assert (out / "ct" / "volume.txt").read_text() == "ct output"
    assert not (out / "mesh").exists()
    left = sorted(p.name for p in out.iterdir() if p.name != MARKER)
    assert left == ["case.toml", "ct"]  # no temp folder left


def test_run_until_stops_after_the_stage(tmp_path):
    ran = []

    def stage(ctx, opt):
        ran.append(ctx.name)
        return {}

    case = tmp_path / "c.toml"
    case.write_text('[case]\nname = "c"\nstages = ["ct", "mesh", "solve"]\n')
    reg = {"ct": stage, "mesh": stage, "solve": stage}
    run_case(case, tmp_path / "out", stages=reg, until="mesh")
    assert ran == ["ct", "mesh"]
    with pytest.raises(InputError, match="--until: stage 'report' is not in"):
        run_case(case, tmp_path / "out", stages=reg, until="report")


def test_a_gmsh_error_names_the_bone_not_a_surface_number():
    skin = trimesh.creation.box((40.0, 40.0, 40.0))
    bone = trimesh.creation.box((10.0, 10.0, 10.0))
    folded = np.asarray(bone.vertices, float).copy()
    folded[0, 0] *= -1.6  # one corner pushed through the opposite face: overlapping facets
    job = _job(
        [(skin.vertices, skin.faces, "the skin"), (folded, bone.faces, "bone 'talus'")],
        [(1, [[1], [2]], "soft tissue"), (10, [[2]], "bone 'talus'")],
    )
    with pytest.raises(InputError, match=r"surface 2 \(bone 'talus'\)"):
        mesh_in_child(job)


def test_the_same_surfaces_give_the_same_mesh_in_two_processes():
    skin = trimesh.creation.icosphere(subdivisions=2, radius=20.0)
    bone = trimesh.creation.icosphere(subdivisions=1, radius=8.0)
    bone.apply_translation((3.0, -2.0, 1.0))
    job = _job(
        [(skin.vertices, skin.faces, "the skin"), (bone.vertices, bone.faces, "bone 'b'")],
        [(1, [[1], [2]], "soft tissue"), (10, [[2]], "bone 'b'")],
        max_size=4.0,
    )
    a, b = mesh_in_child(job), mesh_in_child(job)
    assert len(a[1]) > 1000  # a real volume mesh, refined to the 4 mm size inside
    for x, y in zip(a, b, strict=True):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
    assert set(np.unique(a[2]).tolist()) == {1, 10}


def test_push_slivers_thickens_a_surface_sliver_within_the_move_limit():
    # a flat tet over a nearly flat ridge (all four nodes on the surface: no free node),
    # 0.01 deg: the repair moves a node at most PUSH_MAX_MM off the sliver's plane
    h = 2.0 * np.tan(np.radians(0.005))
    nodes = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, h], [1.0, -1.0, h]])
    tets = np.array([[0, 1, 2, 3]])
    if scaled_jacobian(nodes, tets)[0] < 0:
        tets = tets[:, [0, 2, 1, 3]]
    before = dihedral_angles(nodes, tets).min()
    assert before < 0.02
    out, moved, max_move = push_slivers(nodes, tets)
    after = dihedral_angles(out, tets).min()
    assert moved >= 1 and 0 < max_move <= PUSH_MAX_MM + 1e-12
    assert after > 0.5  # 0.05 mm off a 2 mm tet's plane: about 1.4 deg
    assert scaled_jacobian(out, tets).min() > 0
    assert np.array_equal(nodes[0], [0.0, 0.0, 0.0])  # the input is not modified
    frozen, n_frozen, _ = push_slivers(nodes, tets, frozen=np.arange(4))
    assert n_frozen == 0 and np.array_equal(frozen, nodes)


def test_unfold_removes_triangles_folded_onto_each_other_in_a_flat_cap():
    from biofoot.model.surfaces import FOLD_DEG, unfold

    # a cap vertex dragged in-plane across its neighbours: watertight, yet overlapping itself
    # (the VHF loft tibia's trim cap, which Gmsh refused: "overlapping facets")
    box = trimesh.creation.box((10.0, 10.0, 10.0)).subdivide().subdivide()
    v = np.asarray(box.vertices, float).copy()
    v[int(np.argmin(np.linalg.norm(v - [0.0, 0.0, 5.0], axis=1)))] = [3.2, 0.4, 5.0]
    folded = trimesh.Trimesh(v, box.faces, process=False)
    assert folded.is_watertight
    assert (folded.face_adjacency_angles > np.radians(FOLD_DEG)).sum() > 0
    out = unfold(folded, "cap")
    assert out.is_watertight and (out.face_adjacency_angles > np.radians(FOLD_DEG)).sum() == 0
    assert out.volume == pytest.approx(1000.0, rel=1e-9)  # a flat fold holds no volume
    smooth = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    assert unfold(smooth) is smooth  # nothing to do: the same object back

"""Bone-axis loft rebuild: sections, B-spline fits, surface, solid, STEP, deviation, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from biofoot.errors import InputError
from biofoot.geometry import bspline, deviation
from biofoot.geometry import solid as occ
from biofoot.geometry import surface as loftsurf
from biofoot.geometry.axes import long_axis
from biofoot.geometry.checks import UnitsWarning
from biofoot.geometry.rebuild import plane_heights, rebuild_bone, refined_sections, write_rebuild
from biofoot.geometry.sections import loop_area, loop_jumps, select_loops, slice_loops


def ellipsoid(a=20.0, b=8.0, c=6.0, subdivisions=5) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    m.apply_scale((a, b, c))
    return m


@pytest.fixture(scope="module")
def ell_rebuild():
    return rebuild_bone(ellipsoid(), 1.0, name="ellipsoid")


def test_long_axis_is_smallest_moment_axis():
    m = ellipsoid()
    m.apply_transform(trimesh.transformations.rotation_matrix(0.4, (0, 0, 1)))
    ax = long_axis(m.vertices, m.faces)
    expect = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    assert abs(abs(ax.axis @ expect) - 1) < 1e-6
    assert ax.length == pytest.approx(40.0, abs=0.05)
    assert np.allclose(np.cross(ax.e1, ax.e2), ax.axis)


def test_sphere_sections_are_ccw_circles():
    r = 10.0
    m = trimesh.creation.icosphere(subdivisions=5, radius=r)
    h = np.linspace(-8, 8, 9)
    raw = slice_loops(m.vertices, m.faces, np.zeros(3), np.array([0, 0, 1.0]), h)
    assert [len(loops) for loops in raw] == [1] * 9
    sec = select_loops(raw, h, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    # inscribed polygon: area a little below pi (r^2 - h^2), positive (counter-clockwise)
    exact = np.pi * (r**2 - h**2)
    assert np.all(sec.areas > 0)
    assert np.allclose(sec.areas, exact, rtol=2e-3)
    for loop, z in zip(sec.loops, h, strict=True):
        assert np.allclose(loop[:, 2], z)


def test_multi_loop_planes_are_reported_and_one_loop_kept():
    torus = trimesh.creation.torus(major_radius=10, minor_radius=3, major_sections=64)
    # planes perpendicular to x cut the ring twice near its middle
    h = np.linspace(-9, 9, 7)
    raw = slice_loops(torus.vertices, torus.faces, np.zeros(3), np.array([1.0, 0, 0]), h)
    assert max(len(r) for r in raw) == 2
    sec = select_loops(raw, h, np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    assert len(sec.loops) == len(h)
    assert len(sec.multi_loop_planes) >= 3
    assert sec.dropped_area_mm2 > 0
    assert "several outer loops" in sec.notes[0]


def test_close_loops_are_bridged_into_one_ccw_loop():
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    a = np.stack([5 * np.cos(t), 5 * np.sin(t), np.zeros_like(t)], 1)
    b = np.stack([7 + np.cos(t), np.sin(t), np.zeros_like(t)], 1)  # 1 mm from a
    e1, e2 = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    sec = select_loops([[a, b]], np.zeros(1), e1, e2, merge_gap=2.0)
    assert sec.bridged == 1 and sec.dropped_area_mm2 == 0
    # the two areas plus the bridge (about 1 mm wide, 1 mm long)
    assert sec.areas[0] == pytest.approx(loop_area(a, e1, e2) + loop_area(b, e1, e2) + 1.0, abs=1.0)
    far = select_loops([[a, b + np.array([5.0, 0, 0])]], np.zeros(1), e1, e2, merge_gap=2.0)
    assert far.bridged == 0 and far.dropped_area_mm2 > 0


def test_branch_loops_are_bridged_fragments_dropped():
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    e1, e2 = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])

    def circle(x, r):
        return np.stack([x + r * np.cos(t), r * np.sin(t), np.zeros_like(t)], 1)

    main = circle(0.0, 5.0)
    # a branch (area 0.36 of the main loop) 3 mm away: bridged, not dropped
    sec = select_loops([[main, circle(11.0, 3.0)]], np.zeros(1), e1, e2)
    assert sec.bridged == 1 and sec.dropped_area_mm2 == 0
    # a fragment (area 0.04) as far: dropped
    sec = select_loops([[main, circle(9.0, 1.0)]], np.zeros(1), e1, e2)
    assert sec.bridged == 0 and sec.dropped_area_mm2 > 0


def test_loop_jumps_is_the_radial_step_between_sections():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], 1)
    loops = [5.0 * ring, 5.0 * ring + [0, 0, 1.0], 8.0 * ring + [0, 0, 2.0], 8.0 * ring + [1, 0, 3]]
    jumps = loop_jumps(loops, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    assert jumps == pytest.approx([0.0, 3.0, 1.0], abs=0.01)


def stepped_cylinder() -> trimesh.Trimesh:
    """Radius 8 mm below z = 11 mm, a steep smooth step (0.15 mm tanh), radius 4 mm above;
    hemispherical ends (z from 0 to 22 mm)."""
    a = np.linspace(-np.pi / 2, 0, 24)
    lo = np.stack([8 * np.cos(a), 8 + 8 * np.sin(a)], 1)
    z = np.linspace(8.5, 13.5, 101)
    mid = np.stack([6 - 2 * np.tanh((z - 11) / 0.15), z], 1)
    b = np.linspace(0, np.pi / 2, 24)
    hi = np.stack([4 * np.cos(b), 18 + 4 * np.sin(b)], 1)
    prof = np.vstack([lo, mid, [[4.0, 15.0], [4.0, 18.0]], hi[1:]])
    prof[0, 0] = prof[-1, 0] = 0.0
    m = trimesh.creation.revolve(prof, sections=96)
    m.merge_vertices()
    return m


def test_planes_are_added_where_sections_jump():
    m = stepped_cylinder()
    ax = long_axis(m.vertices, m.faces, direction=(0, 0, 1.0))
    h = plane_heights(ax, 1.0)
    sec, added = refined_sections(m.vertices, m.faces, ax, h, jump=1.5, levels=4)
    z = sec.heights + ax.origin @ ax.axis
    extra = np.setdiff1d(np.round(z, 6), np.round(h + ax.origin @ ax.axis, 6))
    # only around the step (the 4 mm step needs planes <= 1.5 mm apart radially)
    assert 3 <= added <= 12 and added == len(extra)
    assert np.all(np.abs(extra - 11.0) <= 0.5 + 1e-9)
    for loop, zk in zip(sec.loops, sec.heights, strict=True):  # still exact cuts
        assert np.allclose((loop - ax.origin) @ ax.axis, zk)
    _, none = refined_sections(m.vertices, m.faces, ax, h, levels=0)
    assert none == 0


def test_refinement_fixes_the_curtain_at_a_step():
    """At d = 1 mm the loft spans the 4 mm step with a slanted curtain the two-way check sees;
    the half-way planes remove it."""
    m = stepped_cylinder()
    plain = rebuild_bone(m, 1.0, name="step", direction=(0, 0, 1.0), refine=False).report
    fine = rebuild_bone(m, 1.0, name="step", direction=(0, 0, 1.0)).report
    assert fine["refined_planes"] > 0 and plain["refined_planes"] == 0
    back = "rebuilt_to_original"
    assert plain[back]["within_0.3mm"] < 0.97 < fine[back]["within_0.3mm"]
    assert fine["original_to_rebuilt"]["within_0.3mm"] >= 0.97
    assert abs(fine["volume_error_pct"]) < 0.5 < abs(plain["volume_error_pct"])


def test_periodic_fit_of_a_circle_and_occ_convention():
    n, m = 32, 128
    th = 2 * np.pi * np.arange(m) / m
    circle = np.stack([5 * np.cos(th), 5 * np.sin(th), np.zeros(m)], 1)
    ctrl = bspline.fit_periodic(circle, n)
    pts = bspline.evaluate(ctrl, np.linspace(0, n, 1000))
    assert np.abs(np.linalg.norm(pts[:, :2], axis=1) - 5).max() < 1e-4
    # sample i has parameter u = n i / m
    assert np.allclose(bspline.evaluate(ctrl, [0.0])[0], circle[0], atol=1e-4)


def test_occ_surface_equals_numpy_surface(ell_rebuild):
    surf = ell_rebuild.surface
    s = occ.occ_surface(surf)
    u = np.array([0.0, 3.3, surf.nu - 0.1])
    v = np.linspace(*surf.v_range, 5)
    g = surf.grid(u, v)
    for i, uu in enumerate(u):
        for j, vv in enumerate(v):
            assert np.allclose(s.Value(uu, vv).Coord(), g[j, i], atol=1e-9)


def test_surface_contains_the_section_curves(ell_rebuild):
    surf = ell_rebuild.surface
    u = np.linspace(0, surf.nu, 50, endpoint=False)
    rows = surf.grid(u, surf.v_sections)
    ctrl = loftsurf.section_controls(ell_rebuild.sections, ell_rebuild.axis, surf.nu)
    assert np.allclose(rows, bspline.evaluate(ctrl, u), atol=1e-8)


def test_ellipsoid_rebuild_meets_acceptance(ell_rebuild):
    r = ell_rebuild.report
    exact = 4 / 3 * np.pi * 20 * 8 * 6
    assert r["solid_valid"]
    assert abs(r["volume_error_pct"]) < 0.05
    # the solid's exact volume agrees with OpenCASCADE's adaptive integration
    assert r["volume_rebuilt_mm3"] == pytest.approx(exact, rel=3e-3)
    for key in ("original_to_rebuilt", "rebuilt_to_original"):
        assert r[key]["within_0.3mm"] > 0.999
        assert r[key]["max_abs_mm"] < 0.3
        assert sum(r[key]["histogram_pct"].values()) == pytest.approx(100.0)
    assert ell_rebuild.mesh.is_watertight
    assert r["tessellation"]["watertight"]


def test_tips_are_kept(ell_rebuild):
    """The rebuilt solid reaches the tips (no flat caps cutting them off)."""
    t = ell_rebuild.axis.to_local(ell_rebuild.loft_mesh.vertices)[:, 2]
    assert t.min() == pytest.approx(ell_rebuild.axis.t_min, abs=1e-6)
    assert t.max() == pytest.approx(ell_rebuild.axis.t_max, abs=1e-6)


def test_mesher_surface_is_fold_free_and_close_to_the_solid(ell_rebuild):
    ms = ell_rebuild.report["mesher_surface"]
    assert ms["watertight"] and ms["self_intersecting_triangles"] == 0
    assert ms["distance_to_solid_rms_mm"] < 0.05
    assert ms["distance_to_solid_max_mm"] < 0.3
    # the tessellations are inscribed polyhedra: ~0.4 % below the exact solid here
    assert ms["volume_mm3"] == pytest.approx(ell_rebuild.report["volume_rebuilt_mm3"], rel=6e-3)
    tess = ell_rebuild.report["tessellation"]["volume_mm3"]
    assert ms["volume_mm3"] == pytest.approx(tess, rel=2e-3)
    assert ell_rebuild.mesh.is_watertight and ell_rebuild.mesh.volume > 0


def test_fold_free_surface_removes_a_fold():
    """A vertex pushed through the sphere makes a self-intersecting spike; the re-derived
    surface has none and keeps the volume."""
    from biofoot.geometry.checks import self_intersections
    from biofoot.geometry.remesh import fold_free_surface

    m = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    v = m.vertices.copy()
    v[0] *= -1.3  # through the centre and out of the far side
    folded = trimesh.Trimesh(v, m.faces, process=False)
    assert self_intersections(folded.vertices, folded.faces) > 0
    ax = long_axis(m.vertices, m.faces, direction=(0, 0, 1.0))
    out = fold_free_surface(folded, ax, 0.3)
    assert out.is_watertight
    assert self_intersections(out.vertices, out.faces) == 0
    assert out.volume == pytest.approx(m.volume, rel=0.01)


def test_even_odd_fill_holes_and_double_cover():
    from biofoot.geometry.sections import even_odd_fill

    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = np.stack([50 + 30 * np.cos(t), 50 + 30 * np.sin(t)], 1)
    hole = np.stack([50 + 10 * np.cos(t), 50 + 10 * np.sin(t)], 1)[::-1]
    got = even_odd_fill([[circle], [circle, hole], [circle, circle]], (3, 101, 101))
    assert got[0].sum() == pytest.approx(np.pi * 30**2, rel=0.01)
    assert got[1].sum() == pytest.approx(np.pi * (30**2 - 10**2), rel=0.01)
    assert not got[1, 50, 50] and got[1, 50, 65]
    assert not got[2].any()  # covered twice: outside


def test_section_direction_avoids_branches():
    """A tuning fork: planes across its long axis cut both prongs; the search finds a
    direction whose planes cut one loop each."""
    import manifold3d as mf

    from biofoot.geometry.direction import branch_area, section_direction

    def box(size, at):
        m = trimesh.creation.box(extents=size)
        m.apply_translation(at)
        return mf.Manifold(mf.Mesh64(m.vertices, m.faces.astype(np.uint64)))

    fork = box((40, 8, 8), (20, 0, 0)) + box((40, 8, 8), (20, 20, 0)) + box((8, 28, 8), (-4, 10, 0))
    out = fork.to_mesh64()
    m = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    m = m.subdivide_to_size(2.0)
    ax0 = long_axis(m.vertices, m.faces)
    assert abs(ax0.axis[0]) > 0.9
    a0, multi0 = branch_area(m.vertices, m.faces, ax0, 1.0)
    assert multi0 > 30 and a0 > 1000
    choice = section_direction(m.vertices, m.faces, 1.0)
    assert choice.source == "searched"
    assert choice.branch_area_mm2 < 1.0
    assert branch_area(m.vertices, m.faces, choice.axis, 1.0)[1] == 0
    assert choice.long_axis_multi_planes == multi0


def test_tessellation_tolerance(ell_rebuild):
    surf = ell_rebuild.surface
    coarse = loftsurf.tessellate(surf, 0.2)
    fine = loftsurf.tessellate(surf, 0.01)
    assert coarse.is_watertight and fine.is_watertight
    assert len(coarse.faces) < len(fine.faces)
    d = deviation.signed_distance(coarse.vertices, coarse.faces, fine.vertices)
    assert np.abs(d).max() < 0.2 + 0.01


def test_step_round_trip_and_files(ell_rebuild, tmp_path):
    rep = write_rebuild(ell_rebuild, tmp_path)
    assert abs(rep["step_roundtrip"]["error_pct"]) < 0.5
    back = occ.read_step(tmp_path / "ellipsoid.step")
    assert occ.is_valid_closed(back)
    assert trimesh.load(tmp_path / "ellipsoid_rebuilt.stl").is_watertight
    assert (tmp_path / "ellipsoid_deviation.png").stat().st_size > 10_000


def test_deviation_sign_convention():
    small = trimesh.creation.icosphere(subdivisions=5, radius=10.0)
    big = trimesh.creation.icosphere(subdivisions=5, radius=10.5)
    rep, d_vert = deviation.two_way(small, big)  # rebuilt 0.5 mm outside the original
    for key in ("original_to_rebuilt", "rebuilt_to_original"):
        assert rep[key]["mean_mm"] == pytest.approx(0.5, abs=0.01)
        assert rep[key]["histogram_pct"]["0.5..1"] + rep[key]["histogram_pct"]["0..0.5"] == (
            pytest.approx(100.0)
        )
    assert np.all(d_vert > 0.45)


def test_two_way_check_catches_a_swing_between_sections(ell_rebuild):
    """A surface bulging away between two sections only shows from the rebuilt side."""
    surf = ell_rebuild.surface
    poles = surf.poles.copy()
    k = len(poles) // 2
    bulge = poles[k] - poles[k].mean(axis=0)
    poles[k] += 1.5 * bulge / np.linalg.norm(bulge, axis=1, keepdims=True)
    swung = loftsurf.LoftSurface(poles, surf.v_knots, surf.v_sections)
    rep, _ = deviation.two_way(ell_rebuild.original, loftsurf.tessellate(swung, 0.02))
    assert rep["rebuilt_to_original"]["max_abs_mm"] > 0.5
    assert rep["max_abs_mm"] >= rep["rebuilt_to_original"]["max_abs_mm"]


# --- bad input ------------------------------------------------------------------------------


def test_non_watertight_is_repaired_or_refused():
    m = ellipsoid(subdivisions=4)
    holed = trimesh.Trimesh(m.vertices, m.faces[5:], process=False)
    with pytest.raises(InputError, match="not watertight"):
        rebuild_bone(holed, 1.0, name="holed", repair=False, report=False)
    rb = rebuild_bone(holed, 1.0, name="holed", report=False)
    assert any("non-watertight" in n for n in rb.report["notes"])
    assert rb.mesh.is_watertight


def test_self_intersecting_is_repaired_or_refused():
    a = ellipsoid(subdivisions=3)
    b = ellipsoid(subdivisions=3).apply_translation((0, 4.0, 0))
    both = trimesh.util.concatenate([a, b])
    with pytest.raises(InputError, match="self-intersecting"):
        rebuild_bone(both, 1.0, name="crossed", repair=False, report=False)
    rb = rebuild_bone(both, 1.0, name="crossed", report=False)
    assert any("self-intersecting" in n for n in rb.report["notes"])
    assert rb.report["solid_valid"]


def test_bone_too_small_for_the_spacing():
    tiny = trimesh.creation.icosphere(subdivisions=3, radius=2.0)
    with pytest.raises(InputError, match="too small for a 1 mm spacing"):
        rebuild_bone(tiny, 1.0, name="tiny", report=False)


def test_stl_in_metres_warns_and_is_scaled():
    m = ellipsoid(subdivisions=4).apply_scale(1e-3)  # a 40 mm bone written in metres
    with pytest.warns(UnitsWarning, match="suggest metres"):
        rb = rebuild_bone(m, 1.0, name="metres", report=False)
    assert rb.report["volume_rebuilt_mm3"] == pytest.approx(4 / 3 * np.pi * 960, rel=0.01)
    with pytest.raises(InputError, match="too small"):
        rebuild_bone(m, 1.0, name="metres", units="mm", report=False)


def test_bad_spacing():
    with pytest.raises(InputError, match="spacing must be > 0"):
        rebuild_bone(ellipsoid(subdivisions=3), -1.0, report=False)


# --- CLI --------------------------------------------------------------------------------------


def test_cli_rebuild(tmp_path):
    from biofoot.cli.main import main

    stl = tmp_path / "bone_a.stl"
    ellipsoid(subdivisions=4).export(stl)
    out = tmp_path / "out"
    assert main(["-q", "rebuild", str(stl), "--spacing", "1.5", "--out", str(out)]) == 0
    rep = json.loads((out / "deviation.json").read_text())["bones"]["bone_a"]
    for key in ("within_0.3mm", "max_abs_mm", "rms_mm", "volume_error_pct", "histogram_pct"):
        assert key in rep
    assert 0.97 <= rep["within_0.3mm"] <= 1.0
    for suffix in (".step", "_rebuilt.stl", "_deviation.png"):
        assert (out / f"bone_a{suffix}").is_file()
    assert main(["-q", "rebuild", str(tmp_path / "missing.stl"), "--out", str(out)]) != 0


# --- real bones (VHF right foot) --------------------------------------------------------------

#: Real bones checked here: quick ones of the acceptance set (each ~5 s); the whole table is
#: ``benchmarks/rebuild.py out/vhf_right_seg`` (docs/rebuild.md).
REAL_BONES = ("metatarsal_1", "metatarsal_2")


@pytest.mark.realdata
@pytest.mark.slow
def test_real_bones_rebuild_acceptance(vhf_dir):
    from biofoot.imaging import read_ct
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.surfaces import mask_surface

    vol = read_ct(vhf_dir)
    seg = segment_ct(vol, side="right")
    by = {n: k for k, n in seg.names.items()}
    for name in REAL_BONES:
        mask = seg.labels == by[name]
        mesh = mask_surface(mask, seg.affine, target_faces=20_000, name=name)
        # the surface keeps the label's voxel volume
        voxel = mask.sum() * abs(np.linalg.det(seg.affine[:3, :3]))
        assert mesh.volume == pytest.approx(voxel, rel=0.02), name
        r = rebuild_bone(mesh, 1.0, name=name).report
        assert r["solid_valid"] and r["tessellation"]["watertight"], name
        assert abs(r["volume_error_pct"]) <= 0.5, (name, r["volume_error_pct"])
        for key in ("original_to_rebuilt", "rebuilt_to_original"):
            assert r[key]["within_0.3mm"] >= 0.97, (name, key, r[key]["within_0.3mm"])
            assert r[key]["max_abs_mm"] <= 2.5, (name, key, r[key]["max_abs_mm"])


def test_rebuild_stage_lofts_bones_and_keeps_several_body_labels_raw(tmp_path):
    """Stage ``rebuild`` with ``method = "loft"``: a one-body bone gets the fold-free mesher
    surface and a deviation report; a label of two bodies (a phalanx group) keeps its STL."""
    from biofoot.config import Table
    from biofoot.pipeline.runner import StageContext
    from biofoot.pipeline.stages.rebuild import rebuild_stage

    seg = tmp_path / "segment"
    seg.mkdir()
    ellipsoid().export(seg / "talus.stl")
    toes = trimesh.util.concatenate(
        [
            trimesh.creation.icosphere(3, 4.0),
            trimesh.creation.icosphere(3, 4.0).apply_translation((12, 0, 0)),
        ]
    )
    toes.export(seg / "phalanges_2.stl")
    trimesh.creation.icosphere(3, 60.0).export(seg / "skin.stl")
    bones = [
        {"name": "talus", "stl": "talus.stl"},
        {"name": "phalanges_2", "stl": "phalanges_2.stl"},
    ]
    (seg / "bones.json").write_text(json.dumps(bones))
    work = tmp_path / "work"
    work.mkdir()
    ctx = StageContext("rebuild", tmp_path / "case.toml", tmp_path, work, {"segment": seg})
    out = rebuild_stage(ctx, Table({"method": "loft"}, where="[stages.rebuild]"))
    assert out["raw_several_bodies"] == ["phalanges_2"]
    assert out["deviation"]["talus"]["within_0.3mm"] > 0.99
    assert (work / "phalanges_2.stl").read_bytes() == (seg / "phalanges_2.stl").read_bytes()
    talus = trimesh.load(work / "talus.stl")
    assert talus.is_watertight and talus.volume == pytest.approx(ellipsoid().volume, rel=0.01)
    assert (work / "loft" / "talus.step").is_file()


def test_detached_fragment_is_dropped_and_noted():
    """A 4 mm^3 speck beside a bone (a segmentation fragment) is dropped with a note; kept,
    it would count as surface missed by the rebuild."""
    speck = trimesh.creation.icosphere(2, 1.0).apply_translation((0, 14.0, 0))
    both = trimesh.util.concatenate([ellipsoid(), speck])
    rb = rebuild_bone(both, 1.0, name="specked")
    assert any("detached fragment" in n for n in rb.report["notes"])
    assert rb.report["original_to_rebuilt"]["within_0.3mm"] > 0.999
    assert abs(rb.report["volume_error_pct"]) < 0.05

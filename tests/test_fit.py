"""biofoot.fit: sections on analytic solids, alignment re-pose robustness, synthetic lasts,
comfort ranking, CLI outputs, database and bad input."""

from __future__ import annotations

import csv
import json
import warnings

import numpy as np
import pytest
import trimesh
from scipy import integrate
from scipy.special import ellipe

from biofoot.errors import InputError
from biofoot.fit import database as fdb
from biofoot.fit.comfort import comfort, load_params
from biofoot.fit.io import UnitsWarning, from_arrays, read_model
from biofoot.fit.landmarks import oblique_girth
from biofoot.fit.measure import measure
from biofoot.fit.sections import sections
from biofoot.fit.synthetic import offset_last, phantom_skin, random_pose, repose

DIMS = (
    "foot_length",
    "ball_of_foot_length",
    "foot_breadth",
    "heel_breadth",
    "ball_girth",
    "instep_girth",
    "short_heel_girth",
)


def ellipse_perimeter(a: float, b: float) -> float:
    a, b = max(a, b), min(a, b)
    return 4 * a * ellipe(1 - (b / a) ** 2)


def elliptic_cylinder(a: float, b: float, length: float = 200.0, n: int = 720):
    """Along x, semi-axes a (y) and b (z)."""
    m = trimesh.creation.cylinder(radius=1.0, height=length, sections=n)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    m.apply_scale([1.0, a, b])
    return m


@pytest.fixture(scope="module")
def skin():
    return phantom_skin(4.0)


@pytest.fixture(scope="module")
def foot(skin):
    return measure(from_arrays(skin.vertices, skin.faces, name="phantom"), side="right")


@pytest.mark.parametrize("a,b", [(40.0, 25.0), (30.0, 30.0)])
def test_sections_elliptic_cylinder(a, b):
    m = elliptic_cylinder(a, b)
    secs = sections(
        m.vertices, m.faces, np.zeros(3), (1, 0, 0), np.linspace(-80, 80, 5), e1=(0, 1, 0)
    )
    for s in secs:
        assert s.area == pytest.approx(np.pi * a * b, rel=5e-3)
        assert s.girth == pytest.approx(ellipse_perimeter(a, b), rel=5e-3)
        assert s.hull_girth == pytest.approx(s.girth, rel=1e-9)
        assert (s.width, s.height) == pytest.approx((2 * a, 2 * b), rel=5e-3)
        assert not s.gap


def test_sections_cone():
    r0, h = 40.0, 120.0
    m = trimesh.creation.cone(radius=r0, height=h, sections=720)  # apex at z = h
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # z -> x
    xs = np.array([20.0, 60.0, 100.0])
    for s, x in zip(sections(m.vertices, m.faces, np.zeros(3), (1, 0, 0), xs), xs, strict=True):
        r = r0 * (1 - x / h)
        assert s.area == pytest.approx(np.pi * r * r, rel=5e-3)
        assert s.girth == pytest.approx(2 * np.pi * r, rel=5e-3)


def _torus_truth(big: float, small: float, c: float) -> tuple[float, float]:
    """Area and perimeter of one loop of the torus section x = c (axis z), by quadrature."""

    def y(phi):
        return np.sqrt((big + small * np.cos(phi)) ** 2 - c * c)

    def dy(phi):
        return -(big + small * np.cos(phi)) * small * np.sin(phi) / y(phi)

    area = integrate.quad(lambda p: y(p) * small * np.cos(p), 0, 2 * np.pi, epsabs=1e-10)[0]
    per = integrate.quad(lambda p: np.hypot(dy(p), small * np.cos(p)), 0, 2 * np.pi, epsabs=1e-10)[
        0
    ]
    return abs(area), per


@pytest.mark.parametrize("c", [0.0, 45.0, -70.0])
def test_sections_torus(c):
    big, small = 100.0, 20.0
    m = trimesh.creation.torus(
        major_radius=big, minor_radius=small, major_sections=240, minor_sections=120
    )
    s = sections(m.vertices, m.faces, np.zeros(3), (1, 0, 0), [c], e1=(0, 1, 0))[0]
    area, per = _torus_truth(big, small, c)
    assert len(s.loops) == 2
    assert s.area == pytest.approx(2 * area, rel=5e-3)
    assert s.girth == pytest.approx(2 * per, rel=5e-3)


def test_oblique_ball_girth_known():
    a, b = 45.0, 30.0
    m = elliptic_cylinder(a, b, n=1440)
    p1, p5 = np.array([15.0, 40.0, 5.0]), np.array([-5.0, -40.0, 2.0])
    theta = np.arctan2(20.0, 80.0)  # the plane's angle to the y axis in plan view
    s = oblique_girth(m.vertices, m.faces, p1, p5)
    assert s.girth == pytest.approx(ellipse_perimeter(a / np.cos(theta), b), rel=5e-3)
    transverse = ellipse_perimeter(a, b)
    assert s.girth > transverse * 1.01  # oblique, not a transverse section


def _frame_error(ref, other, rot, shift):
    ra = ref.frame.matrix[:3, :3]
    rb = other.frame.matrix[:3, :3] @ rot
    ang = np.degrees(np.arccos(np.clip((np.trace(ra.T @ rb) - 1) / 2, -1, 1)))
    oa = np.linalg.inv(ref.frame.matrix)[:3, 3]
    return ang, float(np.linalg.norm(other.frame.apply((oa @ rot.T + shift)[None])[0]))


def _check_repose(mesh, side, seeds, subdivide=True):
    """Frame within 0.5 deg / 0.5 mm (asserted); returns the dimensions off by > 0.5 mm."""
    bad: dict = {}
    ref = measure(from_arrays(mesh.vertices, mesh.faces), side=side)
    for seed in seeds:
        rot, shift = random_pose(np.random.default_rng(seed))
        r = repose(mesh, rot, shift, noise=0.2, seed=seed, subdivide=subdivide)
        other = measure(from_arrays(r.vertices, r.faces), side=side)
        ang, off = _frame_error(ref, other, rot, shift)
        errs = {k: round(abs(other.dimensions[k] - ref.dimensions[k]), 3) for k in DIMS}
        print(f"seed {seed}: {ang:.3f} deg, origin {off:.3f} mm, dimension errors {errs}")
        assert ang < 0.5 and off < 0.5, (seed, ang, off)
        bad.update({f"{k} (seed {seed})": v for k, v in errs.items() if v > 0.5})
    return bad


# poses 0, 1, 2 on the phantom and on FIND in the default suite; all three models over 5 poses
# in the heavy test and in benchmarks/fit_repose.py (docs/fit.md)
TEST_SEEDS = (0, 1, 2)


def test_repose_phantom():
    # 3 mm marching cubes, remeshed by midpoint subdivision + relaxation (4 times the faces);
    # relaxation alone leaves the 0.2 mm noise on the coarse mesh, where it averages less
    assert not _check_repose(phantom_skin(3.0), "right", TEST_SEEDS)


def _find_mesh(shared_data):
    m = trimesh.load(shared_data / "surfaces/find-template/template.obj", force="mesh")
    # the 2,000-face template is a coarse polyhedron: remeshing it changes its shape by more
    # than 0.5 mm, so it is made smooth first (two loop subdivisions, 32,000 faces)
    v, f = trimesh.remesh.subdivide_loop(m.vertices * 1000.0, m.faces, iterations=2)
    return trimesh.Trimesh(v, f)


@pytest.mark.realdata
def test_repose_find(shared_data):
    assert not _check_repose(_find_mesh(shared_data), "right", TEST_SEEDS, subdivide=False)


@pytest.mark.realdata
@pytest.mark.heavy
def test_repose_all_models_five_poses(shared_data, vhf_dir):
    seeds = range(5)
    bad = _check_repose(phantom_skin(3.0), "right", seeds)
    bad |= _check_repose(_find_mesh(shared_data), "right", seeds, subdivide=False)
    bad |= _check_repose(_vhf_skin(vhf_dir), None, seeds, subdivide=False)
    assert not bad, bad


LAST_CASES = {  # name: (toe allowance, ball girth change), mm
    "ideal": (16.0, -0.7),
    "loose6": (16.0, 6.0),
    "loose12": (16.0, 12.0),
    "long30": (30.0, -0.7),
}


@pytest.fixture(scope="module")
def lasts(foot):
    aligned = trimesh.Trimesh(foot.vertices, foot.faces)
    out = {}
    for name, (toe, girth) in LAST_CASES.items():
        last = offset_last(
            aligned, toe_allowance=toe, girth_change=girth, ball_x=foot.landmarks["mt1"][0]
        )
        out[name] = measure(
            from_arrays(last.vertices, last.faces, name=name),
            kind="last",
            side="right",
            check_kind=False,
        )
    return out


def test_synthetic_lasts_recovered_and_ranked(foot, lasts):
    params = load_params()
    idx = {}
    for name, (toe, girth) in LAST_CASES.items():
        lm = lasts[name]
        dl = lm.dimensions["foot_length"] - foot.dimensions["foot_length"]
        dg = lm.dimensions["ball_girth"] - foot.dimensions["ball_girth"]
        assert dl == pytest.approx(toe, abs=0.5), name
        assert dg == pytest.approx(girth, abs=0.5), name
        idx[name] = comfort(foot, lm, params)["index"]
    assert idx["ideal"] > idx["loose6"] > idx["loose12"]
    assert idx["ideal"] > idx["long30"]
    assert 0 <= min(idx.values()) and max(idx.values()) <= 100


def test_cli_measure_outputs(skin, tmp_path):
    from biofoot.cli.main import main

    src = tmp_path / "phantom_foot.stl"
    skin.export(src)
    before = src.read_bytes()
    out = tmp_path / "m"
    assert main(["fit", "measure", str(src), "--out", str(out), "--side", "right", "-q"]) == 0
    data = json.loads((out / "measures.json").read_text())
    assert data["units"] == "mm" and data["side"] == "right"
    assert 240 < data["dimensions_mm"]["foot_length"] < 255
    assert set(data["landmarks_mm"]) >= {"pternion", "toe_tip", "mt1", "mt5", "instep"}
    with (out / "sections.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:6] == [
        "section",
        "distance_mm",
        "area_mm2",
        "girth_mm",
        "hull_girth_mm",
        "width_mm",
    ]
    assert float(rows[1]["distance_mm"]) - float(rows[0]["distance_mm"]) == pytest.approx(5.0)
    assert (out / "measures.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert src.read_bytes() == before


def test_left_foot_mirrored(skin):
    mirrored = skin.vertices * [1.0, -1.0, 1.0]
    m = measure(from_arrays(mirrored, skin.faces[:, ::-1]), side="left")
    assert m.frame.mirrored and np.linalg.det(m.frame.matrix[:3, :3]) < 0
    assert any("mirrored" in n for n in m.notes)


def test_rhino_3dm_round_trip(skin, tmp_path):
    rhino3dm = pytest.importorskip("rhino3dm")
    f3 = rhino3dm.File3dm()
    f3.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Meters
    mesh = rhino3dm.Mesh()
    for p in skin.vertices / 1000.0:
        mesh.Vertices.Add(*p)
    for a, b, c in skin.faces:
        mesh.Faces.AddFace(int(a), int(b), int(c))
    f3.Objects.AddMesh(mesh)
    path = tmp_path / "foot.3dm"
    assert f3.Write(str(path), 7)
    m = read_model(path)
    assert np.abs(m.vertices - skin.vertices).max() < 1e-3
    assert any("Meters" in n for n in m.notes)


def test_units_converted_or_refused(skin):
    with pytest.warns(UnitsWarning, match="suggests m"):
        m = from_arrays(skin.vertices / 1000.0, skin.faces)
    assert np.ptp(m.vertices[:, 0]) == pytest.approx(np.ptp(skin.vertices[:, 0]))
    with pytest.raises(InputError, match="not a foot or last in mm"):
        from_arrays(skin.vertices / 25.4, skin.faces, units="mm")


def test_mixed_units_refused(skin):
    v = np.vstack([skin.vertices, skin.vertices / 1000.0 + 400.0])
    f = np.vstack([skin.faces, skin.faces + len(skin.vertices)])
    with pytest.raises(InputError, match="mixed units"):
        from_arrays(v, f)


def test_last_given_as_foot_refused(skin):
    low = skin.vertices * [1.0, 1.0, 0.6]  # a last-like block: no ankle above the instep
    with pytest.raises(InputError, match="shape is a last"):
        measure(from_arrays(low, skin.faces), side="right")


def test_no_closed_section_refused(skin):
    c = skin.triangles_center
    keep = np.abs(c[:, 1] - 1.0) > 2.5  # a slit all round the median plane: every section open
    with pytest.raises(InputError, match="no closed section"):
        measure(from_arrays(skin.vertices, skin.faces[keep]), side="right")


def test_not_a_biofoot_database(tmp_path):
    import sqlite3

    text = tmp_path / "notes.sqlite"
    text.write_text("hello")
    with pytest.raises(InputError, match="not a biofoot database"):
        fdb.open_db(text)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as c:
        c.execute("create table patients (id integer)")
    with pytest.raises(InputError, match="not a biofoot database"):
        fdb.open_db(other)


def test_database_queries(foot, lasts, tmp_path):
    import dataclasses

    db = fdb.open_db(tmp_path / "fit.sqlite")
    _, added = fdb.add(db, foot, subject="s1", sex="female", group="clinic", visit="2025-01-01")
    assert added
    assert fdb.add(db, foot, subject="s1")[1] is False  # same hash: not stored twice
    # a later visit: the same foot 2 % broader (swollen), stored under another file hash
    dims = dict(foot.dimensions, foot_breadth=1.02 * foot.dimensions["foot_breadth"])
    later = dataclasses.replace(foot, name="visit2", sha256="0" * 64, dimensions=dims)
    fdb.add(db, later, subject="s1", visit="2025-06-01")
    for name in ("long30", "ideal"):
        fdb.add(db, lasts[name], size=name)
    assert [r["name"] for r in fdb.closest_lasts(db, foot.dimensions)] == ["ideal", "long30"]
    assert len(fdb.list_scans(db)) == 4
    hist = fdb.history(db, "s1", "right", "foot_breadth")
    assert [h[0] for h in hist] == ["2025-01-01", "2025-06-01"]
    assert hist[1][1] - hist[0][1] == pytest.approx(0.02 * foot.dimensions["foot_breadth"], abs=0.5)
    assert len(fdb.group_dimensions(db, "clinic")) == 2
    out = fdb.export_csv(db, tmp_path / "all.csv")
    assert len(out.read_text().splitlines()) == 5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fdb.open_db(tmp_path / "fit.sqlite")  # reopens cleanly


ANSUR_MEASURES = {  # ANSUR II column -> our dimension
    "footlength": "foot_length",
    "footbreadthhorizontal": "foot_breadth",
    "balloffootcircumference": "ball_girth",
    "balloffootlength": "ball_of_foot_length",
    "heelbreadth": "heel_breadth",
    "anklecircumference": "ankle_girth",
}


def _ansur(shared_data, sex="female"):
    with (shared_data / "anthropometry/ansur2_foot_summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {r["measure"]: r for r in rows if r["sex"] == sex}


def _vhf_skin(vhf_dir):
    """The VHF right skin from ``biofoot segment`` (cached: the segmentation takes minutes)."""
    import os
    import tempfile
    from pathlib import Path

    cache = Path(
        os.environ.get("BIOFOOT_TEST_CACHE", Path(tempfile.gettempdir()) / "biofoot-test-cache")
    )
    skin = cache / "vhf_right_skin.stl"
    if not skin.is_file():
        from biofoot.cli.main import main

        out = cache / "vhf_right_segment"
        assert (
            main(
                [
                    "segment",
                    str(vhf_dir),
                    "--side",
                    "right",
                    "--out",
                    str(out),
                    "--no-figures",
                    "-q",
                ]
            )
            == 0
        )
        (out / "skin.stl").replace(skin)
    return trimesh.load(skin)


@pytest.mark.realdata
@pytest.mark.slow
def test_vhf_skin_side_and_ansur(vhf_dir, shared_data):
    # its re-pose robustness: test_repose_all_models_five_poses (heavy) and the benchmark
    skin = _vhf_skin(vhf_dir)
    ref = measure(from_arrays(skin.vertices, skin.faces, name="vhf"))
    assert ref.frame.side == "right"  # detected
    ansur = _ansur(shared_data)
    for col, dim in ANSUR_MEASURES.items():
        mean, sd = float(ansur[col]["mean"]), float(ansur[col]["sd"])
        assert abs(ref.dimensions[dim] - mean) < 3 * sd, (dim, ref.dimensions[dim], mean, sd)


@pytest.mark.realdata
def test_find_template_inside_ansur(shared_data):
    ansur = _ansur(shared_data)
    m = trimesh.load(shared_data / "surfaces/find-template/template.obj", force="mesh")
    v, f = trimesh.remesh.subdivide_loop(m.vertices, m.faces, iterations=1)
    first = measure(from_arrays(v * 1000.0, f), side="right")
    scale = float(ansur["footlength"]["mean"]) / first.dimensions["foot_length"]
    scaled = measure(from_arrays(v * 1000.0 * scale, f), side="right")
    assert scaled.dimensions["foot_length"] == pytest.approx(
        float(ansur["footlength"]["mean"]), abs=1.0
    )
    outside = set()
    for col, dim in ANSUR_MEASURES.items():
        mean, sd = float(ansur[col]["mean"]), float(ansur[col]["sd"])
        if abs(scaled.dimensions[dim] - mean) >= 3 * sd:
            outside.add(dim)
    # open points (docs/fit.md): the template's forefoot is widest at 0.62 of its length (ANSUR
    # ball-of-foot length is 0.74) and its leg, cut 140 mm up, is thin (ankle girth 145 mm)
    assert outside <= {"ball_of_foot_length", "ankle_girth"}, outside


def test_step_model_read(tmp_path):
    import build123d as bd

    path = tmp_path / "block.step"
    bd.export_step(bd.Box(250.0, 90.0, 100.0), str(path))
    m = read_model(path)
    assert np.ptp(m.vertices, axis=0) == pytest.approx([250.0, 90.0, 100.0], abs=1e-3)
    assert any("tessellated" in n for n in m.notes)


def test_cli_fit_ranking(foot, lasts, skin, tmp_path):
    from biofoot.cli.main import main

    src = tmp_path / "foot.stl"
    skin.export(src)
    files = []
    for name in ("long30", "ideal"):
        path = tmp_path / f"{name}.stl"
        trimesh.Trimesh(lasts[name].vertices, lasts[name].faces).export(path)
        files.append(str(path))
    out = tmp_path / "fit"
    args = ["fit", str(src), *files, "--out", str(out), "--side", "right", "--no-shape-check"]
    assert main([*args, "-q"]) == 0
    data = json.loads((out / "fit.json").read_text())
    assert [r["name"] for r in data["ranking"]] == ["ideal", "long30"]
    terms = data["lasts"][0]["terms"]
    assert {"length", "ball_girth", "zone_ball", "zone_toe_box"} <= set(terms)
    assert (out / "overlay_ideal.png").is_file() and (out / "profiles_long30.png").is_file()


def test_mls_smooth_keeps_surface_removes_noise():
    from biofoot.fit.smooth import mls_smooth

    sphere = trimesh.creation.icosphere(4, radius=15.0)  # 2,562 vertices, 1.1 mm^2 each
    clean = mls_smooth(sphere.vertices, sphere.faces)
    assert np.abs(np.linalg.norm(clean, axis=1) - 15.0).max() < 0.01  # a quadric holds a sphere
    rng = np.random.default_rng(0)
    r = 15.0 + rng.normal(0.0, 0.2, len(sphere.vertices))
    noisy = sphere.vertices / 15.0 * r[:, None]
    err = np.linalg.norm(mls_smooth(noisy, sphere.faces), axis=1) - 15.0
    assert np.std(err) < 0.08 and abs(np.mean(err)) < 0.02  # 0.2 mm of noise: ~0.045 left

"""``biofoot validate``: the closed loop with exact truth (the small foot solved, its skin
scanned by the virtual FPP scanner before and after loading), a wrong model detected, partial
scans, scans in other units, of the other foot, without overlap; the measured displacement field
(non-rigid registration) on a known smooth field.

Scanner noise: the virtual scanner's reconstruction error (|reconstructed - true point|, RMS)
with 1 grey level camera noise, 8 bits, gamma 2.4, thesis fringes (1/3/9/36/72, 4 steps).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from biofoot.errors import InputError
from biofoot.validate import read_skin, validate
from biofoot.validate.register import read_scan
from biofoot.validate.synthetic import VIEWS, scan_skin

#: The scanner frame: x_model = R x_scan + t (a rigid motion the registration must undo).
EULER_DEG, SHIFT_MM = (8.0, -5.0, 12.0), np.array([30.0, -20.0, 15.0])
#: Allowed FE-vs-scan error beyond the scanner's own noise (issue 17), mm RMS.
MARGIN_MM = 0.1


def _frame():
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", EULER_DEG, degrees=True).as_matrix(), SHIFT_MM


def _write_points(points):
    R, t = _frame()
    return (points - t) @ R  # model -> scanner frame


def _write(path, points, scale=1.0, mirror=False):
    import trimesh

    p = _write_points(points)
    if mirror:
        p = p * np.array([-1.0, 1.0, 1.0])
    trimesh.PointCloud(p * scale).export(path)
    return path


@pytest.fixture(scope="module")
def foot(small_foot):
    return small_foot / "solve" / "result.vtu", small_foot / "mesh" / "model.json"


@pytest.fixture(scope="module")
def scans(foot, tmp_path_factory):
    skin = read_skin(*foot)
    frame = (skin.up, skin.forward, skin.medial)
    su = scan_skin(skin.vertices, skin.faces, *frame, views="full")
    sl = scan_skin(skin.deformed, skin.faces, *frame, views="top", seed=100)
    # the field test's target: the skin moved by a known field, scanned from the top views
    sk = scan_skin(
        skin.vertices + known_field(skin, skin.vertices), skin.faces, *frame, views="top", seed=300
    )
    d = tmp_path_factory.mktemp("scans")
    return {
        "unloaded": su,
        "loaded": sl,
        "unloaded_top": su.subset(len(VIEWS["top"])),  # = a scan from the "top" views
        "known_field": sk,
        "u_ply": _write(d / "unloaded.ply", su.points),
        "l_ply": _write(d / "loaded.ply", sl.points),
        "dir": d,
        "skin": skin,
    }


def test_closed_loop_recovers_the_fe_displacement(foot, scans, tmp_path):
    s = validate(*foot, unloaded=scans["u_ply"], loaded=scans["l_ply"], out=tmp_path)
    noise = scans["loaded"].error_rms
    print(f"scanner noise (RMS |reconstructed - true|): {noise:.4f} mm")
    # the unloaded registration undoes the scanner frame
    R, t = _frame()
    reg = s["unloaded"]["registration"]
    ang = np.degrees(np.arccos(np.clip((np.trace(np.array(reg["R"]).T @ R) - 1) / 2, -1, 1)))
    assert ang < 0.01 and np.linalg.norm(np.array(reg["t_mm"]) - t) < 0.02, (ang, reg["t_mm"])
    assert not reg["mirrored"] and s["unloaded"]["unit"] == "mm"
    err = s["loaded"]["distance"]["all"]["rms_mm"]
    print(f"loaded scan vs FE-deformed skin: {err:.4f} mm RMS")
    assert err <= noise + MARGIN_MM
    for zone in ("heel", "midfoot", "forefoot", "dorsum", "malleoli"):
        assert s["loaded"]["distance"][zone]["rms_mm"] <= noise + MARGIN_MM, zone
    nd = s["normal_displacement"]["zones"]
    print("normal displacement, measured vs FE:", json.dumps(nd))
    assert nd["all"]["correlation"] > 0.9
    assert nd["all"]["rms_difference_mm"] < 0.35 * nd["all"]["rms_fe_mm"]
    # the measured vector field (non-rigid registration unloaded -> loaded scan) against the
    # FE displacement at the skin vertices seen by both scans
    dz = s["displacement"]["zones"]
    print("displacement field, measured vs FE:", json.dumps(dz))
    assert dz["all"]["n"] > 500
    assert dz["all"]["rms_difference_mm"] < 0.2 * dz["all"]["rms_fe_mm"]  # 0.92 of 5.41 mm
    assert dz["all"]["correlation"] > 0.97  # 0.984
    for zone in ("heel", "midfoot", "forefoot", "dorsum", "leg"):
        assert dz[zone]["correlation"] > 0.9, zone
    for f in ("validate.json", "validate.vtu", "validate.html", "loaded_distance.png"):
        assert (tmp_path / f).stat().st_size > 1000, f
    import meshio

    m = meshio.read(tmp_path / "validate.vtu")
    assert m.point_data["loaded_distance"].shape == (len(scans["skin"].vertices),)
    scans["right"] = s


@pytest.mark.heavy
def test_wrong_model_is_detected(foot, scans, sweep_3x3, tmp_path):
    _, out, _ = sweep_3x3
    run = json.loads((out / "runs" / "run_005" / "run.json").read_text())
    assert run["values"] == {"insole_E_MPa": 0.3, "soft_tissue_E_MPa": 0.9}  # soft tissue x2
    wrong = validate(
        out / "runs" / "run_005" / "solve" / "result.vtu",
        foot[1],
        unloaded=scans["u_ply"],
        loaded=scans["l_ply"],
        field=False,
    )
    right = scans.get("right") or validate(
        *foot, unloaded=scans["u_ply"], loaded=scans["l_ply"], field=False
    )
    e_right = right["loaded"]["distance"]["all"]["rms_mm"]
    e_wrong = wrong["loaded"]["distance"]["all"]["rms_mm"]
    print(f"loaded distance RMS: right model {e_right:.3f} mm, soft tissue x2 {e_wrong:.3f} mm")
    assert e_wrong > 10 * e_right  # measured 0.867 vs 0.030 mm (x 28)
    n_right = right["normal_displacement"]["zones"]["all"]["rms_difference_mm"]
    n_wrong = wrong["normal_displacement"]["zones"]["all"]["rms_difference_mm"]
    assert n_wrong > 1.4 * n_right  # measured 1.15 vs 0.72 mm


def test_partial_scans_dorsum_and_sides(foot, scans, tmp_path):
    p = _write(tmp_path / "u_top.ply", scans["unloaded_top"].points)
    s = validate(*foot, unloaded=p, loaded=scans["l_ply"], field=False)
    assert s["unloaded"]["skin_covered"] < 0.8  # no sole
    err = s["loaded"]["distance"]["all"]["rms_mm"]
    print(f"partial scans: loaded vs deformed skin {err:.4f} mm RMS")
    assert err <= scans["loaded"].error_rms + MARGIN_MM


def test_other_units_other_foot_no_overlap(foot, scans, tmp_path):
    su = scans["unloaded"].points[::8]  # a real scan, fewer points: the checks stay, faster
    s = validate(*foot, unloaded=_write(tmp_path / "m.ply", su, scale=1e-3))
    assert s["unloaded"]["unit"] == "m"
    assert s["unloaded"]["distance"]["all"]["rms_mm"] < 0.1
    # the unit alone (what `validate` reads first; the registration is the same as in m)
    cm = read_scan(_write(tmp_path / "cm.stl.ply", su, scale=0.1), scans["skin"].vertices)
    assert cm.unit == "cm" and np.allclose(cm.points, _write_points(su), atol=1e-4)
    s = validate(*foot, unloaded=_write(tmp_path / "mirror.ply", su, mirror=True))
    assert s["unloaded"]["registration"]["mirrored"]
    assert s["unloaded"]["distance"]["all"]["rms_mm"] < 0.1
    # a ball of the foot's size: registers to nothing
    rng = np.random.default_rng(0)
    v = rng.normal(size=(200, 3))  # few points: k-d tree queries from inside the foot are slow
    ball = 60.0 * v / np.linalg.norm(v, axis=1, keepdims=True) + scans["skin"].vertices.mean(0)
    ball = np.vstack([ball, ball * [1, 1, 0.5]])
    with pytest.raises(InputError, match=r"too little overlap to register: \d+% of the scan"):
        validate(*foot, unloaded=_write(tmp_path / "ball.ply", ball))
    with pytest.raises(InputError, match=r"matches the model skin .* in no unit"):
        validate(*foot, unloaded=_write(tmp_path / "huge.ply", su, scale=300.0))


def known_field(skin, x):
    """A smooth displacement (n, 3) mm at points x: a translation (1.2 mm forward, 0.8 mm
    lateral, 1.5 mm down), a vertical squash of 1.5 % about the skin's centre and a medial bulge
    of 2 mm (Gaussian, 40 mm wide) over the midfoot."""
    r = x - skin.vertices.mean(axis=0)
    u = 1.2 * skin.forward - 0.8 * skin.medial - 1.5 * skin.up
    u = u[None] - (0.015 * (r @ skin.up))[:, None] * skin.up[None]
    s, m = r @ skin.forward, r @ skin.medial
    bump = 2.0 * np.exp(-((s - 40.0) ** 2 + m**2) / (2 * 40.0**2))
    return u + bump[:, None] * skin.medial[None]


def test_measured_field_recovers_a_known_smooth_field(scans):
    """Non-rigid registration of the full unloaded scan onto a partial scan (dorsum and sides,
    no sole; its own sampling and noise) of the skin moved by a known smooth field."""
    from scipy.spatial import cKDTree

    from biofoot.validate.nonrigid import nonrigid_field

    skin, src, dst = scans["skin"], scans["unloaded"], scans["known_field"]
    moved = dst.points
    f = nonrigid_field(src.points, moved)
    truth = known_field(skin, skin.vertices)
    d_src, _ = cKDTree(src.points).query(skin.vertices)
    d_dst, _ = cKDTree(moved).query(skin.vertices + truth)
    seen = (d_src < 3.0) & (d_dst < 3.0)
    err = np.linalg.norm(f(skin.vertices[seen]) - truth[seen], axis=1)
    rms = float(np.sqrt(np.mean(err**2)))
    size = float(np.sqrt(np.mean((truth[seen] ** 2).sum(1))))
    corr = float(np.corrcoef(f(skin.vertices[seen]).ravel(), truth[seen].ravel())[0, 1])
    noise = dst.error_rms
    print(
        f"known field ({size:.2f} mm RMS, {seen.sum()} vertices seen by both): "
        f"{rms:.3f} mm RMS vector error (max {err.max():.3f}), correlation {corr:.4f}, "
        f"scanner noise {noise:.4f} mm, fit residual {f.rms:.4f} mm"
    )
    assert seen.sum() > 500
    assert rms <= 0.2 + noise  # measured 0.183 mm of a 2.29 mm RMS field
    assert corr > 0.98

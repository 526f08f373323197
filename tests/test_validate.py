"""``biofoot validate``: the closed loop with exact truth (the small foot solved, its skin
scanned by the virtual FPP scanner before and after loading), a wrong model detected, partial
scans, scans in other units, of the other foot, without overlap; CPD on a known field.

Scanner noise: the virtual scanner's reconstruction error (|reconstructed - true point|, RMS)
with 1 grey level camera noise, 8 bits, gamma 2.4, thesis fringes (1/3/9/36/72, 4 steps).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from biofoot.errors import InputError
from biofoot.validate import read_skin, validate
from biofoot.validate.synthetic import scan_skin

#: The scanner frame: x_model = R x_scan + t (a rigid motion the registration must undo).
EULER_DEG, SHIFT_MM = (8.0, -5.0, 12.0), np.array([30.0, -20.0, 15.0])
#: Allowed FE-vs-scan error beyond the scanner's own noise (issue 17), mm RMS.
MARGIN_MM = 0.1


def _frame():
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", EULER_DEG, degrees=True).as_matrix(), SHIFT_MM


def _write(path, points, scale=1.0, mirror=False):
    import trimesh

    R, t = _frame()
    p = (points - t) @ R  # model -> scanner frame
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
    d = tmp_path_factory.mktemp("scans")
    return {
        "unloaded": su,
        "loaded": sl,
        "u_ply": _write(d / "unloaded.ply", su.points),
        "l_ply": _write(d / "loaded.ply", sl.points),
        "dir": d,
        "skin": skin,
    }


def test_closed_loop_recovers_the_fe_displacement(foot, scans, tmp_path):
    s = validate(*foot, unloaded=scans["u_ply"], loaded=scans["l_ply"], out=tmp_path, cpd=False)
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
        cpd=False,
    )
    right = scans.get("right") or validate(
        *foot, unloaded=scans["u_ply"], loaded=scans["l_ply"], cpd=False
    )
    e_right = right["loaded"]["distance"]["all"]["rms_mm"]
    e_wrong = wrong["loaded"]["distance"]["all"]["rms_mm"]
    print(f"loaded distance RMS: right model {e_right:.3f} mm, soft tissue x2 {e_wrong:.3f} mm")
    assert e_wrong > 10 * e_right  # measured 0.867 vs 0.030 mm (x 28)
    n_right = right["normal_displacement"]["zones"]["all"]["rms_difference_mm"]
    n_wrong = wrong["normal_displacement"]["zones"]["all"]["rms_difference_mm"]
    assert n_wrong > 1.4 * n_right  # measured 1.15 vs 0.72 mm


def test_partial_scans_dorsum_and_sides(foot, scans, tmp_path):
    skin = scans["skin"]
    su = scan_skin(skin.vertices, skin.faces, skin.up, skin.forward, skin.medial, views="top")
    p = _write(tmp_path / "u_top.ply", su.points)
    s = validate(*foot, unloaded=p, loaded=scans["l_ply"], cpd=False)
    assert s["unloaded"]["skin_covered"] < 0.8  # no sole
    err = s["loaded"]["distance"]["all"]["rms_mm"]
    print(f"partial scans: loaded vs deformed skin {err:.4f} mm RMS")
    assert err <= scans["loaded"].error_rms + MARGIN_MM


def test_other_units_other_foot_no_overlap(foot, scans, tmp_path):
    su = scans["unloaded"].points
    s = validate(*foot, unloaded=_write(tmp_path / "m.ply", su, scale=1e-3))
    assert s["unloaded"]["unit"] == "m"
    assert s["unloaded"]["distance"]["all"]["rms_mm"] < 0.1
    s = validate(*foot, unloaded=_write(tmp_path / "cm.stl.ply", su, scale=0.1))
    assert s["unloaded"]["unit"] == "cm"
    s = validate(*foot, unloaded=_write(tmp_path / "mirror.ply", su, mirror=True))
    assert s["unloaded"]["registration"]["mirrored"]
    assert s["unloaded"]["distance"]["all"]["rms_mm"] < 0.1
    # a ball of the foot's size: registers to nothing
    rng = np.random.default_rng(0)
    v = rng.normal(size=(5000, 3))
    ball = 60.0 * v / np.linalg.norm(v, axis=1, keepdims=True) + scans["skin"].vertices.mean(0)
    ball = np.vstack([ball, ball * [1, 1, 0.5]])
    with pytest.raises(InputError, match=r"too little overlap to register: \d+% of the scan"):
        validate(*foot, unloaded=_write(tmp_path / "ball.ply", ball))
    with pytest.raises(InputError, match=r"matches the model skin .* in no unit"):
        validate(*foot, unloaded=_write(tmp_path / "huge.ply", su, scale=300.0))


@pytest.mark.xfail(
    reason="pycpd's field misses this known translation + squash (3.6 mm RMS "
    "error of a 3 mm field, 2026-12-17): the CPD vector field is not yet trustworthy"
)
def test_cpd_recovers_a_known_smooth_field():
    from biofoot.validate.nonrigid import cpd_field

    rng = np.random.default_rng(1)
    v = rng.normal(size=(900, 3))
    pts = v / np.linalg.norm(v, axis=1, keepdims=True) * [60.0, 35.0, 25.0]  # ellipsoid, mm

    def field(x):  # a translation plus a smooth squash (mm)
        return np.column_stack(
            [np.full(len(x), 1.5), np.full(len(x), -1.0), -2.0 - 0.02 * (x[:, 2] + 25.0)]
        )

    target = pts + field(pts)
    f = cpd_field(pts[::2], target[1::2], beta=30.0, alpha=0.5, w=0.0)
    err = f(pts) - field(pts)
    rms = float(np.sqrt(np.mean((err**2).sum(1))))
    print(
        f"CPD on a known field: {rms:.3f} mm RMS error of a {np.abs(field(pts)).max():.2f} mm field"
    )
    assert rms < 0.5

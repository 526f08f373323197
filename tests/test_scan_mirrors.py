"""Two mirrors, one uncalibrated camera: the closed form on exact epipoles, the shipped
example on the virtual rig (two snapshots: focal length, mirror angle, the second camera's
scale and height, the hull holds the phantom skin), one snapshot alone, and bad input."""

import importlib.util
import shutil

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from biofoot.errors import ConfigError, InputError
from biofoot.scan.silhouette import mirrors as mr
from biofoot.scan.silhouette import mirrors_pipeline
from biofoot.scan.virtual import mirrors as vm
from tests.conftest import ROOT


def _example():
    spec = importlib.util.spec_from_file_location("scan_mirrors", ROOT / "examples/scan_mirrors.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    out = tmp_path_factory.mktemp("mirrors")
    ex = _example()
    summary, skin, rig = ex.run(out)
    return ex, out, summary, skin, rig


def test_closed_form_is_exact_on_exact_epipoles():
    rig = vm.standard_rig((480, 360), opening_deg=63.0)
    n1, n2 = rig.normals() @ rig.camera.R.T  # camera frame
    n21 = n2 - 2 * (n2 @ n1) * n1  # mirror 2 seen in mirror 1
    n12 = n1 - 2 * (n1 @ n2) * n2
    f = rig.camera.K[0, 0] / 480  # normalised coordinates: principal point 0, size 1
    eps = {
        k: np.array([f * n[0], f * n[1], n[2]])
        for k, n in (("e1", n1), ("e2", n2), ("e3", n21), ("e4", n12))
    }
    theta, f_est = mr.closed_form(eps)
    assert abs(theta - 63.0) < 1e-9 and abs(f_est / f - 1) < 1e-9


def _inside(mesh_path, skin, rig):
    """Depth (mm) of each skin vertex inside the hull along the nearest hull vertex's normal
    (dense marching-cubes vertices; trimesh's exact signed distance is too slow here), the
    skin moved into the wedge frame (origin on the hinge at the first camera's height)."""
    import trimesh

    hull = trimesh.load(mesh_path)
    V = skin.vertices - [0.0, 0.0, rig.camera.center[2]]  # the rig's bisector is world x
    _, i = cKDTree(hull.vertices).query(V)
    return np.einsum("ij,ij->i", hull.vertices[i] - V, hull.vertex_normals[i])


def test_example_two_snapshots_recover_focal_angle_and_hold_the_skin(example):
    ex, out, s, skin, rig = example
    t = s["truth"]
    assert s["views"] == 10 and len(s["snapshots"]) == 2
    for sn in s["snapshots"]:  # both cameras have the same lens
        assert abs(sn["focal_px"] / t["focal_px"] - 1) <= 0.02, sn["focal_px"]
        assert abs(sn["mirror_angle_deg"] - t["mirror_angle_deg"]) <= 0.5, sn
        assert sn["tangency_rms_px"] < 0.3
    r1 = ex.rigs()[1]
    assert abs(s["merge"]["scale_ratio"] - r1.axis_distance() / rig.axis_distance()) < 0.01
    assert abs(s["merge"]["hinge_shift_mm"] - (r1.camera.center[2] - rig.camera.center[2])) < 5
    assert s["watertight"]
    for f in ("points.ply", "mesh.ply", "mesh.stl", "mirrors.png", "mirrors_1.png"):
        assert (out / "result" / f).is_file(), f
    d = _inside(out / "result" / "mesh.ply", skin, rig)
    assert d.min() >= -ex.VOXEL_MM / 2, d.min()  # every skin vertex inside (half a voxel)
    err = s["volume_mm3"] / t["volume_mm3"] - 1
    assert 0 < err < 0.6, err  # ten views from above: a loose hull, never smaller


def test_one_snapshot_works_alone(example, tmp_path):
    ex, out, s2, skin, rig = example
    man = out / "data" / "one.toml"
    man.write_text(ex.MANIFEST.read_text().replace("snapshot_*.png", "snapshot_0.png"))
    s = mirrors_pipeline.run(man, tmp_path / "o")
    assert s["views"] == 5 and "merge" not in s
    assert abs(s["focal_px"] / s2["truth"]["focal_px"] - 1) <= 0.02
    assert abs(s["mirror_angle_deg"] - s2["truth"]["mirror_angle_deg"]) <= 0.5
    assert _inside(tmp_path / "o" / "mesh.ply", skin, rig).min() >= -ex.VOXEL_MM / 2
    assert s["volume_mm3"] > s2["volume_mm3"]  # five views carve less than ten


def test_masks_and_a_given_principal_point(example, tmp_path):
    """Silhouettes drawn as masks (here: the threshold's), and the principal point given."""
    ex, out, s2, _, _ = example
    img = cv2.imread(str(out / "data" / "snapshot_0.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(out / "data" / "mask_0.png"), (img > 31).astype(np.uint8) * 255)
    w, h = ex.SIZE
    text = ex.MANIFEST.read_text().replace("snapshot_*.png", "snapshot_0.png")
    text = text.replace(
        'files = "snapshot_0.png"', 'files = "snapshot_0.png"\nmasks = "mask_0.png"'
    )
    text += f"[camera]\nprincipal_point_px = [{(w - 1) / 2}, {(h - 1) / 2}]\n"
    man = out / "data" / "masks.toml"
    man.write_text(text)
    s = mirrors_pipeline.run(man, tmp_path / "o")
    assert abs(s["focal_px"] / s2["truth"]["focal_px"] - 1) <= 0.02
    assert abs(s["mirror_angle_deg"] - s2["truth"]["mirror_angle_deg"]) <= 0.5
    man.write_text(text.replace(f"[{(w - 1) / 2}, ", f"[{w + 5.0}, "))
    with pytest.raises(InputError, match=r"principal_point_px: .* lies outside the 400 x 300"):
        mirrors_pipeline.run(man, tmp_path / "o2")


def _copy(example, tmp_path):
    out = example[1]
    dst = tmp_path / "d"
    shutil.copytree(out / "data", dst)
    (dst / "snapshot_1.png").unlink()  # one snapshot is enough to test its errors
    return dst


def test_fewer_than_five_silhouettes_names_the_file(example, tmp_path):
    dst = _copy(example, tmp_path)
    img = cv2.imread(str(dst / "snapshot_0.png"), cv2.IMREAD_UNCHANGED)
    _, lab, stats, _ = cv2.connectedComponentsWithStats((img > 30).astype(np.uint8))
    big = np.argsort(-stats[1:, cv2.CC_STAT_AREA])[:5] + 1
    img[lab == big[-1]] = 8  # one reflection lost (a mirror too small)
    cv2.imwrite(str(dst / "snapshot_0.png"), img)
    with pytest.raises(
        InputError, match=r"snapshot_0\.png: found 4 silhouette\(s\).*expected five"
    ):
        mirrors_pipeline.run(dst / "manifest.toml", tmp_path / "o")


def test_a_snapshot_with_no_silhouette_names_the_file(example, tmp_path):
    dst = _copy(example, tmp_path)
    cv2.imwrite(str(dst / "snapshot_0.png"), np.full((360, 480), 8, np.uint8))
    with pytest.raises(InputError, match=r"snapshot_0\.png: found 0 silhouette\(s\)"):
        mirrors_pipeline.run(dst / "manifest.toml", tmp_path / "o")
    (dst / "manifest.toml").write_text(
        (dst / "manifest.toml").read_text().replace("axis_distance_mm", "axis_distance")
    )
    with pytest.raises(ConfigError, match=r"\[scale\]: missing required key 'axis_distance_mm'"):
        mirrors_pipeline.load(dst / "manifest.toml")

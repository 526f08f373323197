"""``biofoot scan fpp`` on virtual captures: outputs, summary counts, and bad input."""

import json
import shutil

import cv2
import numpy as np
import pytest

from biofoot.cli.main import main
from biofoot.errors import ConfigError, InputError
from biofoot.scan import calibio, cloud, fpp, virtual
from biofoot.scan.fpp import calib_height
from biofoot.scan.fpp.decode import decode
from biofoot.scan.fpp.manifest import Pattern, load_manifest
from biofoot.scan.virtual import rig, synth

SIZE = (160, 120)
COUNTS = (1.0, 3.0, 9.0, 36.0)  # 36 fringes: 4+ camera px per period at 160 px


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    cam, proj = rig.thesis_rig(SIZE)
    scene = [virtual.Plane((0.0, 0.0, 0.0)), virtual.Sphere((0.0, 0.0, 30.0), 45.0)]
    imgs, truth = synth.capture(scene, cam, proj, counts=COUNTS, seed=1)
    folder = tmp_path_factory.mktemp("virtual")
    manifest = synth.write_dataset(folder, imgs, cam, proj, counts=COUNTS, min_modulation=10)
    return manifest, imgs, truth, cam, proj


def _copy(dataset, tmp_path):
    src = dataset[0].parent
    dst = tmp_path / "ds"
    shutil.copytree(src, dst)
    return dst / "manifest.toml"


def test_cli_writes_cloud_depth_and_summary(dataset, tmp_path, capsys):
    manifest, _, truth, _, _ = dataset
    out = tmp_path / "out"
    assert main(["-q", "scan", "fpp", str(manifest), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["valid_pixels"] == s["points"] > 0.8 * truth.lit.sum()
    assert set(s["timing_s"]) >= {"read", "phase+unwrap", "triangulate", "write"}
    pts = cloud.read_ply(out / "points.ply").points
    assert len(pts) == s["points"]
    # points are in the camera frame: their z spans the camera depths of the true surface
    depth = truth.depth[np.isfinite(truth.depth)]
    assert np.nanmin(pts[:, 2]) >= depth.min() - 1.0 and np.nanmax(pts[:, 2]) <= depth.max() + 1
    assert cv2.imread(str(out / "depth.png")).shape[0] > SIZE[1]  # a figure, not raw pixels
    lo, hi = s["depth_range"]  # the colour bar's range: inside the true depths
    assert depth.min() - 1.0 <= lo < hi <= depth.max() + 1.0
    assert "valid_pixels" in capsys.readouterr().out


def test_cloud_matches_truth(dataset):
    manifest, imgs, truth, cam, proj = dataset
    m = load_manifest(manifest)
    d = decode(imgs, m.pattern, min_modulation=10)
    from biofoot.scan.camera import triangulate_column

    p = triangulate_column(cam, proj, cam.pixel_grid(), d.projector_coord(m.pattern).ravel())
    _, z = cam.project(p)
    err = z.reshape(truth.depth.shape)[d.mask] - truth.depth[d.mask]
    assert np.sqrt(np.mean(err**2)) < 0.2


def test_saturated_and_low_modulation_are_masked_and_counted(dataset, tmp_path):
    _, imgs, _, _, proj = dataset
    bad = imgs.copy()
    bad[:, 10:20, 10:30] = 255  # saturated block: 200 px
    bad[:, 40:50, 60:70] = 90  # no fringes: 100 px
    pat = Pattern(proj.size, steps=4, counts=COUNTS)
    d = decode(bad, pat, min_modulation=10)
    assert not d.mask[10:20, 10:30].any() and not d.mask[40:50, 60:70].any()
    assert d.rejected["saturated"] >= 200
    assert d.rejected["low_modulation"] >= 100
    # through the CLI: the counts land in summary.json
    mpath = _copy(dataset, tmp_path)
    files = sorted((mpath.parent / "images").glob("cap_*.png"))
    for f, img in zip(files, bad, strict=True):
        cv2.imwrite(str(f), img)
    s = fpp.run(mpath, tmp_path / "out")
    assert s["rejected"]["saturated"] >= 200 and s["rejected"]["low_modulation"] >= 100


def test_bad_input_image_sizes_differ(dataset, tmp_path):
    mpath = _copy(dataset, tmp_path)
    f = sorted((mpath.parent / "images").glob("cap_*.png"))[3]
    cv2.imwrite(str(f), np.zeros((10, 12), np.uint8))
    with pytest.raises(InputError, match=r"cap_003.png is 12 x 10 px but cap_000.png is 160 x 120"):
        fpp.run(mpath, tmp_path / "out")


def test_bad_input_missing_image(dataset, tmp_path):
    mpath = _copy(dataset, tmp_path)
    text = mpath.read_text().replace(
        'camera = "images/cap_*.png"', 'camera = ["images/cap_000.png", "images/nope.png"]'
    )
    mpath.write_text(text)
    with pytest.raises(InputError, match=r"image .*nope\.png is missing"):
        fpp.run(mpath, tmp_path / "out")


def test_bad_input_too_few_images(dataset, tmp_path):
    mpath = _copy(dataset, tmp_path)
    sorted((mpath.parent / "images").glob("cap_*.png"))[-1].unlink()
    with pytest.raises(InputError, match=r"too few images for the pattern: got 15, expected 16"):
        fpp.run(mpath, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_bad_input_calibration_missing_key(dataset, tmp_path):
    mpath = _copy(dataset, tmp_path)
    cam, proj = dataset[3], dataset[4]
    vals = synth.procam_calibration_values(cam, proj)
    del vals["proj_int"]
    calibio.write_matrices(mpath.parent / "calibration.yml", vals)
    with pytest.raises(InputError, match=r"calibration key 'proj_int' \(for proj_K\) is missing"):
        fpp.run(mpath, tmp_path / "out")


def test_bad_manifest_keys(dataset, tmp_path):
    mpath = _copy(dataset, tmp_path)
    mpath.write_text(mpath.read_text().replace("steps = 4", "steps = 4\nstepz = 3"))
    with pytest.raises(ConfigError, match="stepz"):
        load_manifest(mpath)
    mpath.write_text(mpath.read_text().replace("stepz = 3", "").replace("steps = 4", "steps = 2"))
    with pytest.raises(ConfigError, match="steps"):
        load_manifest(mpath)


def test_du_wang_calibration_file_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    model = calib_height.DuWang(
        c=rng.normal(size=11), d=rng.normal(size=12), norm=np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    )
    cam, _ = rig.thesis_rig(SIZE)
    calib_height.write_du_wang(tmp_path / "dw.yml", model, cam)
    back, cam2 = calib_height.read_du_wang(tmp_path / "dw.yml", size=SIZE)
    np.testing.assert_allclose(back.coefficients(), model.coefficients())
    np.testing.assert_allclose(cam2.K, cam.K)
    np.testing.assert_allclose(cam2.R, cam.R)


def test_patterns_command_writes_pngs(tmp_path):
    assert (
        main(
            [
                "-q",
                "scan",
                "patterns",
                str(tmp_path),
                "--size",
                "64",
                "32",
                "--counts",
                "1",
                "4",
                "--steps",
                "3",
                "--gray-bits",
                "3",
            ]
        )
        == 0
    )
    files = sorted(tmp_path.glob("*.png"))
    assert len(files) == 2 * 3 + 2 * 3
    assert cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE).shape == (32, 64)

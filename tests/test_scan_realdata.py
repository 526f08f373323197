"""Real captures in ../shared/data/fringe, through the shipped manifests (examples/scans)."""

import json
from pathlib import Path

import numpy as np
import pytest

from biofoot.errors import InputError
from biofoot.scan import calibio, fpp

ROOT = Path(__file__).resolve().parents[1]
SCANS = ROOT / "examples" / "scans"
UPSTREAM_PROCAM_RMS = 0.425  # px, upstream 5-pose result quoted in the issue


@pytest.fixture(scope="module")
def fringe(shared_data):
    d = shared_data / "fringe"
    if not d.is_dir():
        pytest.skip("../shared/data/fringe is not present")
    return d


@pytest.mark.realdata
def test_slmaster_binocular_local_plane_rms(fringe, tmp_path):
    s = fpp.run(SCANS / "slmaster_binocular.toml", tmp_path)
    assert s["local_plane_rms_median_mm"] <= 0.2
    assert s["baseline_mm"] == pytest.approx(200.0, abs=1.0)  # P2[0, 3] / f
    assert s["points"] > 300_000
    assert json.loads((tmp_path / "summary.json").read_text())["points"] == s["points"]
    head = (tmp_path / "points.ply").read_bytes()[:200].decode("ascii", "replace")
    assert f"element vertex {s['points']}" in head
    assert (tmp_path / "depth.png").stat().st_size > 0


@pytest.mark.realdata
def test_procam_graycode_calibration_from_three_poses(fringe, tmp_path):
    s = fpp.run(SCANS / "procam_graycode.toml", tmp_path)
    assert s["poses"] == 3 and min(s["corners_used"]) >= 60
    assert s["stereo_rms_px"] <= UPSTREAM_PROCAM_RMS + 0.1
    ours = calibio.read_matrices(tmp_path / "calibration.xml", calibio.PROCAM_KEYS)
    up = calibio.read_matrices(
        fringe / "procam-graycode" / "calibration_result_upstream_5poses.xml", calibio.PROCAM_KEYS
    )
    # the camera focal length agrees with the upstream 5-pose calibration within 2 %
    assert ours["cam_K"][0, 0] == pytest.approx(up["cam_K"][0, 0], rel=0.02)


@pytest.mark.realdata
def test_opencv_slmono_reference_plane(fringe, tmp_path):
    s = fpp.run(SCANS / "opencv_slmono.toml", tmp_path)
    assert s["background_pixels"] > 150_000
    assert abs(s["background_mean"]) < 0.01 and s["background_rms"] < 0.05  # rad
    assert s["height_max"] > 5.0  # the bunny stands several fringes above the plane


@pytest.mark.realdata
def test_calibration_keys_are_configurable_and_missing_ones_named(fringe, tmp_path):
    yml = fringe / "slmaster-binocular" / "caliInfo.yml"
    m = calibio.read_matrices(yml, {"K": "M1", "T": "Tlr"})
    assert m["K"].shape == (3, 3) and m["T"].size == 3
    with pytest.raises(InputError, match=r"key 'cameraMatrix' .*missing"):
        calibio.read_matrices(yml, {"K": "cameraMatrix"})
    # and through a manifest copied elsewhere, its data folder given by the root override
    text = (SCANS / "slmaster_binocular.toml").read_text()
    text = text.replace('file = "caliInfo.yml"', 'file = "caliInfo.yml"\nkeys = { Q = "Qmat" }')
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(InputError, match="'Qmat'"):
        fpp.run(tmp_path / "m.toml", tmp_path / "out", root=fringe / "slmaster-binocular")
    assert not (tmp_path / "out" / "points.ply").exists()
    np.testing.assert_allclose(m["K"][2], [0, 0, 1])

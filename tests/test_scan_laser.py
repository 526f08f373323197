"""Laser stripe: sub-pixel centres on synthetic profiles, rejection rules, a virtual sweep
of a foot-sized solid on a stage (RMS to the true surface), and bad input."""

import importlib.util
import json

import cv2
import numpy as np
import pytest

from biofoot.cli.main import main
from biofoot.errors import InputError
from biofoot.scan.cloud import read_ply
from biofoot.scan.laser import pipeline
from biofoot.scan.laser.stripe import centres


def _profile(rows, cols, centre, sigma=1.2, peak=180.0):
    r = np.arange(rows)[:, None]
    return peak * np.exp(-0.5 * ((r - centre[None]) / sigma) ** 2) + 5.0


@pytest.mark.parametrize("method", ["gaussian", "com"])
def test_subpixel_centres_of_gaussian_stripes(method):
    c = np.linspace(20.3, 40.8, 64)
    v, rej = centres(_profile(64, 64, c), method=method)
    assert np.abs(v - c).max() < 0.05 and rej == {"no_peak": 0, "saturated": 0, "double_peak": 0}


def test_saturated_double_and_missing_peaks_are_rejected():
    c = np.full(30, 25.0)
    img = _profile(60, 30, c)
    img[:, 0:5] = 5.0  # no stripe
    img[20:31, 5:10] = 255.0  # clipped
    img[:, 10:15] += _profile(60, 5, np.full(5, 45.0), peak=150.0) - 5.0  # a reflection
    v, rej = centres(img, min_peak=40.0)
    assert np.isnan(v[:15]).all() and np.isfinite(v[15:]).all()
    assert rej == {"no_peak": 5, "saturated": 5, "double_peak": 5}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The shipped example's data (examples/scan_laser_sweep.py)."""
    from tests.conftest import ROOT

    path = ROOT / "examples" / "scan_laser_sweep.py"
    spec = importlib.util.spec_from_file_location("scan_laser_sweep", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    folder = tmp_path_factory.mktemp("laser")
    scene, man = ex.make_data(folder)
    assert man.read_text() == ex.MANIFEST.read_text()  # the shipped manifest is the rig's
    return scene, folder, ex.MANIFEST


def test_virtual_sweep_rms_below_0_2_mm(sweep, tmp_path):
    """The example manifest through the CLI route on the virtual rig's images."""
    import trimesh

    scene, folder, man = sweep
    args = ["scan", "laser", str(man), "--root", str(folder), "--out", str(tmp_path)]
    assert main(args) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    p = read_ply(tmp_path / "points.ply").points
    _, d, _ = trimesh.proximity.closest_point(scene, p[::4])
    assert len(p) > 400 and s["plane_fit_rms_mm"] < 0.1
    assert np.sqrt(np.mean(d**2)) <= 0.2, np.sqrt(np.mean(d**2))
    n = np.asarray(s["light_plane"][:3])
    assert abs(abs(n[0]) - 1) < 1e-4  # the true sheet is x = 0
    assert abs(s["light_plane"][3]) < 0.2
    for f in ("mesh.ply", "mesh.stl", "stripes.png"):
        assert (tmp_path / f).is_file()


def test_a_frame_with_no_stripe_names_the_file(sweep, tmp_path):
    import shutil

    _, folder, _ = sweep
    dst = tmp_path / "d"
    shutil.copytree(folder, dst)
    cv2.imwrite(str(dst / "sweep" / "frame_002.png"), np.full((192, 256), 12, np.uint8))
    with pytest.raises(InputError, match=r"frame_002\.png: no laser stripe"):
        pipeline.run(dst / "manifest.toml", tmp_path / "o")
    cv2.imwrite(str(dst / "targets" / "target_1.png"), np.full((192, 256), 12, np.uint8))
    with pytest.raises(InputError, match=r"target_1\.png: no laser stripe"):
        pipeline.run(dst / "manifest.toml", tmp_path / "o")

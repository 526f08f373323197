"""Marker stereo: a virtual ring of cameras around a foot-sized solid with skin markers
(RMS against the true marker centres), triangulation on exact data, and bad input."""

import importlib.util
import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from biofoot.cli.main import main
from biofoot.errors import ConfigError, InputError
from biofoot.scan.cloud import read_ply
from biofoot.scan.stereo import pipeline
from biofoot.scan.stereo import triangulate as tr

NOISE = 1.0  # grey levels of read noise in the virtual images (stated for the RMS bound)


def _example():
    from tests.conftest import ROOT

    path = ROOT / "examples" / "scan_stereo_markers.py"
    spec = importlib.util.spec_from_file_location("scan_stereo_markers", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The shipped example's data (examples/scan_stereo_markers.py)."""
    ex = _example()
    assert ex.NOISE == NOISE
    folder = tmp_path_factory.mktemp("markers")
    solid, cams, mk, man = ex.make_data(folder)
    assert man.read_text() == ex.MANIFEST.read_text()  # the shipped manifest is the rig's
    return solid, cams, mk, folder, ex.MANIFEST


def test_virtual_markers_rms_below_0_3_mm(rig, tmp_path):
    """The example manifest through the CLI route on the virtual rig's images."""
    _, _, mk, folder, man = rig
    args = ["scan", "stereo", str(man), "--root", str(folder), "--out", str(tmp_path)]
    assert main(args) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    p = read_ply(tmp_path / "points.ply").points
    d, _ = cKDTree(mk).query(p)
    assert len(p) >= 30 and s["points"] == len(p)
    assert np.sqrt(np.mean(d**2)) <= 0.3, np.sqrt(np.mean(d**2))
    for f in ("mesh.ply", "mesh.stl", "markers.png"):
        assert (tmp_path / f).is_file()


def test_dlt_and_refinement_are_exact_on_exact_pixels(rig):
    _, cams, mk, _, _ = rig
    uv = [c.project(mk)[0] for c in cams[:4]]
    index = np.tile(np.arange(len(mk))[:, None], (1, 4))
    t = tr.refine(cams[:4], uv, index)
    assert np.abs(t.points - mk).max() < 1e-6 and t.rms_px.max() < 1e-6


def test_outlier_filter_removes_a_far_point_and_a_bad_reprojection():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 100, (200, 3))
    pts[7] = (1000.0, 0.0, 0.0)  # far from every neighbour
    rms = np.full(200, 0.1)
    rms[3] = 5.0
    index = np.zeros((200, 3), int)
    index[11, 1:] = -1  # seen in one view only
    keep, rej = tr.outlier_filter(tr.Tracks(index, pts, rms), max_rms_px=1.0, min_views=2)
    assert not keep[[3, 7, 11]].any() and keep.sum() == 197
    assert rej == {"reprojection": 1, "views": 1, "neighbour_distance": 1}


def test_markers_seen_in_fewer_than_two_views_are_refused(rig, tmp_path):
    import shutil

    _, _, _, folder, _ = rig
    dst = tmp_path / "d"
    shutil.copytree(folder, dst)
    for f in sorted((dst / "images").glob("*.png"))[1:]:  # keep views 0 and 6: opposite
        if f.name != "view_06.png":
            f.unlink()
            (dst / "calib" / f.name.replace(".png", ".yml")).unlink()
    with pytest.raises(
        InputError, match=r"no marker is seen in 4 or more views.*view_00\.png, view_06\.png"
    ):
        pipeline.run(dst / "manifest.toml", tmp_path / "o")
    (dst / "images" / "view_06.png").unlink()
    (dst / "calib" / "view_06.yml").unlink()
    with pytest.raises(ConfigError, match=r"\[images\] files: stereo needs at least two views"):
        pipeline.run(dst / "manifest.toml", tmp_path / "o")

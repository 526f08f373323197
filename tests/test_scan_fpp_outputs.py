"""FPP outputs added after a real capture: decode-only phase maps (no calibration), masks by
mean intensity and depth range, the optional bilateral filter with the raw cloud kept and the
local-plane RMS for every method, and a swapped projector_size refused."""

import json
import re

import numpy as np
import pytest

from biofoot.cli.main import main
from biofoot.errors import InputError
from biofoot.scan import cloud, fpp, virtual
from biofoot.scan.fpp.decode import decode
from biofoot.scan.fpp.manifest import load_manifest
from biofoot.scan.virtual import rig, synth

SIZE = (160, 120)
COUNTS = (1.0, 3.0, 9.0, 36.0)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    cam, proj = rig.thesis_rig(SIZE)
    scene = [virtual.Plane((0.0, 0.0, 0.0)), virtual.Sphere((0.0, 0.0, 30.0), 45.0)]
    imgs, truth = synth.capture(scene, cam, proj, counts=COUNTS, seed=3)
    folder = tmp_path_factory.mktemp("fppx")
    man = synth.write_dataset(folder, imgs, cam, proj, counts=COUNTS, min_modulation=10)
    return man, imgs, truth


def _variant(dataset, tmp_path, edit):
    man = dataset[0]
    text = edit(man.read_text())
    p = man.parent / f"m_{tmp_path.name}.toml"
    p.write_text(text)
    return p


def test_decode_only_needs_no_calibration_and_saves_the_phase(dataset, tmp_path):
    man, imgs, _ = dataset

    def edit(t):
        t = t.replace('method = "procam"', 'method = "decode"')
        return re.sub(r"\[calibration\]\nfile = \"calibration.yml\"\n", "", t)

    p = _variant(dataset, tmp_path, edit)
    assert "calibration" not in p.read_text()
    assert main(["-q", "scan", "fpp", str(p), "--out", str(tmp_path / "o")]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert not (tmp_path / "o" / "points.ply").exists() and s["valid_pixels"] > 0
    ph = tmp_path / "o" / "phase"
    d = decode(imgs, load_manifest(man).pattern, min_modulation=10)
    phase = np.load(ph / "camera_phase.npy")
    order = np.load(ph / "camera_fringe_order.npy")
    mask = np.load(ph / "camera_mask.npy")
    assert np.array_equal(mask, d.mask) and np.array_equal(phase, d.phase)
    # absolute = wrapped + 2 pi order, and the order counts the finest fringes
    assert np.allclose(phase[mask], d.wrapped[mask] + 2 * np.pi * order[mask], atol=1e-4)
    assert order[mask].min() >= 0 and order[mask].max() < COUNTS[-1]
    assert (order[~mask] == -1).all()
    for f in ("phase", "fringe_order", "modulation", "mask"):
        assert (ph / f"camera_{f}.png").is_file()


def test_intensity_and_depth_range_masks_count_their_pixels(dataset, tmp_path):
    _, _, truth = dataset
    z = truth.depth[np.isfinite(truth.depth)]
    lo, hi = float(z.min()) + 10.0, float(z.max()) - 1.0  # the sphere without its top

    def edit(t):
        return t + f"min_intensity = 60.0\ndepth_range = [{lo}, {hi}]\n"

    p = _variant(dataset, tmp_path, edit)
    s = fpp.run(p, tmp_path / "o", save_phase=True)
    r = s["rejected"]
    assert r["depth_range"] > 0 and r["low_intensity"] > 0, r
    pts = cloud.read_ply(tmp_path / "o" / "points.ply").points
    assert pts[:, 2].min() >= lo and pts[:, 2].max() <= hi
    assert (tmp_path / "o" / "phase" / "camera_phase.npy").is_file()


def test_bilateral_filter_keeps_the_raw_cloud_and_lowers_the_noise(dataset, tmp_path):
    man = dataset[0]
    raw = fpp.run(man, tmp_path / "raw")
    p = _variant(dataset, tmp_path, lambda t: t + "[filter]\nbilateral = true\nsigma_px = 2.0\n")
    s = fpp.run(p, tmp_path / "f")
    a = (tmp_path / "raw" / "points.ply").read_bytes()
    assert a == (tmp_path / "f" / "points.ply").read_bytes()  # raw cloud unchanged
    assert (tmp_path / "f" / "points_filtered.ply").is_file()
    assert raw["local_plane_windows"] > 20  # every method reports the local-plane RMS
    before, after = raw["local_plane_rms_median_mm"], s["filter"]["local_plane_rms_median_mm"]
    assert after < before, (before, after)
    assert "filter" not in raw  # off by default


def test_swapped_projector_size_with_centred_principal_point_is_refused(dataset, tmp_path):
    def edit(t):
        return re.sub(r"projector_size = \[(\d+), (\d+)\]", r"projector_size = [\2, \1]", t)

    p = _variant(dataset, tmp_path, edit)
    with pytest.raises(InputError, match=r"\[pattern\] projector_size = .*key 'proj_int'.*swapped"):
        fpp.run(p, tmp_path / "o")

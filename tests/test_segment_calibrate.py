"""CTs from other scanners: intensity calibration, working grid, field of view, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from biofoot.errors import InputError
from biofoot.imaging import Volume
from biofoot.imaging.segment import segment_ct
from biofoot.imaging.segment.calibrate import (
    MAP_AIR_HU,
    MAP_SOFT_HU,
    calibrate,
    edge_sigma_mm,
    soft_noise,
)
from biofoot.imaging.segment.corpus import other_anatomy
from biofoot.imaging.segment.fov import absent_bones, cut_planes
from biofoot.imaging.segment.regions import refine_surface
from biofoot.imaging.segment.resample import labels_to_grid, to_work, work_spacing

#: The phantom's levels are known exactly: air -1000, fat -100, soft tissue 40 HU (12 HU
#: noise); the mode of a 512-bin histogram is good to ~1 % of the soft-air distance.
LEVEL_TOL = 0.02


def test_phantom_in_hu_is_taken_as_calibrated(phantom):
    lv = calibrate(phantom.volume.hu)
    assert lv.calibrated and (lv.scale, lv.offset) == (1.0, 0.0)
    assert abs(lv.air + 1000) <= 15 and abs(lv.soft - 40) <= 15
    assert lv.fat is not None and abs(lv.fat + 100) <= 15
    assert lv.cortical > lv.cancellous > 250


@pytest.mark.parametrize(("a", "b"), [(0.5, -300.0), (2.0, 300.0), (1.3, 120.0)])
def test_linear_grey_map_is_recovered(phantom, a, b):
    grey = a * np.asarray(phantom.volume.hu, np.float32) + b
    lv = calibrate(grey)
    assert not lv.calibrated
    # the map puts the phantom's air (-1000 HU) and soft tissue (40 HU) where the VHF CT
    # reads them: hu = MAP_AIR + (HU + 1000) * k, k = (MAP_SOFT - MAP_AIR) / 1040
    k = (MAP_SOFT_HU - MAP_AIR_HU) / 1040.0
    assert abs(lv.scale * k / a - 1) <= LEVEL_TOL
    assert abs(float(lv.to_hu(a * 40 + b)) - MAP_SOFT_HU) <= LEVEL_TOL * 1040
    assert abs(float(lv.to_hu(a * -1000 + b)) - MAP_AIR_HU) <= LEVEL_TOL * 1040
    want = MAP_AIR_HU + 2500 * k  # the phantom's 1500 HU cortex
    assert abs(float(lv.to_hu(a * 1500 + b)) - want) <= 2 * LEVEL_TOL * 1500
    assert "soft" in lv.describe()


def test_map_levels_are_the_vhf_ct_levels(vhf_dir):
    # a CT not in HU is mapped to the levels of the scan every threshold was set on
    from biofoot.imaging import read_ct

    lv = calibrate(read_ct(vhf_dir).hu)
    assert lv.calibrated  # the VHF itself is left as it is
    assert abs(lv.air - MAP_AIR_HU) <= 2.0 and abs(lv.soft - MAP_SOFT_HU) <= 2.0


def test_constant_series_refused():
    vol = Volume(np.full((40, 40, 40), 7, np.int16), (1, 1, 1), np.eye(4))
    with pytest.raises(InputError, match="every voxel has the value 7"):
        segment_ct(vol)


def test_one_slice_refused():
    vol = Volume(np.zeros((1, 64, 64), np.int16), (1, 0.5, 0.5), np.eye(4))
    with pytest.raises(InputError, match="axis 0 has 1 voxel"):
        segment_ct(vol)


def test_no_bone_names_the_levels(phantom):
    hu = np.where(phantom.volume.hu > 150, 40, phantom.volume.hu).astype(np.int16)
    vol = Volume(hu, phantom.volume.spacing, phantom.volume.affine)
    with pytest.raises(InputError, match=r"no bone found.*levels found \(grey\): air -1\d\d\d"):
        segment_ct(vol)


def test_hand_refused_no_foot():
    with pytest.raises(InputError, match=r"no foot found: .* in \d+ pieces"):
        segment_ct(other_anatomy("hand"))


def test_knee_refused_no_foot():
    # the knee's bone splits in two "feet" that fit a reference foot at 3.8-4.0 mm (rejected
    # as an atlas, > 2.5 mm) and hold no talus or calcaneus: refused, naming what was found
    with pytest.raises(
        InputError, match=r"no foot found: the bone .* fits no reference foot .* holds no talus"
    ):
        segment_ct(other_anatomy("knee", spacing=2.0))


def test_working_grid_round_trip():
    # a 0.4 mm ball of radius 9 mm goes to the 1 mm working grid and back: the shape-based
    # (linear indicator) interpolation keeps it within a fraction of a working voxel
    sp = (0.4, 0.4, 0.4)
    n = 60
    g = (np.indices((n, n, n)) - n / 2) * 0.4
    ball = (np.sqrt((g**2).sum(axis=0)) <= 9.0).astype(np.uint8)
    work = work_spacing(sp)
    assert work == (1.0, 1.0, 1.0)
    small, aff = to_work(ball.astype(np.float32), np.diag([0.4, 0.4, 0.4, 1]), sp, work)
    np.testing.assert_allclose(np.diag(aff)[:3], 1.0)
    back = labels_to_grid((small > 0.5).astype(np.uint8), ball.shape, sp, work)
    dice = 2 * (back & ball).sum() / (back.sum() + ball.sum())
    assert dice >= 0.97
    assert work_spacing((1.0, 0.9, 2.0)) == (1.0, 0.9, 2.0)  # clinical CT: as it is


def test_working_grid_partial_volume():
    # a 1.2 mm cortex (1040 HU in 40 HU) on a 0.4 mm grid, from 19.4 to 20.6 mm: the working
    # voxel at 20 mm lies wholly in it, those at 19 and 21 mm hold 0.1 mm of it, so their
    # partial-volume values are 1040 and 140 HU. (The Nyquist kernel sqrt(f^2 - 1) / 2 gave
    # 864 and 247: every thin cortex a fine CT shows was blurred on the working grid.)
    sp = (0.4, 0.4, 0.4)
    z = np.arange(100) * 0.4
    prof = np.where(np.abs(z - 20.0) < 0.61, 1040.0, 40.0).astype(np.float32)
    img = np.broadcast_to(prof[:, None, None], (100, 8, 8)).copy()
    w, _ = to_work(img, np.diag([0.4, 0.4, 0.4, 1.0]), sp, (1.0, 1.0, 1.0))
    np.testing.assert_allclose(w[18:23, 1, 1], [40.0, 140.0, 1040.0, 140.0, 40.0], atol=25.0)


def test_cut_planes_and_absent():
    m = np.zeros((20, 20, 20), bool)
    m[5:20, 8:12, 8:12] = True  # reaches the last plane only
    aff = np.diag([2.0, 1.0, 1.0, 1.0])
    cuts = cut_planes(m, aff)
    assert [(c["axis"], c["end"]) for c in cuts] == [(0, "last")]
    assert cuts[0]["point_mm"] == [38.0, 9.5, 9.5] and cuts[0]["normal"] == [1.0, 0.0, 0.0]
    m[19] = False
    assert cut_planes(m, aff) == []
    gone = absent_bones(["tibia", "talus"], ("right",))
    assert "tibia" not in gone and "phalanges_1" in gone and "calcaneus" in gone
    assert "left_calcaneus" in absent_bones([], ("right", "left"))


def test_noise_from_neighbour_differences():
    # two soft tissues (20 and 70 HU, in slabs) with white noise of sd 50 HU: the estimate is
    # the noise, not the width of the tissue peak (the mixture reads sqrt(50^2 + 25^2) = 56)
    rng = np.random.default_rng(3)
    hu = np.where((np.arange(48) // 6 % 2 == 0)[:, None, None], 20.0, 70.0) * np.ones((48, 48, 48))
    noisy = (hu + rng.normal(0.0, 50.0, hu.shape)).astype(np.float32)
    assert abs(soft_noise(noisy, 45.0) - 50.0) < 2.5
    assert soft_noise(hu.astype(np.float32), 45.0) < 1.0


def _partial_volume_ball(radius_mm, n=48, ss=4):
    """Share of each 1 mm voxel inside a ball centred in an n^3 grid (ss^3 subsamples)."""
    g = np.indices((n, n, n)).astype(np.float32) - (n - 1) / 2
    acc = np.zeros((n, n, n), np.float32)
    for o in np.ndindex(ss, ss, ss):
        d = (np.asarray(o) + 0.5) / ss - 0.5
        acc += np.sqrt(((g + d[:, None, None, None]) ** 2).sum(axis=0)) <= radius_mm
    return acc / ss**3


def test_edge_sigma_adds_in_quadrature():
    # a partial-volume ball of soft tissue in air, blurred by known Gaussians: the estimate's
    # excess over the unblurred ball's is the blur (central differences saturate a sharp
    # edge: the unblurred ball reads ~0.6 mm)
    img = -1000.0 + 1040.0 * _partial_volume_ball(15.0)
    s0 = edge_sigma_mm(img, -1000.0, 40.0, (1.0, 1.0, 1.0))
    assert 0.4 < s0 < 0.8
    for sigma in (1.0, 1.5):
        s = edge_sigma_mm(ndimage.gaussian_filter(img, sigma), -1000.0, 40.0, (1.0, 1.0, 1.0))
        assert abs(np.sqrt(s**2 - s0**2) - sigma) < 0.1 * sigma, (sigma, s)
    # the same voxels read as 0.5 mm: half the blur in mm
    assert abs(edge_sigma_mm(img, -1000.0, 40.0, (0.5,) * 3) - s0 / 2) < 1e-6


def test_surface_of_a_blurred_cortex_sharpened_back():
    # a bone of cancellous 200 HU under a 1 mm cortex of 1200 HU in soft tissue (40 HU): blur
    # of 0.6 mm grows the peeled surface by ~3 % of the volume; sharpening by the blur for
    # the edge decision takes most of that back
    outer, inner = _partial_volume_ball(14.0), _partial_volume_ball(13.0)
    hu = (40.0 + (outer - inner) * 1160.0 + inner * 160.0).astype(np.float32)
    g = np.indices(hu.shape) - (hu.shape[0] - 1) / 2
    regions = (np.sqrt((g**2).sum(axis=0)) <= 15.0).astype(np.int32)
    sharp = refine_surface(regions, hu, (1.0, 1.0, 1.0), bone_hu=250.0) > 0
    blurred = ndimage.gaussian_filter(hu, 0.6)
    plain = refine_surface(regions, blurred, (1.0, 1.0, 1.0), bone_hu=250.0) > 0
    fixed = refine_surface(regions, blurred, (1.0, 1.0, 1.0), bone_hu=250.0, deblur_mm=0.6) > 0
    assert sharp.sum() < fixed.sum() < plain.sum()
    assert fixed.sum() - sharp.sum() < 0.5 * (plain.sum() - sharp.sum())
    assert (fixed & ~plain).sum() == 0  # it only peels more

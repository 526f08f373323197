"""Bone surfaces of a fine CT back on its own voxels (biofoot.imaging.segment.finegrid)."""

import numpy as np
from scipy import ndimage

from biofoot.imaging.segment.evaluate import surface_distance
from biofoot.imaging.segment.finegrid import refine_on_input
from biofoot.imaging.segment.regions import refine_surface
from biofoot.imaging.segment.resample import labels_to_grid, to_work

SP = (0.4, 0.4, 0.4)
WORK = (1.0, 1.0, 1.0)


def _bone_ball(n=100, radius=14.0):
    """A ball of bone (1.5 mm cortex of 1500 HU over 300 HU) in 40 HU tissue at 0.4 mm, blurred
    by a 0.5 mm point spread; truth = voxel centre inside the ball."""
    c = (np.arange(n) - (n - 1) / 2 + 0.3) * SP[0]
    z, y, x = np.meshgrid(c, c, c + 0.17, indexing="ij")
    r = np.sqrt(z**2 + y**2 + x**2)
    truth = r <= radius
    hu = np.where(truth, np.where(r > radius - 1.5, 1500.0, 300.0), 40.0).astype(np.float32)
    return ndimage.gaussian_filter(hu, 0.5 / SP[0]), truth


def test_fine_ct_surface_back_on_the_input_grid():
    # the surface decided on the 1 mm working grid (as the segmentation does), brought back
    # by the labels' indicator: 0.16 mm from the truth; grown on the 0.4 mm image: < 0.11 mm
    hu, truth = _bone_ball()
    work, _ = to_work(hu, np.diag([*SP, 1.0]), SP, WORK)
    reg = refine_surface(
        ndimage.binary_dilation(work > 250, iterations=1).astype(np.int32), work, WORK, bone_hu=250
    )
    back = labels_to_grid(reg.astype(np.uint8), truth.shape, SP, WORK)
    grown = refine_on_input(back, hu, SP, WORK, bone_hu=250.0)
    before = surface_distance(back > 0, truth, SP)
    after = surface_distance(grown > 0, truth, SP)
    assert before > 0.13 and after < 0.11 and after < 0.7 * before
    assert 0.99 < (grown > 0).sum() / truth.sum() < 1.03
    assert np.all(grown[back > 0] == back[back > 0])  # it only adds


def test_fine_grid_growth_leaves_joints_and_the_outside_alone():
    # two labels 3 voxels apart across a bright gap: the middle voxel (touching both after one
    # step each) stays out; nothing grows beyond the skin or under the bone threshold
    hu = np.full((30, 30, 30), 40.0, np.float32)
    hu[5:25, 5:25, 5:25] = 1200.0
    lab = np.zeros(hu.shape, np.uint8)
    lab[5:25, 5:25, 5:13] = 1
    lab[5:25, 5:25, 16:25] = 2
    skin = np.zeros(hu.shape, bool)
    skin[:, :20] = True
    out = refine_on_input(lab, hu, SP, WORK, bone_hu=250.0, skin=skin)
    assert np.all(out[5:20, 5:20, 13] == 1) and np.all(out[5:20, 5:20, 15] == 2)
    assert np.all(out[:, :, 14] == 0)  # the joint voxel touches both
    assert not out[:, 20:][lab[:, 20:] == 0].any()  # outside the skin
    assert not out[hu < 250].any()


def test_fine_grid_growth_is_one_working_voxel_per_axis():
    # 1 mm slices, 0.4 mm pixels (only the pixels were resampled): bright bone all around the
    # label grows it by 3 pixels (1.2 mm) in-plane but by 1 slice (1 mm) across the slices
    hu = np.full((20, 30, 30), 1200.0, np.float32)
    lab = np.zeros(hu.shape, np.uint8)
    lab[8:12, 12:18, 12:18] = 1
    out = refine_on_input(lab, hu, (1.0, 0.4, 0.4), WORK, bone_hu=250.0)
    z, y, x = np.nonzero(out)
    assert (z.min(), z.max()) == (7, 12)
    assert (y.min(), y.max()) == (9, 20) and (x.min(), x.max()) == (9, 20)

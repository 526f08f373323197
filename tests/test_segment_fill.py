"""Bone interior the threshold missed: each region's own holes, and the atlas interior."""

from __future__ import annotations

import numpy as np

from biofoot.imaging.segment.pipeline import PRIOR_FILL_MM, complete_from_prior
from biofoot.imaging.segment.regions import fill_region_holes


def _ball(shape, centre, radius):
    g = np.ogrid[tuple(slice(0, n) for n in shape)]
    return sum((x - c) ** 2 for x, c in zip(g, centre, strict=True)) <= radius**2


def test_region_takes_its_own_cavity_not_a_shared_gap():
    shape = (40, 40, 60)
    skin = np.ones(shape, bool)
    # bone 1: a spherical shell (radius 10, 2 voxels thick) with a hollow interior
    outer = _ball(shape, (20, 20, 15), 10)
    shell = outer & ~_ball(shape, (20, 20, 15), 8)
    # bones 2 and 3: two solid blocks facing each other across a 2-voxel gap, closed around
    # the gap by a ring of bone 2 on one side and bone 3 on the other (the gap is enclosed by
    # the two bones together, by neither alone)
    regions = np.zeros(shape, np.int32)
    regions[shell] = 1
    regions[10:30, 10:30, 35:44] = 2
    regions[10:30, 10:30, 46:55] = 3
    regions[10:30, 10:12, 44:46] = 2
    regions[10:30, 28:30, 44:46] = 3
    regions[10:12, 12:28, 44:46] = 2
    regions[28:30, 12:28, 44:46] = 3
    out = fill_region_holes(regions, skin)
    cavity = _ball(shape, (20, 20, 15), 8)
    assert (out[cavity] == 1).all()  # the hollow bone is solid
    assert (out[outer] == 1).all()
    gap = np.zeros(shape, bool)
    gap[12:28, 12:28, 44:46] = True
    assert (out[gap] == 0).all()  # the joint space between two bones stays out
    assert np.array_equal(out[regions > 0], regions[regions > 0])  # nothing taken is moved
    # a voxel outside the skin is never taken
    no_skin = skin.copy()
    no_skin[20, 20, 15] = False
    assert fill_region_holes(regions, no_skin)[20, 20, 15] == 0


def test_atlas_interior_completes_the_mask():
    shape = (40, 40, 40)
    spacing = (1.0, 1.0, 1.0)
    skin = np.ones(shape, bool)
    bone = _ball(shape, (20, 20, 20), 12)
    hu = np.where(bone, 100.0, 40.0).astype(np.float32)
    hu[18:23, 18:23, 18:23] = -100.0  # fat inside: never bone
    filled = bone & ~_ball(shape, (20, 20, 20), 9)  # the mask holds only the shell
    sheet = np.zeros(shape, np.float32)
    lab = bone.astype(np.uint8)  # the transferred reference: the whole bone
    got, sheet2 = complete_from_prior(hu, filled, sheet, skin, (lab, {1: "talus"}), spacing)
    depth = 12 - np.sqrt(sum((x - 20.0) ** 2 for x in np.ogrid[:40, :40, :40]))
    added = got & ~filled
    assert added.any()
    assert (depth[added] >= PRIOR_FILL_MM - 1.0).all()  # only deep inside the reference bone
    assert not added[18:23, 18:23, 18:23].any()  # not the fat
    assert (got & ~bone).sum() == 0 and (got >= filled).all()
    assert sheet2.shape == shape

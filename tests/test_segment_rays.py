"""Metatarsal rays in the seeded flood: head detection, shaft and toe markers (synthetic)."""

from __future__ import annotations

import numpy as np
import pytest

from biofoot.imaging.segment.regions import ray_heads, ray_markers, seeded_flood

SPACING = (1.0, 1.0, 1.0)
AFFINE = np.eye(4)  # voxel index = patient mm
SHAPE = (100, 24, 24)
C = 12  # ray axis at rows = cols = 12
BASE_X, HEAD_X, MTP_X, IP_X = 14, 58, 64, 78


def _ray():
    """A metatarsal along axis 0 — base ball (r 6 mm), shaft (r 3), head ball (r 5) — a
    joint sheet at x = 64 with a 1-voxel leak on the axis, then a toe (r 2.5) with a second
    joint at x = 78. Relief 0 in bone, 60 on the joint sheets."""
    x, y, z = np.indices(SHAPE)
    r2 = (y - C) ** 2 + (z - C) ** 2
    bone = (x - BASE_X) ** 2 + r2 <= 36
    bone |= (x >= BASE_X) & (x <= HEAD_X) & (r2 <= 9)
    bone |= (x - HEAD_X) ** 2 + r2 <= 25
    bone |= (x > HEAD_X) & (x <= 92) & (r2 <= 6.25)
    sheet = np.zeros(SHAPE, np.float32)
    sheet[(x == MTP_X) & (r2 > 0)] = 60.0  # the MTP joint, leaking on the axis
    sheet[x == IP_X] = 60.0
    return bone, sheet


def _seed_ball(at, rid=1, r=2):
    x, y, z = np.indices(SHAPE)
    return np.where((x - at[0]) ** 2 + (y - at[1]) ** 2 + (z - at[2]) ** 2 <= r * r, rid, 0)


@pytest.fixture(scope="module")
def ray():
    bone, sheet = _ray()
    seed = (BASE_X, C, C)
    hints = _seed_ball(seed).astype(np.int32)
    first = seeded_flood(bone, sheet, SPACING, hints)
    pts = {"metatarsal_2": np.array(seed, float), "calcaneus": np.array([-60.0, C, C])}
    return bone, sheet, hints, first, pts


def test_first_flood_runs_on_through_the_toe(ray):
    bone, _, _, first, _ = ray
    assert np.array_equal(first > 0, bone)  # one seed: the whole ray, toe included


def test_head_is_found_beyond_the_base_whatever_the_seed(ray):
    _, _, _, first, _ = ray
    heads = ray_heads(first, SPACING, AFFINE, {"metatarsal_2": 1}, np.array([1.0, 0, 0]))
    t, r, centre, end = heads["metatarsal_2"]
    assert end == 92.0
    assert abs(t - HEAD_X) <= 1.0 and abs(r - 5.0) <= 1.0
    np.testing.assert_allclose(centre[1:], [C, C], atol=1.0)
    # the base ball is thicker (r 6) but lies in the proximal window, so it is not the head
    assert t > BASE_X + 20


def test_shaft_marker_keeps_the_head_from_the_toe_flood(ray):
    """The seed sits in the base, 44 mm from the head; a toe marker is 8 mm beyond the joint,
    which leaks. Without the shaft marker the race gives the head to the toe."""
    bone, sheet, hints, first, pts = ray
    shafts, toes = ray_markers(bone, sheet, SPACING, AFFINE, pts, first, {"metatarsal_2": 1})
    assert toes is not None and shafts is not None
    # toe markers lie beyond the head (t_head + r_head ~ 63), none in the metatarsal
    tx = np.argwhere(toes > 0)[:, 0]
    assert tx.min() > MTP_X and len(np.unique(toes[toes > 0])) == 2
    sx = np.argwhere(shafts > 0)[:, 0]
    assert sx.min() >= BASE_X - 3 and sx.max() <= HEAD_X + 3  # seed → head, 2.5 mm capsule
    with_shaft = seeded_flood(bone, sheet, SPACING, np.where(hints > 0, hints, shafts), extra=toes)
    without = seeded_flood(bone, sheet, SPACING, hints, extra=toes)
    x = np.indices(SHAPE)[0]
    head = bone & (x >= HEAD_X - 4) & (x < MTP_X)
    assert np.all(with_shaft[head] == 1)  # the metatarsal keeps its head ...
    assert np.all(with_shaft[bone & (x > MTP_X)] > 1)  # ... and the toe is all toe markers
    assert np.mean(without[head] == 1) < 0.5  # the plain race loses it through the leak


def test_no_toe_markers_without_a_toe():
    """A metatarsal with nothing behind its head (the phantom's) gets a shaft, no toe."""
    bone, sheet = _ray()
    x = np.indices(SHAPE)[0]
    bone &= x < MTP_X + 6  # the joint plus 5 mm: not a toe
    seed = (BASE_X, C, C)
    hints = _seed_ball(seed).astype(np.int32)
    first = seeded_flood(bone, sheet, SPACING, hints)
    pts = {"metatarsal_2": np.array(seed, float), "calcaneus": np.array([-60.0, C, C])}
    shafts, toes = ray_markers(bone, sheet, SPACING, AFFINE, pts, first, {"metatarsal_2": 1})
    assert shafts is not None and toes is None


def test_no_heel_seed_no_ray_markers(ray):
    bone, sheet, _, first, pts = ray
    got = ray_markers(
        bone, sheet, SPACING, AFFINE, {"metatarsal_2": pts["metatarsal_2"]}, first, {}
    )
    assert got == (None, None)

"""Bone-by-bone scoring (biofoot.imaging.segment.evaluate) on small synthetic label maps."""

from __future__ import annotations

import numpy as np

from biofoot.imaging.segment.evaluate import (
    bone_surface_distances,
    count_correct,
    edge_ceiling,
    format_scores,
    score_bones,
    surface_distance,
)

NAMES = {1: "talus", 2: "navicular", 3: "cuboid"}


def _ref():
    ref = np.zeros((10, 10, 30), np.uint8)
    ref[:, :, 0:9] = 1
    ref[:, :, 10:19] = 2
    ref[:, :, 20:29] = 3
    return ref


def test_identical_is_all_correct():
    ref = _ref()
    s = score_bones(ref, NAMES, ref, NAMES, bones=tuple(NAMES.values()))
    assert count_correct(s) == 3
    assert all(b.dice == 1.0 for b in s)
    assert "correct: 3/3" in format_scores(s)


def test_merged_split_missing_and_misnamed():
    ref = _ref()
    seg = ref.copy()
    seg[seg == 2] = 1  # navicular merged into the talus label
    seg[:, :, 20:25] = 3
    seg[:, :, 25:29] = 4  # the cuboid in two halves
    s = {
        b.name: b
        for b in score_bones(
            seg, {1: "talus", 3: "cuboid", 4: "x"}, ref, NAMES, bones=tuple(NAMES.values())
        )
    }
    assert s["talus"].status == "merged" and s["talus"].detail == "navicular"
    assert s["navicular"].status == "merged"
    assert s["cuboid"].status == "split"
    s = score_bones(
        ref, {1: "navicular", 2: "talus", 3: "cuboid"}, ref, NAMES, bones=tuple(NAMES.values())
    )
    assert [b.status for b in s] == ["misnamed", "misnamed", "correct"]
    s = score_bones(np.zeros_like(ref), {}, ref, NAMES, bones=("talus",))
    assert s[0].status == "missing"


def _ball(radius_mm, spacing, n=48):
    g = (np.indices((n, n, n)).T - (n - 1) / 2).T * np.asarray(spacing)[:, None, None, None]
    return np.sqrt((g**2).sum(axis=0)) <= radius_mm


def test_surface_distance_of_concentric_balls_is_the_radius_gap():
    sp = (0.5, 0.5, 0.5)
    a, b = _ball(8.0, sp), _ball(9.0, sp)
    assert surface_distance(a, a, sp) == 0.0
    d = surface_distance(a, b, sp)
    assert abs(d - 1.0) < 0.15, d
    assert surface_distance(b, a, sp) == d  # symmetric
    # the same voxels with twice the spacing: twice the distance
    assert abs(surface_distance(a, b, (1.0, 1.0, 1.0)) - 2 * d) < 1e-9
    assert surface_distance(a, np.zeros_like(a), sp) == np.inf


def test_bone_surface_distance_of_a_slab_shifted_along_a_coarse_axis():
    ref = _ref()
    seg = np.roll(ref, 1, axis=2)  # every bone one voxel (2 mm) along axis 2
    msd = bone_surface_distances(seg, NAMES, ref, NAMES, (1.0, 1.0, 2.0), bones=("talus",))
    # the two end faces move 2 mm; the side faces share most voxels (0 mm)
    assert 0.0 < msd["talus"] < 2.0
    assert bone_surface_distances(ref, NAMES, ref, NAMES, (1, 1, 2), bones=("talus",)) == {
        "talus": 0.0
    }


def _ball_ct():
    """A 700 HU ball (radius 8 mm) in 40 HU tissue, blurred like a CT (sigma 0.7 mm)."""
    from scipy import ndimage

    z, y, x = np.mgrid[:32, :32, :32]
    r = np.sqrt((z - 15.6) ** 2 + (y - 16.2) ** 2 + (x - 15.9) ** 2)
    return ndimage.gaussian_filter(np.where(r <= 8.0, 700.0, 40.0), 0.7).astype(np.float32)


def test_edge_ceiling_is_one_for_the_rules_own_decision_and_lower_a_voxel_off():
    from scipy import ndimage

    from biofoot.imaging.segment.regions import EDGE_FRACTION, SOFT_HU

    hu = _ball_ct()
    peak = ndimage.maximum_filter(hu, size=5)  # PEAK_MM 2 mm at 1 mm
    own = (hu >= np.maximum(SOFT_HU + EDGE_FRACTION * (peak - SOFT_HU), 250.0)).astype(np.uint8)
    names = {1: "talus"}
    assert edge_ceiling(hu, (1.0, 1.0, 1.0), own, names, bone_hu=250.0)["talus"] == 1.0
    # a reference one voxel too large: the rule does not take its outer layer
    big = ndimage.binary_dilation(own, ndimage.generate_binary_structure(3, 1)).astype(np.uint8)
    d = edge_ceiling(hu, (1.0, 1.0, 1.0), big, names, bone_hu=250.0)["talus"]
    n, m = int(own.sum()), int(big.sum())
    assert abs(d - 2 * n / (n + m)) < 1e-9 and d < 0.9

"""Bone-by-bone scoring (biofoot.imaging.segment.evaluate) on small synthetic label maps."""

from __future__ import annotations

import numpy as np

from biofoot.imaging.segment.evaluate import count_correct, format_scores, score_bones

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

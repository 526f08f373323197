"""Markers from the atlas labels carried onto a foot (pipeline.prior_markers)."""

import numpy as np

from biofoot.imaging.segment.pipeline import PRIOR_DEPTH_MM, marker_pieces, prior_markers
from biofoot.imaging.segment.regions import JOINT_SHEET
from biofoot.imaging.segment.seeds import Seed


def _bone_cut_by_sheets():
    """A 40 x 12 x 12 mm bone (label 1) at 1 mm, a joint-like sheet across it at x = 24 and
    another 3 mm from its end (x = 36), as the sheetness of a metatarsal's canal walls cuts
    its deep marker."""
    shape = (50, 20, 20)
    lab = np.zeros(shape, np.uint8)
    lab[4:44, 4:16, 4:16] = 1
    sheet = np.zeros(shape, np.float32)
    sheet[24] = 2 * JOINT_SHEET
    sheet[38] = 2 * JOINT_SHEET
    return lab, sheet


def test_prior_marker_keeps_both_halves_of_a_bone_cut_by_a_sheet():
    lab, sheet = _bone_cut_by_sheets()
    filled = lab > 0
    hints = np.zeros(lab.shape, np.int32)
    seeds = [Seed("metatarsal_2", (10.0, 10.0, 10.0))]
    out = prior_markers(
        hints, seeds, [((10, 10, 10), "metatarsal_2")], (lab, {1: "metatarsal_2"}), filled,
        sheet, (1.0, 1.0, 1.0),
    )  # fmt: skip
    rows = np.flatnonzero(out.any(axis=(1, 2)))
    # the marker lies >= PRIOR_DEPTH_MM inside the label, on both sides of the sheet at 24
    assert out.max() == 1
    # (a voxel i planes inside lies i + 1 mm from the background: 2.5 mm from plane 6 on)
    assert PRIOR_DEPTH_MM == 2.5
    assert rows.min() == 6 and rows.max() == 37
    side = (out[6, 6:14, 6:14] == 1).sum()
    assert side == 64 and (out[:24] == 1).sum() == 18 * 64 and (out[25:38] == 1).sum() == 13 * 64
    # the piece beyond the sheet at 38 (3 x 64 voxels, under 20 % of the largest) is dropped
    assert not out[38:].any()
    assert not out[24].any()


def test_marker_pieces_keep_the_largest_and_those_near_its_size():
    assert list(marker_pieces([190, 164, 2, 7], (1.0, 1.0, 1.0))) == [1, 2]
    # 0.4 mm voxels: 164 voxels are 10.5 mm^3, under the volume floor
    assert list(marker_pieces([190, 164], (0.4, 0.4, 0.4))) == [1]
    assert list(marker_pieces([5], (1.0, 1.0, 1.0))) == [1]

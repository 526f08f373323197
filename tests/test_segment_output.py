"""Per-label surfaces of the segmentation output (voxel volume kept on thin pieces)."""

from __future__ import annotations

import numpy as np
import pytest

from biofoot.imaging.segment.output import _pieces_surface
from biofoot.imaging.surfaces import mask_surface


@pytest.mark.parametrize("neck", [3, 5, 8])
def test_thin_neck_keeps_both_ends(neck):
    """Two 6-voxel cubes joined by a 1-voxel rod: one face-connected piece. The blurred
    indicator breaks at the rod and the repair keeps the largest body, so the plain surface
    holds one cube; the label surface is within 2 % of the voxel volume, one closed body."""
    m = np.zeros((30, 30, 40), bool)
    m[5:11, 5:11, 5:11] = True
    m[5:11, 5:11, 11 + neck : 17 + neck] = True
    m[7, 7, 11 : 11 + neck] = True
    plain = mask_surface(m, np.eye(4), target_faces=2000)
    assert plain.volume < 0.6 * m.sum()  # what the fallback is for
    got = _pieces_surface(m, np.eye(4), 2000, "two cubes")
    assert got.is_watertight and got.volume > 0
    assert abs(got.volume - m.sum()) <= 0.02 * m.sum()

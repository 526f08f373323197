"""Skin envelope: thin objects lying on the skin (wires, tubes, markers) are detached."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from biofoot.imaging.segment.masks import SKIN_HU, detach_objects, skin_mask


def _grid(shape, spacing):
    return np.stack(
        np.meshgrid(
            *[np.arange(n) * s for n, s in zip(shape, spacing, strict=True)], indexing="ij"
        ),
        axis=-1,
    )


@pytest.mark.parametrize("spacing", [(1.0, 1.0, 1.0), (0.5, 0.8, 0.8), (1.25, 0.4, 0.4)])
def test_tube_on_the_heel_is_removed_and_the_foot_kept(spacing):
    """A 3 mm tube pressed 0.7 mm into the bottom of an ellipsoidal 'heel' (the VHF's right heel
    rests on one) joins the skin at the threshold; the opening removes it but for a fillet where it
    meets the heel, and keeps the heel to within a rounding of its rim."""
    shape = tuple(round(d / s) for d, s in zip((70.0, 60.0, 60.0), spacing, strict=True))
    p = _grid(shape, spacing)
    c = np.array([35.0, 30.0, 32.0])
    heel = (((p - c) / np.array([30.0, 22.0, 20.0])) ** 2).sum(-1) <= 1.0
    # tube along axis 0 under the heel (axis 2 = up): centre 1.5 - 0.7 mm below the lowest point
    low = c[2] - 20.0
    tube = (p[..., 1] - 30.0) ** 2 + (p[..., 2] - (low - 0.8)) ** 2 <= 1.5**2
    hu = np.where(heel, 40.0, -1000.0)
    hu = np.where(tube, 800.0, hu).astype(np.float32)
    raw = skin_mask(hu)
    assert (raw & tube & ~heel).sum() > 0.9 * (tube & ~heel).sum()  # the threshold joins it
    skin = detach_objects(raw, spacing)
    outside = tube & ~heel
    kept = skin & outside
    # all that is left of it is the fillet where it meets the heel (within the 2 mm radius of
    # the heel); the lowest skin point (the support plane of a foot model) is at most 1.2 mm
    # under the heel's (the fillet of a tube pressed 0.7 mm in), where the raw envelope's is
    # the tube's bottom, 2.3 mm under it
    near = ndimage.distance_transform_edt(~heel, sampling=spacing)
    assert near[kept].max(initial=0.0) <= 2.0
    z = p[..., 2]
    assert z[raw].min() < z[heel].min() - 1.5
    assert z[skin].min() >= z[heel].min() - 1.2
    # the heel itself: at least 99 % kept, nothing added
    assert (skin & heel).sum() >= 0.99 * heel.sum()
    assert not (skin & ~raw).any()


def test_cut_face_of_the_leg_is_kept():
    """A leg cut by the end of the scan keeps its whole cut face (outside the block counts as
    tissue), and a foot with nothing attached comes back unchanged but for its convex rims."""
    spacing = (1.0, 1.0, 1.0)
    p = _grid((60, 50, 50), spacing)
    leg = ((p[..., 1] - 25.0) ** 2 + (p[..., 2] - 25.0) ** 2 <= 12.0**2) & (p[..., 0] >= 10.0)
    hu = np.where(leg, 40.0, -1000.0).astype(np.float32)
    raw = skin_mask(hu)
    skin = detach_objects(raw, spacing)
    np.testing.assert_array_equal(skin[-1], raw[-1])  # the cut face at the block's end
    assert skin.sum() >= 0.98 * raw.sum()


def test_no_opening_and_all_thin():
    m = np.zeros((10, 10, 10), bool)
    m[5, 5, :] = True  # a wire only: thinner than the ball everywhere
    assert np.array_equal(detach_objects(m, (1.0, 1.0, 1.0)), m)
    assert np.array_equal(detach_objects(m, (1.0, 1.0, 1.0), radius_mm=0.0), m)
    assert SKIN_HU < 0

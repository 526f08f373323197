"""The synthetic foot phantom: exact truth, plausible CT numbers, determinism."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import ndimage

from biofoot.errors import InputError
from biofoot.imaging import make_phantom
from biofoot.imaging.phantom import BONE_NAMES, HU_CANCELLOUS, foot_bones, skin_sdf
from biofoot.imaging.shapes import Capsule, Ellipsoid, rotation, signed_gap

#: Joints of the phantom (bone pairs separated by the joint gap).
JOINTS = [
    ("calcaneus", "talus"),
    ("calcaneus", "cuboid"),
    ("talus", "tibia"),
    ("talus", "fibula"),
    ("talus", "navicular"),
    ("navicular", "medial_cuneiform"),
    ("navicular", "intermediate_cuneiform"),
    ("navicular", "lateral_cuneiform"),
    ("medial_cuneiform", "metatarsal_1"),
    ("intermediate_cuneiform", "metatarsal_2"),
    ("lateral_cuneiform", "metatarsal_3"),
    ("cuboid", "metatarsal_4"),
    ("cuboid", "metatarsal_5"),
]


def test_names_and_labels(phantom):
    assert tuple(phantom.names.values()) == BONE_NAMES
    assert len(BONE_NAMES) >= 12
    present = set(np.unique(phantom.labels)) - {0}
    assert present == set(phantom.names)


def test_each_bone_is_one_component_with_the_exact_volume(phantom):
    for lab, name in phantom.names.items():
        mask = phantom.labels == lab
        _, n = ndimage.label(mask)
        assert n == 1, name
        # voxel-centre sampling of a smooth solid at 1 mm: within 2.5 % of the analytic volume
        assert mask.sum() == pytest.approx(phantom.volumes_mm3[name], rel=0.025), name


def test_analytic_volumes():
    e = Ellipsoid((0, 0, 0), (3.0, 2.0, 1.0), rotation(30, 20))
    assert e.volume == pytest.approx(8 * np.pi)
    # Monte Carlo check of the inside test against the exact volume
    rng = np.random.default_rng(1)
    p = rng.uniform(-3, 3, size=(400_000, 3))
    assert e.inside(p).mean() * 216 == pytest.approx(e.volume, rel=0.01)
    c = Capsule((0, 0, 0), (10, 0, 0), 2.0)
    assert c.volume == pytest.approx(np.pi * 4 * 10 + 4 / 3 * np.pi * 8)
    q = rng.uniform([-2, -2, -2], [12, 2, 2], size=(400_000, 3))
    assert c.inside(q).mean() * 14 * 16 == pytest.approx(c.volume, rel=0.01)


def test_joint_gaps_are_1_to_2_mm_and_bones_do_not_touch():
    bones = foot_bones()
    for a, b in JOINTS:
        assert 1.0 <= signed_gap(bones[a], bones[b]) <= 2.0, (a, b)
    for a, b in itertools.combinations(bones, 2):
        assert signed_gap(bones[a], bones[b], n=6000) >= 1.0, (a, b)


def test_bones_lie_inside_the_skin_and_skin_inside_the_grid(phantom):
    for name, s in foot_bones().items():
        assert skin_sdf(s.surface_points(4000)).max() < -1.0, name
    skin = phantom.skin
    for ax in range(3):
        assert not np.take(skin, 0, axis=ax).any() and not np.take(skin, -1, axis=ax).any()
    assert np.all(skin[phantom.labels > 0])


def test_ct_numbers(phantom):
    hu = phantom.volume.hu
    air = ~ndimage.binary_dilation(phantom.skin, iterations=3)
    assert np.mean(hu[air]) == pytest.approx(-1000, abs=5)
    core = ndimage.binary_erosion(phantom.labels == 1, iterations=4)  # calcaneus interior
    assert np.mean(hu[core]) == pytest.approx(HU_CANCELLOUS, abs=15)
    cortex = phantom.labels > 0
    assert 1200 <= np.percentile(hu[cortex], 99.5) <= 1500
    soft = ndimage.binary_erosion(phantom.skin, iterations=5) & ~ndimage.binary_dilation(
        phantom.labels > 0, iterations=3
    )
    assert -100 <= np.median(hu[soft]) <= 60


def test_deterministic_for_a_seed(phantom):
    again = make_phantom(seed=0)
    np.testing.assert_array_equal(again.volume.hu, phantom.volume.hu)
    other = make_phantom(seed=1)
    assert not np.array_equal(other.volume.hu, phantom.volume.hu)
    np.testing.assert_array_equal(other.labels, phantom.labels)


def test_left_foot_is_the_mirror_image(phantom):
    left = make_phantom(side="left")
    lab = 1
    cr = left.volume.index_to_patient(np.argwhere(left.labels == lab).mean(0, keepdims=True))
    cl = phantom.volume.index_to_patient(np.argwhere(phantom.labels == lab).mean(0, keepdims=True))
    np.testing.assert_allclose(cr * [-1, 1, 1], cl, atol=0.6)


def test_medial_is_plus_x_for_the_right_foot(phantom):
    def cx(name):
        lab = {v: k for k, v in phantom.names.items()}[name]
        return phantom.volume.index_to_patient(np.argwhere(phantom.labels == lab).mean(0))[0, 0]

    assert cx("metatarsal_1") > cx("metatarsal_5")  # big toe side is medial = patient left


def test_bad_phantom_arguments():
    with pytest.raises(InputError, match="side must be 'right' or 'left', got 'middle'"):
        make_phantom(side="middle")
    with pytest.raises(InputError, match=r"spacing must be within 0\.2\.\.3 mm, got 0"):
        make_phantom(spacing=0)

"""Bone-by-bone rigid refinement of an atlas fit (segment/local.py): a known rigid move of one
bone is recovered, the bones that did not move stay, and the carried labels follow."""

import numpy as np
from scipy.spatial.transform import Rotation

from biofoot.imaging.segment import local
from biofoot.imaging.segment.atlas import _surface_points, atlas_from_labels, transfer_labels

SHAPE = (90, 70, 60)


def dice(a, b):
    return 2.0 * (a & b).sum() / (a.sum() + b.sum())


#: three tri-axial ellipsoids (centre, radii, mm), 1.5 mm apart along axis 0 like a joint
BONES = {
    1: ((22.0, 35.0, 30.0), (14.0, 11.0, 8.0)),
    2: ((45.5, 35.0, 30.0), (8.0, 12.0, 9.0)),
    3: ((67.0, 35.0, 30.0), (12.0, 10.0, 7.0)),
}
NAMES = {1: "calcaneus", 2: "cuboid", 3: "metatarsal_4"}
#: the move of bone 2 in the "new foot": 6 degrees about a tilted axis, then a shift (mm)
TURN = Rotation.from_rotvec(np.deg2rad(6.0) * np.array([0.3, 0.5, 0.81]) / 1.0).as_matrix()
SHIFT = np.array([0.5, -2.0, 1.5])


def _labels(move=None):
    g = np.indices(SHAPE).reshape(3, -1).T.astype(float)
    out = np.zeros(len(g), np.uint8)
    for k, (c, r) in BONES.items():
        c = np.asarray(c)
        p = g
        if k == 2 and move is not None:  # where a moved voxel came from
            p = (g - c - SHIFT) @ TURN + c
        out[(((p - c) / np.asarray(r)) ** 2).sum(axis=1) <= 1.0] = k
    return out.reshape(SHAPE)


def test_refine_bones_recovers_one_moved_bone():
    aff = np.eye(4)
    ref_lab = _labels()
    new_lab = _labels(move=True)
    atlas = atlas_from_labels(
        ref_lab, NAMES, aff, (1.0, 1.0, 1.0), side="right", name="t", source="t"
    )
    target = _surface_points(new_lab > 0, aff)
    eye, one, zero, mirror = np.eye(3), 1.0, np.zeros(3), np.ones(3)
    moves = local.refine_bones(atlas, mirror, eye, one, zero, target)
    assert "cuboid" in moves
    # the recovered move against the true one, on the bone's own voxels
    pts = np.argwhere(ref_lab == 2).astype(float)
    c = np.asarray(BONES[2][0])
    truth = (pts - c) @ TURN.T + c + SHIFT
    err = np.linalg.norm(local.apply(pts, moves["cuboid"]) - truth, axis=1)
    assert err.mean() < 0.4 and err.max() < 1.0, (err.mean(), err.max())
    # the bones that did not move: no correction, or a negligible one
    for name in ("calcaneus", "metatarsal_4"):
        if name in moves:
            p = np.argwhere(ref_lab == next(k for k, n in NAMES.items() if n == name)).astype(float)
            assert np.linalg.norm(local.apply(p, moves[name]) - p, axis=1).max() < 0.5
    # undo is the inverse of apply
    np.testing.assert_allclose(local.undo(local.apply(pts, moves["cuboid"]), moves["cuboid"]), pts)
    # the carried labels follow the moved bone
    before, _ = transfer_labels(atlas, new_lab > 0, aff, eye, one, zero, mirror)
    after, _ = transfer_labels(atlas, new_lab > 0, aff, eye, one, zero, mirror, local=moves)
    d0, d1 = dice(before == 2, new_lab == 2), dice(after == 2, new_lab == 2)
    assert d1 > 0.95 and d1 > d0 + 0.05, (d0, d1)


def test_refine_bone_refuses_a_slide():
    """A bone with no target surface within reach keeps the whole-foot fit (no correction)."""
    lab = _labels()
    atlas = atlas_from_labels(
        lab, NAMES, np.eye(4), (1.0, 1.0, 1.0), side="right", name="t", source="t"
    )
    far = _surface_points(lab > 0, np.eye(4)) + np.array([0.0, 0.0, 3.0 * local.MAX_SHIFT_MM])
    moves = local.refine_bones(atlas, np.ones(3), np.eye(3), 1.0, np.zeros(3), far)
    assert moves == {}


def test_compose_applies_the_first_move_then_the_second():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(20, 3)) * 10
    first = (TURN, np.array([1.0, 2.0, 3.0]), SHIFT)
    then = (TURN.T, np.array([-4.0, 0.0, 2.0]), np.array([0.0, 1.0, -1.0]))
    want = local.apply(local.apply(pts, first), then)
    both = local.compose(first, then)
    assert np.allclose(local.apply(pts, both), want)
    assert np.allclose(local.undo(want, both), pts)
    assert np.allclose(local.apply(pts, local.compose(None, then)), local.apply(pts, then))


def test_refit_to_labels_follows_a_segmented_bone_its_joint_faces_included():
    """The new foot's bones touch (no gap for the whole-surface fit of refine_bones to see);
    once segmented, the moved bone's own label pulls the reference bone onto it."""
    aff = np.eye(4)
    ref_lab = _labels()
    new_lab = _labels(move=True)
    atlas = atlas_from_labels(
        ref_lab, NAMES, aff, (1.0, 1.0, 1.0), side="right", name="t2", source="t"
    )
    eye, one, zero, mirror = np.eye(3), 1.0, np.zeros(3), np.ones(3)
    moves = local.refit_to_labels(atlas, mirror, eye, one, zero, {}, new_lab, NAMES, aff)
    pts = np.argwhere(ref_lab == 2).astype(float)
    c = np.asarray(BONES[2][0])
    truth = (pts - c) @ TURN.T + c + SHIFT
    err = np.linalg.norm(local.apply(pts, moves["cuboid"]) - truth, axis=1)
    assert err.mean() < 0.4 and err.max() < 1.0, (err.mean(), err.max())
    for name in ("calcaneus", "metatarsal_4"):  # unmoved: at most a negligible correction
        if name in moves:
            p = np.argwhere(ref_lab == next(k for k, n in NAMES.items() if n == name))
            assert np.linalg.norm(local.apply(p, moves[name]) - p, axis=1).max() < 0.5
    # a first correction is kept and composed with the refit: starting from the true move of
    # the cuboid, the refit leaves it there
    again = local.refit_to_labels(atlas, mirror, eye, one, zero, moves, new_lab, NAMES, aff)
    err = np.linalg.norm(local.apply(pts, again["cuboid"]) - truth, axis=1)
    assert err.mean() < 0.4, err.mean()


def _leg_surface(turn_deg, hinge, axis):
    """Surface points (mm) of a tibia-like and a fibula-like cylinder above a hinge, turned by
    ``turn_deg`` about ``axis`` through ``hinge``, and a flat foot plate below (unturned)."""
    rng = np.random.default_rng(0)
    pts = []
    for centre, radius, length in (((0.0, 0.0, 30.0), 12.0, 50.0), ((22.0, 4.0, 25.0), 6.0, 45.0)):
        a = rng.uniform(0, 2 * np.pi, 1500)
        z = rng.uniform(-length / 2, length / 2, 1500)
        pts.append(np.c_[radius * np.cos(a), radius * np.sin(a), z] + centre)
        cap = rng.uniform(0, 1, (300, 2))  # the distal end cap (the joint face)
        r, phi = radius * np.sqrt(cap[:, 0]), 2 * np.pi * cap[:, 1]
        pts.append(np.c_[r * np.cos(phi), r * np.sin(phi), np.full(300, -length / 2)] + centre)
    leg = np.vstack(pts)
    turn = Rotation.from_rotvec(np.deg2rad(turn_deg) * np.asarray(axis)).as_matrix()
    leg = (leg - hinge) @ turn.T + hinge
    g = np.mgrid[-40:41:2.0, -60:61:2.0]
    plate = np.c_[g[0].ravel(), g[1].ravel(), np.full(g[0].size, -20.0)]
    return leg, plate


def test_refine_leg_turns_the_leg_back_about_the_ankle():
    """The leg turned 30 degrees over the foot (beyond one bone's 15-degree limit) is found
    from the turns tried, to 0.3 mm; a leg in place is left alone (None)."""
    from scipy.spatial import cKDTree

    hinge, axis = np.array([0.0, 0.0, -15.0]), np.array([1.0, 0.0, 0.0])
    ref_leg, _ = _leg_surface(0.0, hinge, axis)
    new_leg, plate = _leg_surface(30.0, hinge, axis)
    target = np.vstack([new_leg, plate])
    tree = cKDTree(target)
    normals = local.surface_normals(target, tree)
    assert local.refine_bone(ref_leg, tree, normals) is None  # one bone's limits refuse it
    move = local.refine_leg(ref_leg, hinge, axis, tree, normals)
    assert move is not None
    assert abs(local._angle_deg(move[0]) - 30.0) < 1.0
    assert np.sqrt(np.mean(np.sum((local.apply(ref_leg, move) - new_leg) ** 2, axis=1))) < 0.3
    same = np.vstack([ref_leg, plate])
    tree0 = cKDTree(same)
    assert local.refine_leg(ref_leg, hinge, axis, tree0, local.surface_normals(same, tree0)) is None

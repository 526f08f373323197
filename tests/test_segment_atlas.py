"""Atlas seeds (biofoot.imaging.segment.atlas): the similarity fit and seed mapping."""

from __future__ import annotations

import numpy as np

from biofoot.imaging.segment.atlas import fit, reference


def test_reference_has_14_seeds_near_its_surface():
    pts, seeds = reference()
    assert pts.shape == (4000, 3)
    assert len(seeds) == 14
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for p in seeds.values():
        assert np.all(p >= lo - 1) and np.all(p <= hi + 1)


def test_fit_recovers_a_known_similarity():
    ref, _ = reference()
    a = np.deg2rad(12.0)
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    target = 1.1 * ref @ rot.T + np.array([30.0, -20.0, 5.0])
    med, r, s, t = fit(ref, target)
    assert med < 0.5
    assert abs(s - 1.1) < 0.01
    x = s * ref @ r.T + t
    assert np.median(np.linalg.norm(x - target, axis=1)) < 0.5


def test_stored_atlases_and_the_contralateral_default():
    from biofoot.errors import InputError
    from biofoot.imaging.segment.atlas import ATLASES, DEFAULT_ATLAS, get_atlas, resolve_atlas

    for name in ATLASES:
        a = get_atlas(name)
        assert a.points.shape == (4000, 3) and len(a.seeds) == 14, name
        # every seed lies inside the reference's bounding box
        lo, hi = a.points.min(axis=0), a.points.max(axis=0)
        assert all(np.all(p >= lo) and np.all(p <= hi) for p in a.seeds.values()), name
    assert DEFAULT_ATLAS == "contralateral"
    assert resolve_atlas("contralateral", "right") == "vhf_left"
    assert resolve_atlas("contralateral", "left") == "vhf_right"
    import pytest

    with pytest.raises(InputError, match="unknown atlas"):
        resolve_atlas("nope", "right")


def test_atlas_from_labels_seeds_at_the_deepest_voxel():
    from biofoot.imaging.segment.atlas import SEED_SPACING_MM, SEEDS_PER_BONE, atlas_from_labels

    lab = np.zeros((20, 20, 40), np.uint8)
    lab[2:18, 2:18, 2:18] = 1
    lab[5:15, 5:15, 22:38] = 2
    aff = np.eye(4)
    aff[:3, 3] = (10.0, 20.0, 30.0)
    a = atlas_from_labels(
        lab,
        {1: "talus", 2: "navicular"},
        aff,
        (1, 1, 1),
        side="right",
        name="t",
        source="test",
        n_points=500,
    )
    assert a.points.shape == (500, 3)
    talus = a.seeds["talus"]  # (k, 3), the deepest first
    np.testing.assert_allclose(talus[0], np.array([9.5, 9.5, 9.5]) + aff[:3, 3], atol=0.6)
    nav = a.seeds["navicular"]  # an elongated box: the deepest anywhere on its mid-line
    np.testing.assert_allclose(nav[0, :2], [19.5, 29.5], atol=0.6)
    assert 22 + 30 + 4 <= nav[0, 2] <= 37 + 30 - 4
    for pts, k in ((talus, 1), (nav, 2)):
        assert 1 <= len(pts) <= SEEDS_PER_BONE
        ijk = np.rint(pts - aff[:3, 3]).astype(int)
        assert np.all(lab[tuple(ijk.T)] == k)  # every seed inside its bone
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        assert np.all(d[np.triu_indices(len(pts), 1)] >= SEED_SPACING_MM - 1e-9)


def test_unknown_atlas_name_is_an_input_error():
    import pytest

    from biofoot.errors import InputError
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.volume import Volume

    vol = Volume(hu=np.zeros((4, 4, 4), np.int16), spacing=(1.0, 1.0, 1.0), affine=np.eye(4))
    with pytest.raises(InputError, match="unknown atlas 'nope'"):
        segment_ct(vol, atlas="nope")


def test_fit_with_a_cut_field_of_view():
    # the target is the reference moved and cut like a cone-beam scan (toes and the tibia
    # shaft outside): with the view box, the points outside take no part and the fit holds
    ref, _ = reference()
    a = np.deg2rad(15.0)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    moved = ref @ rot.T + np.array([5.0, -8.0, 3.0])
    c = np.median(moved, axis=0)
    half = np.array([60.0, 45.0, 40.0])
    box = (c - half, c + half)
    seen = np.all((moved >= box[0]) & (moved <= box[1]), axis=1)
    assert 0.4 < seen.mean() < 0.9  # the cut is real
    med, r, s, t = fit(ref, moved[seen], box=box)
    x = s * ref @ r.T + t
    assert med < 0.5
    assert np.median(np.linalg.norm(x - moved, axis=1)) < 1.0


def test_smooth_warp_follows_a_bend():
    from biofoot.imaging.segment.deform import apply_warp, warp_field

    # a reference surface bent by a smooth field (a 6 mm sag over 150 mm): the warp brings
    # the points and an interior point to where the bend puts them
    rng = np.random.default_rng(0)
    ref = rng.uniform([-75, -20, -15], [75, 20, 15], (1500, 3))
    ref = ref[np.abs(ref[:, 2]) > 12]  # two sheets: a surface, not a volume

    def bend(p):
        return p + np.c_[0 * p[:, 0], 0 * p[:, 0], 6.0 * (1 - (p[:, 0] / 75.0) ** 2)]

    target = bend(ref)
    before = np.median(np.abs(target - ref)[:, 2])
    u = warp_field(ref, target)
    after = np.median(np.linalg.norm(ref + u - target, axis=1))
    assert before > 3.0 and after < 0.3 * before
    inner = np.array([[0.0, 0.0, 0.0]])
    assert abs(apply_warp(inner, ref, u)[0, 2] - 6.0) < 1.5


def test_label_transfer_by_a_known_similarity():
    # a reference label map, stored and read back (zlib + base64), carried onto a target moved
    # by a known rotation (90 degrees about z), translation and mirroring: the transfer puts
    # every label where the transform puts it
    from scipy import ndimage

    from biofoot.imaging.segment.atlas import (
        atlas_from_labels,
        decode_labels,
        encode_labels,
        transfer_labels,
    )

    lab = np.zeros((30, 40, 50), np.uint8)
    lab[5:20, 5:15, 5:30] = 1
    lab[5:20, 16:35, 10:40] = 2
    ref = atlas_from_labels(
        lab, {1: "talus", 2: "calcaneus"}, np.eye(4), (1, 1, 1), side="right", name="t", source="t"
    )
    assert np.array_equal(decode_labels(encode_labels(ref.labels), ref.labels.shape), ref.labels)
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    m = np.array([-1.0, 1.0, 1.0])
    t = np.array([60.0, 30.0, 3.0])
    # the target grid: voxel index = patient mm; target labels = the reference's moved there
    idx = np.argwhere(np.ones((80, 80, 60), bool))
    p = ((idx - t) @ rot) * m  # the reference position of each target voxel
    q = np.rint(p).astype(int)
    ok = np.all((q >= 0) & (q < lab.shape), axis=1)
    want = np.zeros((80, 80, 60), np.uint8)
    want[tuple(idx[ok].T)] = lab[tuple(q[ok].T)]
    assert (want == 1).sum() == (lab == 1).sum() and (want == 2).sum() == (lab == 2).sum()
    filled = ndimage.binary_dilation(want > 0)
    got, names = transfer_labels(ref, filled, np.eye(4), rot, 1.0, t, m)
    assert names == {1: "talus", 2: "calcaneus"}
    assert np.array_equal(got, want)

"""Segmentation of the real Visible Human Female feet CT (../shared/data/ct/vhf-feet)."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from biofoot.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
#: Plausible adult volumes (issue 3): calcaneus 40–90 cm^3; tibia/fibula are cut by the scan.
CALCANEUS_CM3 = (40.0, 90.0)
#: Plausible volume ranges (cm^3) used to count correctly separated bones (issue 3 typical adult
#: values, widened a little for this small elderly specimen).
PLAUSIBLE_CM3 = {
    "tibia": (25.0, 70.0),
    "fibula": (6.0, 25.0),
    "calcaneus": (40.0, 90.0),
    "talus": (20.0, 50.0),
    "navicular": (5.0, 15.0),
    # the seeded VHF cuboid is 5.5 (right) / 7.8 cm^3 (left; 5.3 / 6.4 before each region took
    # its enclosed holes, issue 13), the intermediate cuneiform 2.4
    # on the left: a small elderly female (docs/segment.md; the right cuboid likely lost a few
    # mm to the metatarsal 4 base)
    "cuboid": (4.5, 18.0),
    "medial_cuneiform": (2.0, 12.0),
    "intermediate_cuneiform": (2.0, 12.0),
    "lateral_cuneiform": (2.0, 12.0),
    "metatarsal_1": (8.0, 25.0),
    **{f"metatarsal_{k}": (2.5, 12.0) for k in range(2, 6)},
}


def plausible_bones(seg) -> set[str]:
    """Names of the 14 bones present once with a plausible volume; the metatarsals must also
    be ordered medial → lateral (right foot: LPS x decreasing) to count."""
    import numpy as np

    by = {n: k for k, n in seg.names.items()}
    ok, cx = set(), {}
    for name, (lo, hi) in PLAUSIBLE_CM3.items():
        if name not in by:
            continue
        m = seg.labels == by[name]
        if lo <= m.sum() * 1e-3 <= hi:
            ok.add(name)
        cx[name] = np.argwhere(m).mean(axis=0) @ seg.affine[:3, :3].T + seg.affine[:3, 3]
    sign = -1.0 if seg.sides == ("right",) else 1.0
    xs = [(k, cx[f"metatarsal_{k}"][0] * sign) for k in range(1, 6) if f"metatarsal_{k}" in cx]
    for (a, xa), (b, xb) in itertools.pairwise(xs):
        if not xa < xb:
            ok.discard(f"metatarsal_{a}")
            ok.discard(f"metatarsal_{b}")
    return ok


@pytest.fixture(scope="module")
def vhf(vhf_dir):
    from biofoot.imaging import read_ct

    return read_ct(vhf_dir)


@pytest.mark.realdata
@pytest.mark.slow
def test_feet_split_and_sides(vhf):
    from biofoot.imaging.segment.feet import split_feet

    feet = split_feet(vhf)
    assert [f.side for f in feet] == ["right", "left"]
    # LPS: the left foot lies at larger x
    assert feet[1].x_mm - feet[0].x_mm > 50.0
    # the split does not share voxels
    assert all(f.mask.any() for f in feet)


def _seeded(vhf, side):
    from biofoot.imaging.segment import read_seeds, segment_ct

    seeds, got = read_seeds(ROOT / "cases" / f"vhf_{side}_seeds.toml")
    assert got == side
    return segment_ct(vhf, side=side, seeds=seeds)


@pytest.fixture(scope="module")
def seeded_right(vhf):
    return _seeded(vhf, "right")


@pytest.fixture(scope="module")
def seeded_left(vhf):
    return _seeded(vhf, "left")


#: Correct bones (of 14; Dice >= 0.8 vs the seeded reference) of the default route, the
#: contralateral VHF atlas: measured 14 right, 14 left (issue 13, seventh session: 13 and 14 of
#: them at Dice >= 0.90; docs/segment.md); the issue asks right 14, left >= 12, the floors keep
#: one bone of slack.
DEFAULT_CORRECT = {"right": 13, "left": 13}


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.parametrize("side", ["right", "left"])
def test_automatic_default_vs_seeded(vhf, seeded_right, seeded_left, side):
    """Default route: atlas seeds from the OTHER foot, mirrored — never the foot's own labels."""
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.segment.evaluate import count_correct, format_scores, score_bones

    ref = seeded_right if side == "right" else seeded_left
    seg = segment_ct(vhf, side=side)
    names = set(seg.names.values())
    assert {"tibia", "fibula", "calcaneus", "metatarsal_1"} <= names
    assert any(n.startswith("phalanges_") for n in names)
    scores = score_bones(seg.labels, seg.names, ref.labels, ref.names)
    print(format_scores(scores))
    assert count_correct(scores) >= DEFAULT_CORRECT[side], format_scores(scores)
    by = {n: k for k, n in seg.names.items()}
    calc = (seg.labels == by["calcaneus"]).sum() * 1e-3
    assert CALCANEUS_CM3[0] * 0.75 <= calc <= CALCANEUS_CM3[1]
    _check_bones_one_piece_and_toes(seg)


def _check_bones_one_piece_and_toes(seg):
    """Every label is one 26-connected piece; all five toes have a phalanx group, and each
    group meets the distal end (tip) of its own metatarsal within 7 mm, nearer than any other
    group — on the VHF toes (curled, the 2nd crossing under the 3rd on the right foot) a
    straight line along the metatarsals put the 2nd toe in group 3. Measured 2.5–6.1 mm: the
    largest, 5.4–6.1 mm, at the 4th toe, whose osteopenic metatarsal head loses its faint
    distal rim to the surface peel."""
    import numpy as np
    from scipy import ndimage

    by = {n: k for k, n in seg.names.items()}
    for name, k in by.items():
        _, n = ndimage.label(seg.labels == k, np.ones((3, 3, 3), bool))
        assert n == 1, f"{name}: {n} pieces"
    assert {f"phalanges_{r}" for r in range(1, 6)} <= set(by)

    def pts(k):
        return np.argwhere(seg.labels == k) @ seg.affine[:3, :3].T + seg.affine[:3, 3]

    toes = np.vstack([pts(by[f"phalanges_{r}"]) for r in range(1, 6)])
    for r in range(1, 6):
        mt = pts(by[f"metatarsal_{r}"])
        _, _, vt = np.linalg.svd(mt - mt.mean(axis=0), full_matrices=False)
        a = vt[0] if (toes.mean(axis=0) - mt.mean(axis=0)) @ vt[0] > 0 else -vt[0]
        s = (mt - mt.mean(axis=0)) @ a
        tip = mt[s >= np.quantile(s, 0.98)].mean(axis=0)
        gaps = {
            q: float(np.linalg.norm(pts(by[f"phalanges_{q}"]) - tip, axis=1).min())
            for q in range(1, 6)
        }
        assert min(gaps, key=gaps.get) == r and gaps[r] <= 7.0, (r, gaps)


@pytest.mark.realdata
@pytest.mark.slow
def test_seeded_right_all_14(seeded_right):
    got = plausible_bones(seeded_right)
    assert got == set(PLAUSIBLE_CM3), sorted(set(PLAUSIBLE_CM3) - got)


#: Points (patient LPS mm) the one-seed-per-bone race gave to the wrong bone, checked on three
#: orthogonal slices (docs/segment.md), and the bone they lie in.
DISPUTED = {
    "right": [
        ((228.0, 287.0, 121.0), "calcaneus"),  # sustentaculum tali (it was talus)
        ((226.0, 295.0, 147.0), "talus"),  # talar body (a calcaneus seed alone took it)
        ((191.0, 289.0, 162.0), "tibia"),  # fibular notch of the tibia (it was fibula)
        ((203.0, 269.0, 83.0), "cuboid"),  # its distal cortex (it was metatarsal 4)
    ],
    "left": [
        ((283.0, 285.0, 143.0), "calcaneus"),  # above the posterior facet (it was talus)
        ((286.0, 281.0, 156.0), "talus"),
        ((291.0, 239.0, 110.0), "intermediate_cuneiform"),  # it was navicular
    ],
}


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.parametrize("side", ["right", "left"])
def test_seeded_borders_on_the_joints(seeded_right, seeded_left, side):
    """Where no joint space shows, a seeded border is the race of two floods: from one seed per
    bone the talus's flood took the sustentaculum tali across the middle facet (right, 3.8
    cm^3) and the top of the calcaneus across the posterior facet (left, 3.4 cm^3), the
    fibula's the lateral rim of the tibia (right, 2.5 cm^3), the left navicular's the base of
    the intermediate cuneiform across the naviculocuneiform joint; a second calcaneus seed
    alone then took 6.8 cm^3 of the talar body. The seed files hold two points for those
    bones."""
    import numpy as np

    seg = seeded_right if side == "right" else seeded_left
    by = {n: k for k, n in seg.names.items()}
    inv = np.linalg.inv(seg.affine)
    for point, name in DISPUTED[side]:
        ijk = np.rint(inv[:3, :3] @ point + inv[:3, 3]).astype(int)
        assert seg.labels[tuple(ijk)] == by[name], (point, name)
    cm3 = float(np.prod(seg.spacing)) * 1e-3
    vol = {n: (seg.labels == by[n]).sum() * cm3 for n in ("talus", "calcaneus", "fibula")}
    # measured right / left: talus 31.3 / 30.7, calcaneus 60.5 / 61.3, fibula 13.5 / 12.4 cm^3
    assert 28.0 <= vol["talus"] <= 35.0 and 55.0 <= vol["calcaneus"] <= 66.0, vol
    assert 11.0 <= vol["fibula"] <= 15.0, vol


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".nrrd", ".nii.gz"])
def test_label_map_file_round_trip(seeded_right, tmp_path, suffix):
    """Label map -> Slicer-readable file -> back onto the CT grid: identical labels."""
    import numpy as np

    from biofoot.imaging.segment.labelio import on_grid, read_label_map, write_label_map

    path = write_label_map(tmp_path / f"labels{suffix}", seeded_right.labels, seeded_right.affine)
    got, aff = read_label_map(path)
    back = on_grid(got, aff, seeded_right.labels.shape, seeded_right.affine)
    np.testing.assert_array_equal(back, seeded_right.labels)


@pytest.mark.realdata
@pytest.mark.slow
def test_right_foot_markers_only_floor(vhf, seeded_right):
    """Regression floor of the pure automatic markers (no atlas): measured 5 of 14 in range
    (tibia, fibula, calcaneus, medial cuneiform, metatarsal 1; the talus-sized label also
    holds the navicular), 3 of 14 correct by Dice (tibia, fibula, calcaneus)."""
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.segment.evaluate import count_correct, score_bones

    seg = segment_ct(vhf, side="right", atlas=False)
    assert len(plausible_bones(seg)) >= 5
    scores = score_bones(seg.labels, seg.names, seeded_right.labels, seeded_right.names)
    assert count_correct(scores) >= 3
    # the right foot lies at the patient's right (smaller LPS x) of the volume centre
    import numpy as np

    idx = np.argwhere(seg.labels > 0)
    assert (
        vhf.index_to_patient(idx.mean(axis=0))[0, 0]
        < vhf.index_to_patient(np.array(vhf.shape) / 2)[0, 0]
    )


@pytest.mark.realdata
def test_label_map_hint_grid_mismatch(vhf):
    import numpy as np

    from biofoot.imaging.segment import segment_ct

    with pytest.raises(InputError, match="does not match the CT grid"):
        segment_ct(vhf, label_map=np.zeros((200, 512, 511), np.uint8))


@pytest.mark.realdata
@pytest.mark.slow
def test_left_foot_seeded_all_14(seeded_left):
    got = plausible_bones(seeded_left)
    assert got == set(PLAUSIBLE_CM3), sorted(set(PLAUSIBLE_CM3) - got)


#: Joints of the tarsometatarsal row (cuneiform or cuboid, metatarsal): the labels must meet.
TMT_JOINTS = [
    ("medial_cuneiform", "metatarsal_1"),
    ("intermediate_cuneiform", "metatarsal_2"),
    ("lateral_cuneiform", "metatarsal_3"),
    ("cuboid", "metatarsal_4"),
    ("cuboid", "metatarsal_5"),
]


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.parametrize("side", ["right", "left"])
def test_seeded_tarsometatarsal_row(seeded_right, seeded_left, side):
    """Each metatarsal meets its tarsal bone (labels within 2 mm), and metatarsal 2 is at least
    70 mm long and longer than metatarsal 3 (77/71 mm right, 85/81 mm left, principal-axis
    extent). With the metatarsal seeds mid-shaft (the old seed files)
    the intermediate-cuneiform flood took the bases of metatarsals 2 and 3: the lateral
    cuneiform ended 8.6 mm short of metatarsal 3 and metatarsal 2 was 57 mm against 61 and
    68 mm for metatarsals 3 and 4."""
    import numpy as np
    from scipy.spatial import cKDTree

    seg = seeded_right if side == "right" else seeded_left
    by = {n: k for k, n in seg.names.items()}

    def pts(name):
        return np.argwhere(seg.labels == by[name]) @ seg.affine[:3, :3].T + seg.affine[:3, 3]

    for a, b in TMT_JOINTS:
        gap = cKDTree(pts(b)).query(pts(a))[0].min()
        assert gap <= 2.0, (a, b, gap)
    length = {}
    for k in range(2, 6):
        p = pts(f"metatarsal_{k}")
        _, _, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
        length[k] = float(np.ptp((p - p.mean(axis=0)) @ vt[0]))
    assert length[2] >= 70.0 and length[2] > length[3], length
    for name in ("intermediate_cuneiform", "lateral_cuneiform"):  # 2.8-4.4 cm^3 measured
        assert 1.5 <= (seg.labels == by[name]).sum() * 1e-3 <= 6.0, name

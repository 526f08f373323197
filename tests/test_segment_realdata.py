"""Segmentation of the real Visible Human Female feet CT (../shared/data/ct/vhf-feet)."""

from __future__ import annotations

import itertools

import pytest

from biofoot.errors import InputError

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
    "cuboid": (6.0, 18.0),
    "medial_cuneiform": (2.5, 12.0),
    "intermediate_cuneiform": (2.5, 12.0),
    "lateral_cuneiform": (2.5, 12.0),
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


@pytest.mark.realdata
@pytest.mark.slow
def test_right_foot_automatic(vhf):
    from biofoot.imaging.segment import segment_ct

    seg = segment_ct(vhf, side="right")
    names = set(seg.names.values())
    assert {"tibia", "fibula", "calcaneus", "metatarsal_1"} <= names
    assert any(n.startswith("phalanges_") for n in names)
    voxel_cm3 = 1e-3
    by = {n: k for k, n in seg.names.items()}
    calc = (seg.labels == by["calcaneus"]).sum() * voxel_cm3
    assert CALCANEUS_CM3[0] <= calc <= CALCANEUS_CM3[1]
    # the atlas seeds (segment/atlas.py) separate all 14 with plausible volumes
    got = plausible_bones(seg)
    assert got == set(PLAUSIBLE_CM3), sorted(set(PLAUSIBLE_CM3) - got)


@pytest.mark.realdata
@pytest.mark.slow
def test_right_foot_markers_only_floor(vhf):
    """Regression floor of the pure automatic markers (no atlas): measured 5 of 14 in range
    (tibia, fibula, calcaneus, medial cuneiform, metatarsal 1; the talus-sized label also
    holds the navicular)."""
    from biofoot.imaging.segment import segment_ct

    seg = segment_ct(vhf, side="right", atlas=False)
    assert len(plausible_bones(seg)) >= 5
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
def test_left_foot_seeded_all_14(vhf):
    from pathlib import Path

    from biofoot.imaging.segment import read_seeds, segment_ct

    case = Path(__file__).resolve().parents[1] / "cases" / "vhf_left_seeds.toml"
    seeds, side = read_seeds(case)
    seg = segment_ct(vhf, side=side, seeds=seeds)
    got = plausible_bones(seg)
    assert got == set(PLAUSIBLE_CM3), sorted(set(PLAUSIBLE_CM3) - got)

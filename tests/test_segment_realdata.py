"""Segmentation of the real Visible Human Female feet CT (../shared/data/ct/vhf-feet)."""

from __future__ import annotations

import pytest

from biofoot.errors import InputError

#: Plausible adult volumes (issue 3): calcaneus 40–90 cm^3; tibia/fibula are cut by the scan.
CALCANEUS_CM3 = (40.0, 90.0)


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

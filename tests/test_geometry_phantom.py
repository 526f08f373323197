"""Acceptance on the phantom's bones (d = 1 mm): rebuild deviation both ways, and capsules."""

from __future__ import annotations

import pytest

from biofoot.geometry import make_capsules, rebuild_bone

#: Acceptance of issue 4: share of the surface within ±0.3 mm, largest |d|, volume error.
WITHIN, MAX_ABS_MM, VOLUME_PCT = 0.97, 2.5, 0.5
BONES = ("talus", "calcaneus", "metatarsal_1", "metatarsal_5")


@pytest.fixture(scope="module")
def bones(phantom):
    from biofoot.imaging.surfaces import mask_surface

    label = {n: k for k, n in phantom.names.items()}
    names = (*BONES, "cuboid", "tibia")
    return {
        n: mask_surface(phantom.labels == label[n], phantom.volume.affine, name=n) for n in names
    }


@pytest.mark.parametrize("name", BONES)
def test_phantom_bone_rebuild_acceptance(bones, name):
    r = rebuild_bone(bones[name], 1.0, name=name).report
    assert r["solid_valid"] and r["tessellation"]["watertight"]
    assert abs(r["volume_error_pct"]) <= VOLUME_PCT
    for key in ("original_to_rebuilt", "rebuilt_to_original"):
        assert r[key]["within_0.3mm"] >= WITHIN, (name, key, r[key])
        assert r[key]["max_abs_mm"] <= MAX_ABS_MM, (name, key, r[key])


def test_phantom_capsules(bones):
    caps = make_capsules(bones, pitch=0.4)
    assert set(caps) == {"talocrural", "subtalar", "calcaneocuboid", "tarsometatarsal_5"}
    for cap in caps.values():
        assert cap.mesh.is_watertight
        assert cap.volume_mm3 > 10
        assert abs(cap.overlap_mm3) < 1e-3
        # phantom joint gaps are 1.5 mm by construction (voxel surfaces: about 0.8..2 mm)
        assert 0.5 < cap.thickness_mm["min"] < 2.0 < cap.thickness_mm["max"] <= 3.05

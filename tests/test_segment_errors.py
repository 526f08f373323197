"""Bad input to the segmentation: clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from biofoot.errors import ConfigError, InputError
from biofoot.imaging import Volume
from biofoot.imaging.segment import read_seeds, segment_ct
from biofoot.imaging.segment.masks import fill_closed


def test_threshold_finds_no_bone(phantom):
    with pytest.raises(InputError, match="no bone found"):
        segment_ct(phantom.volume, bone_hu=3000.0)


def test_ct_without_bones(phantom):
    hu = np.where(phantom.volume.hu > 150, 40, phantom.volume.hu).astype(np.int16)
    vol = Volume(hu, phantom.volume.spacing, phantom.volume.affine)
    with pytest.raises(InputError, match="no bone found"):
        segment_ct(vol)


def test_air_only_ct():
    vol = Volume(np.full((40, 40, 40), -1000, np.int16), (1, 1, 1), np.eye(4))
    with pytest.raises(InputError, match="every voxel has the value -1000"):
        segment_ct(vol)


def test_label_map_grid_mismatch(phantom):
    with pytest.raises(InputError, match="does not match the CT grid"):
        segment_ct(phantom.volume, label_map=np.zeros((5, 5, 5), np.uint8))


def test_bad_side_name(phantom):
    with pytest.raises(InputError, match="side must be one of"):
        segment_ct(phantom.volume, side="middle")


def test_seed_file_unknown_bone(tmp_path):
    p = tmp_path / "seeds.toml"
    p.write_text('side = "right"\n[points]\nfemur = [0.0, 0.0, 0.0]\n')
    with pytest.raises(ConfigError, match="unknown bone 'femur'"):
        read_seeds(p)


def test_seed_file_bad_point(tmp_path):
    p = tmp_path / "seeds.toml"
    p.write_text("[points]\ntalus = [1.0, 2.0]\n")
    with pytest.raises(ConfigError, match="list of 3"):
        read_seeds(p)


def test_seed_file_round_trip(tmp_path):
    p = tmp_path / "seeds.toml"
    p.write_text('side = "left"\nradius_mm = 3.0\n[points]\ntalus = [1.0, 2.0, 3.0]\n')
    seeds, side = read_seeds(p)
    assert side == "left"
    assert seeds[0].name == "talus" and seeds[0].point == (1.0, 2.0, 3.0)
    assert seeds[0].radius_mm == 3.0


def test_seed_file_several_points_per_bone(tmp_path):
    from biofoot.imaging.segment.seeds import seed_markers

    p = tmp_path / "seeds.toml"
    p.write_text(
        "[points]\ntalus = [5.0, 5.0, 5.0]\ncalcaneus = [[2.0, 2.0, 2.0], [12.0, 12.0, 12.0]]\n"
    )
    seeds, _ = read_seeds(p)
    assert [(s.name, s.point) for s in seeds] == [
        ("talus", (5.0, 5.0, 5.0)),
        ("calcaneus", (2.0, 2.0, 2.0)),
        ("calcaneus", (12.0, 12.0, 12.0)),
    ]
    # the points of one bone are one marker: one id, two balls
    hints, forced = seed_markers((16, 16, 16), np.eye(4), (1.0,) * 3, seeds, None, None)
    assert hints[2, 2, 2] == hints[12, 12, 12] == 2 and hints[5, 5, 5] == 1
    assert [n for _, n in forced] == ["talus", "calcaneus", "calcaneus"]
    p.write_text("[points]\ncalcaneus = [[2.0, 2.0, 2.0], [1.0, 2.0]]\n")
    with pytest.raises(ConfigError, match=r"calcaneus\[1\]' must be a list of 3"):
        read_seeds(p)


def test_fill_closed_caps_block_faces():
    # a tube open at both ends of the block is filled (capped by its own cross-section)
    m = np.zeros((6, 9, 9), bool)
    m[:, 2:7, 2:7] = True
    m[:, 3:6, 3:6] = False
    assert fill_closed(m)[:, 4, 4].all()


def test_open_joint_gaps_separates_touching_labels_only():
    import numpy as np
    from scipy import ndimage

    from biofoot.imaging.segment.gaps import open_joint_gaps

    lab = np.zeros((12, 12, 12), np.uint8)
    lab[2:10, 2:10, 2:6] = 1
    lab[2:10, 2:10, 6:10] = 2  # face contact with label 1
    lab[0, 0, 11] = 3  # isolated voxel: untouched
    out = open_joint_gaps(lab, gap=1)
    assert (out == 1).sum() == (lab == 1).sum()  # the lower label keeps everything
    assert (out == 2).sum() == (lab == 2).sum() - 64  # one layer of 8 x 8 removed
    near1 = ndimage.binary_dilation(out == 1, structure=np.ones((3, 3, 3)))
    assert not np.any(near1 & (out == 2))  # no 26-neighbour contact left
    assert out[0, 0, 11] == 3
    np.testing.assert_array_equal(open_joint_gaps(lab, gap=0), lab)

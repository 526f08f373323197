"""Corrupt or absurd inputs are refused by name, before work (issue 18)."""

from __future__ import annotations

import numpy as np
import pydicom
import pytest
import trimesh
from pydicom.dataelem import RawDataElement

from biofoot.errors import DicomError, InputError
from biofoot.imaging.dicom import read_ct, write_ct
from biofoot.imaging.volume import Volume

AFFINE = np.array([[0, 0, 0.8, 0], [0, 0.8, 0, 0], [1.5, 0, 0, 0], [0, 0, 0, 1.0]])


@pytest.fixture
def series(tmp_path):
    hu = np.arange(4 * 8 * 8, dtype=np.int16).reshape(4, 8, 8) - 100
    write_ct(Volume(hu, (1.5, 0.8, 0.8), AFFINE), tmp_path / "ct", uid_seed="t")
    return tmp_path / "ct"


def _edit(path, **values):
    ds = pydicom.dcmread(path)
    for k, v in values.items():
        setattr(ds, k, v)
    ds.save_as(path, enforce_file_format=False)


def _raw(path, keyword, text: bytes):
    """Store ``text`` undecoded as the value of ``keyword`` (a malformed value on disk)."""
    from pydicom.datadict import dictionary_VR, tag_for_keyword

    ds = pydicom.dcmread(path)
    tag = tag_for_keyword(keyword)
    text += b" " * (len(text) % 2)
    ds[tag] = RawDataElement(tag, dictionary_VR(tag), len(text), text, 0, False, True)
    ds.save_as(path, enforce_file_format=False)


@pytest.mark.parametrize(
    ("keyword", "value", "tag"),
    [
        ("RescaleSlope", b"nan", "(0028,1053)"),
        ("RescaleSlope", b"0", "(0028,1053)"),
        ("RescaleSlope", b"-1", "(0028,1053)"),
        ("RescaleIntercept", b"inf", "(0028,1052)"),
        ("RescaleIntercept", b"1e30", "(0028,1052)"),
        ("PixelSpacing", b"0\\0", "(0028,0030)"),
        ("ImagePositionPatient", b"0\xdb0\\0\\0", "(0020,0032)"),
        ("SliceThickness", b"abc", None),
    ],
)
def test_bad_header_values_name_file_and_tag(series, keyword, value, tag):
    f = sorted(series.iterdir())[2]
    _raw(f, keyword, value)
    if tag is None:  # SliceThickness is only read for a single-slice series
        read_ct(series)
        return
    with pytest.raises(DicomError) as e:
        read_ct(series)
    msg = str(e.value)
    assert msg.startswith(str(f)) and f"tag {keyword} {tag} has an unreadable value" in msg
    assert "\n" not in msg


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"Modality": "MR"}, r"Modality \(0008,0060\) is 'MR', but 'CT'"),
        ({"PhotometricInterpretation": "RGB"}, "not a greyscale CT slice"),
        ({"PixelRepresentation": 0}, "pixel format differs.*signed 0 vs 1"),
    ],
)
def test_per_slice_modality_and_pixel_format(series, values, match):
    f = sorted(series.iterdir())[1]
    _edit(f, **values)
    with pytest.raises(DicomError, match=match) as e:
        read_ct(series)
    assert str(e.value).startswith(str(f))


def test_bad_transfer_syntax_names_the_file(series):
    f = sorted(series.iterdir())[0]
    ds = pydicom.dcmread(f)
    ds.file_meta.TransferSyntaxUID = "1.2.3.4"
    ds.save_as(f, enforce_file_format=False)
    with pytest.raises(DicomError, match=r"IM00001\.dcm"):
        read_ct(series)


def _sphere(r=10.0, center=(0, 0, 0)):
    m = trimesh.creation.icosphere(3, r)
    m.apply_translation(center)
    return m


def test_two_bodies_in_one_bone_stl_are_refused():
    from biofoot.geometry.rebuild import rebuild_bone

    two = trimesh.util.concatenate([_sphere(), _sphere(center=(30, 0, 0))])
    with pytest.raises(InputError, match=r"2 separate bodies.*one bone per file"):
        rebuild_bone(two, 1.0, name="talus")


@pytest.mark.parametrize(
    ("scale", "units", "match"),
    [(10.0, "auto", "is the file in cm"), (1.0, "m", r"units='m' on a file in mm")],
)
def test_bone_extent_guards_units(scale, units, match):
    from biofoot.geometry.rebuild import rebuild_bone

    bone = trimesh.creation.capsule(height=30.0, radius=5.0)  # ~40 mm long
    bone.apply_scale(scale)
    if units == "auto":  # 392 mm: a bone in cm read as mm
        bone.apply_scale(392.0 / bone.extents.max())
    with pytest.raises(InputError, match=match):
        rebuild_bone(bone, 1.0, name="navicular", units=units)


def test_rebuild_spacing_zero_and_flat_surface():
    from biofoot.geometry.rebuild import rebuild_bone

    with pytest.raises(InputError, match="spacing must be > 0"):
        rebuild_bone(_sphere(), 0.0, name="b")
    box = trimesh.creation.box((40.0, 30.0, 10.0))
    v = box.vertices.copy()
    v[:, 2] = 0.0
    with pytest.raises(InputError, match=r"flat.*no volume"):
        rebuild_bone(trimesh.Trimesh(v, box.faces, process=False), 1.0, name="b")


def test_rebuild_memory_estimate_refuses_before_allocating(monkeypatch):
    from biofoot.geometry.rebuild import rebuild_bone

    monkeypatch.setenv("BIOFOOT_MEMORY_GB", "0.01")
    with pytest.raises(InputError, match=r"needs about .* GB of memory \(estimate\)"):
        rebuild_bone(_sphere(40.0), 1.0, name="calcaneus")


def test_seed_outside_the_volume_is_refused_with_its_coordinates():
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.segment.seeds import Seed

    vol = Volume(np.full((4, 8, 8), -1000, np.int16), (1.5, 0.8, 0.8), AFFINE)
    with pytest.raises(InputError, match=r"seed 'talus' at \(500\.0, 2\.0, 3\.0\) mm"):
        segment_ct(vol, seeds=[Seed("talus", (500.0, 2.0, 3.0))])


def test_deviation_below_threshold_warns_and_flags(caplog):
    from biofoot.geometry.rebuild import WITHIN_THRESHOLD, _flag_deviation

    rep = {"within_0.3mm": 0.496}
    _flag_deviation(rep, "talus")
    assert rep["below_threshold"] is True and rep["within_threshold"] == WITHIN_THRESHOLD
    assert "only 49.6 % of the surface within" in caplog.text
    good = {"within_0.3mm": 0.998}
    _flag_deviation(good, "talus")
    assert good["below_threshold"] is False


def test_mesh_inputs_in_cm_are_refused_before_meshing(tmp_path):
    from biofoot.model.surfaces import read_surfaces

    _sphere(400.0).export(tmp_path / "skin.stl")  # 0.8 m across: a skin in cm read as mm
    _sphere(10.0).export(tmp_path / "talus.stl")
    with pytest.raises(InputError, match=r"skin\.stl: largest extent .* is the surface in mm"):
        read_surfaces(tmp_path)
    (tmp_path / "bones.json").write_text("{not json")
    with pytest.raises(InputError, match=r"bones\.json: not a readable JSON"):
        read_surfaces(tmp_path)


def test_phantom_spacing_zero_is_a_clean_error(tmp_path, capsys):
    from biofoot.cli.main import main

    assert main(["phantom", str(tmp_path / "p"), "--spacing", "0"]) == 1
    assert "spacing' must be in 0.2..3 mm, got 0.0" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_manifest_numbers_are_checked_against_their_ranges(tmp_path):
    from biofoot.scan.manifest import load_manifest

    from biofoot import fuzz
    from biofoot.errors import ConfigError

    c = fuzz.make_corpus(tmp_path)
    c["manifest"].write_text(c["manifest"].read_text().replace("pixel_mm = 0.5", "pixel_mm = -2"))
    with pytest.raises(ConfigError, match=r"\[scale\]: key 'pixel_mm' must be in \(0, 1000\] mm"):
        load_manifest(c["manifest"])

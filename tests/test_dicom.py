"""DICOM series reading: the real VHF series, round trips, and bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pydicom
import pytest

from biofoot.errors import DicomError, SeriesChoiceError
from biofoot.imaging import list_series, read_ct
from biofoot.imaging.dicom import DicomWarning


@pytest.fixture(scope="module")
def vhf(vhf_dir):
    return read_ct(vhf_dir)


@pytest.mark.realdata
def test_vhf_geometry_and_hu(vhf):
    assert vhf.shape == (200, 512, 512)
    assert vhf.spacing == (1.0, 1.0, 1.0)
    lo, hi = vhf.extent_mm()
    assert lo[2] == 0.0 and hi[2] == 199.0
    assert vhf.hu_range() == (-1024.0, 1747.0)
    assert vhf.hu.dtype == np.int16


@pytest.mark.realdata
def test_vhf_slices_ordered_by_position_not_name(vhf, vhf_dir):
    # plane k lies at z = k mm; file names do not sort that way
    z = [
        float(pydicom.dcmread(f, stop_before_pixels=True).ImagePositionPatient[2])
        for f in vhf.meta["files"]
    ]
    assert z == [float(k) for k in range(200)]
    assert sorted(vhf.meta["files"]) != list(vhf.meta["files"])
    # one slice against a direct read of its file, rescale applied
    ds = pydicom.dcmread(vhf.meta["files"][120])
    ref = ds.pixel_array * float(ds.RescaleSlope) + float(ds.RescaleIntercept)
    np.testing.assert_array_equal(vhf.hu[120], ref)
    # index -> patient mapping: plane k, row r, col c -> (c, r, k) mm
    np.testing.assert_allclose(vhf.index_to_patient([[5, 7, 9]]), [[9, 7, 5]])


@pytest.fixture(scope="module")
def vhf_files(vhf_dir):
    return sorted(
        vhf_dir.iterdir(),
        key=lambda f: float(pydicom.dcmread(f, stop_before_pixels=True).ImagePositionPatient[2]),
    )


@pytest.fixture
def small(vhf_files, tmp_path) -> list[Path]:
    """12 consecutive VHF slices copied into a tmp folder, names in reverse z order."""
    d = tmp_path / "ct"
    d.mkdir()
    return [Path(shutil.copy(f, d / f"s{12 - k:03d}.dcm")) for k, f in enumerate(vhf_files[:12])]


def _edit(path: Path, **attrs) -> None:
    ds = pydicom.dcmread(path)
    for k, v in attrs.items():
        setattr(ds, k, v)
    ds.save_as(path)


@pytest.mark.realdata
def test_small_copy_reads_and_rescale_is_per_slice(small):
    _edit(small[3], RescaleIntercept=-1000)
    vol = read_ct(small[0].parent)
    assert vol.shape == (12, 512, 512)
    raw = pydicom.dcmread(small[3]).pixel_array
    np.testing.assert_array_equal(vol.hu[3], raw.astype(int) - 1000)
    raw4 = pydicom.dcmread(small[4]).pixel_array
    np.testing.assert_array_equal(vol.hu[4], raw4.astype(int) - 1024)


@pytest.mark.realdata
def test_bad_mixed_orientation(small):
    _edit(small[5], ImageOrientationPatient=[1, 0, 0, 0, 0.8, 0.6])
    with pytest.raises(DicomError, match=rf"{small[5].name}.*mixed orientations"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_rows_columns(small):
    _edit(small[2], Rows=256)
    with pytest.raises(DicomError, match=rf"{small[2].name}.*Rows x Columns 256 x 512"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_pixel_spacing(small):
    _edit(small[7], PixelSpacing=[0.9, 0.9])
    with pytest.raises(DicomError, match=rf"{small[7].name}.*PixelSpacing"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_missing_slice_reports_gap_position(small):
    small[6].unlink()
    with pytest.raises(DicomError, match=r"gap.*5\.000 mm.*7\.000 mm.*1 slice\(s\) missing"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_non_uniform_spacing(small):
    pos = [float(v) for v in pydicom.dcmread(small[4]).ImagePositionPatient]
    _edit(small[4], ImagePositionPatient=[pos[0], pos[1], pos[2] + 0.3])
    with pytest.raises(
        DicomError, match=rf"{small[4].name}: non-uniform slice spacing: step 1\.3000 mm"
    ):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_duplicate_position(small):
    dup = small[0].parent / "dup.dcm"
    shutil.copy(small[8], dup)
    _edit(dup, SOPInstanceUID=pydicom.uid.generate_uid())
    with pytest.raises(DicomError, match=r"duplicate slice position 8\.000 mm"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_modality_refused_or_warned(small):
    for f in small:
        _edit(f, Modality="MR")
    with pytest.raises(DicomError, match=r"Modality is 'MR', expected 'CT'"):
        read_ct(small[0].parent)
    with pytest.warns(DicomWarning, match="reading it as CT anyway"):
        vol = read_ct(small[0].parent, allow_non_ct=True)
    assert vol.shape[0] == 12


@pytest.mark.realdata
def test_non_dicom_files_are_skipped_with_a_warning(small):
    (small[0].parent / "README.txt").write_text("not a dicom file")
    with pytest.warns(DicomWarning, match=r"skipped 1 .*README\.txt"):
        vol = read_ct(small[0].parent)
    assert vol.shape[0] == 12


@pytest.mark.realdata
def test_bad_truncated_file_is_refused(small):
    data = small[9].read_bytes()
    small[9].write_bytes(data[: len(data) // 2])
    with pytest.raises(DicomError, match=rf"{small[9].name}.*truncated"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_compressed_without_decoder_names_package(small):
    from pydicom.encaps import encapsulate
    from pydicom.uid import JPEG2000Lossless

    ds = pydicom.dcmread(small[1])
    ds.file_meta.TransferSyntaxUID = JPEG2000Lossless
    ds.PixelData = encapsulate([b"\xff\x4f\xff\x51" + b"\x00" * 64])
    ds["PixelData"].VR = "OB"
    ds.save_as(small[1], enforce_file_format=True)
    with pytest.raises(DicomError, match=rf"{small[1].name}.*compressed.*pylibjpeg"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_missing_position(small):
    ds = pydicom.dcmread(small[3])
    del ds.ImagePositionPatient
    ds.save_as(small[3])
    with pytest.raises(DicomError, match=rf"{small[3].name}: missing ImagePositionPatient"):
        read_ct(small[0].parent)


@pytest.mark.realdata
def test_bad_sheared_stack(small):
    pos = [float(v) for v in pydicom.dcmread(small[10]).ImagePositionPatient]
    _edit(small[10], ImagePositionPatient=[pos[0] + 2.0, pos[1], pos[2]])
    with pytest.raises(DicomError, match=rf"{small[10].name}.*in-plane"):
        read_ct(small[0].parent)


def test_bad_empty_and_missing_folder(tmp_path):
    with pytest.raises(DicomError, match="folder is empty"):
        read_ct(tmp_path)
    with pytest.raises(DicomError, match="no such file or folder"):
        read_ct(tmp_path / "nope")
    (tmp_path / "a.txt").write_text("x")
    with pytest.warns(DicomWarning), pytest.raises(DicomError, match="no DICOM image files"):
        read_ct(tmp_path)


@pytest.mark.realdata
def test_several_series_need_a_choice(small, tmp_path):
    other = small[0].parent
    uid2 = pydicom.uid.generate_uid()
    for f in small[6:]:
        _edit(f, SeriesInstanceUID=uid2, SeriesNumber=7)
    series = list_series(other)
    assert [len(s.files) for s in series] == [6, 6]
    with pytest.raises(SeriesChoiceError, match=r"holds 2 series.*\[0\].*\[1\].*#7"):
        read_ct(other)
    assert read_ct(other, series=1).meta["series_uid"] == uid2
    assert read_ct(other, series=uid2).shape[0] == 6
    with pytest.raises(SeriesChoiceError, match="no series with UID"):
        read_ct(other, series="1.2.3")
    with pytest.raises(SeriesChoiceError, match="index 5 out of range"):
        read_ct(other, series=5)


def test_phantom_dicom_round_trip_is_exact(phantom, phantom_dicom):
    vol = read_ct(phantom_dicom)
    assert vol.shape == phantom.volume.shape
    np.testing.assert_array_equal(vol.hu, phantom.volume.hu)  # within 1 HU: here exactly
    np.testing.assert_allclose(vol.affine, phantom.volume.affine, atol=1e-6)
    assert vol.spacing == phantom.volume.spacing
    assert vol.meta["modality"] == "CT"

"""Reading and writing CT DICOM series (pydicom).

Policy for awkward files in a series folder (documented in the README):

* files that are not DICOM at all (no ``DICM`` preamble: README, thumbnails) and DICOM objects
  without pixel data (DICOMDIR, reports) are **skipped** with a :class:`DicomWarning` that lists
  them;
* a DICOM file that cannot be parsed or whose pixel data is shorter than its header promises
  (truncated) is **refused** with :class:`~biofoot.errors.DicomError` naming the file, since
  silently dropping a slice would corrupt the volume;
* a modality other than CT is refused unless ``allow_non_ct=True`` (then it warns).
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import DicomError, SeriesChoiceError
from biofoot.imaging import dicom_tags as tags
from biofoot.imaging.dicom_tags import tag_value
from biofoot.imaging.volume import Volume
from biofoot.progress import track

log = logging.getLogger(__name__)

#: Relative tolerance on slice spacing (fraction of the median spacing).
SPACING_RTOL = 0.01
#: Absolute tolerance (mm) when comparing pixel spacings, and (unitless) orientation cosines.
GEOM_ATOL = 1e-4
#: Python packages that decode compressed DICOM pixel data.
DECODER_HINT = (
    "install a decoder: pip install 'biofoot[dicom-codecs]' "
    "(pylibjpeg, pylibjpeg-libjpeg, pylibjpeg-openjpeg) or python-gdcm"
)


class DicomWarning(UserWarning):
    """Files skipped or unusual metadata accepted while reading a series."""


@dataclass(frozen=True)
class SeriesInfo:
    """One DICOM series found in a folder.

    Attributes
    ----------
    uid : str
        SeriesInstanceUID.
    number : int or None
        SeriesNumber.
    description : str
        SeriesDescription (may be empty).
    modality : str
        Modality of the first file (``CT`` expected).
    files : tuple of Path
        The image files of the series, in no particular order.
    """

    uid: str
    number: int | None
    description: str
    modality: str
    files: tuple[Path, ...]

    def label(self) -> str:
        """One-line description used in messages and ``biofoot info``."""
        desc = f" '{self.description}'" if self.description else ""
        return f"#{self.number} {self.modality}{desc} uid={self.uid} ({len(self.files)} files)"


def _candidate_files(folder: Path) -> list[Path]:
    if folder.is_file():
        return [folder]
    if not folder.is_dir():
        raise DicomError(f"{folder}: no such file or folder")
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    if not files:
        raise DicomError(f"{folder}: folder is empty, expected DICOM files")
    return files


def _read_headers(files: Sequence[Path]) -> tuple[list[tuple[Path, object]], list[Path]]:
    import pydicom
    from pydicom.errors import InvalidDicomError

    headers, skipped = [], []
    for f in track(files, "reading DICOM headers", total=len(files)):
        try:
            ds = pydicom.dcmread(f, stop_before_pixels=True)
        except InvalidDicomError:
            skipped.append(f)
            continue
        except Exception as exc:  # truncated or corrupt header: refuse, naming the file
            raise DicomError(f"{f}: unreadable or truncated DICOM file ({_line(exc)})") from exc
        headers.append((f, ds))
    return headers, skipped


def _has_pixels(path: Path) -> bool:
    """True if the file holds a (7FE0,0010) Pixel Data element (cheap: deferred read)."""
    import pydicom

    try:
        ds = pydicom.dcmread(path, defer_size=64, specific_tags=[(0x7FE0, 0x0010)])
    except Exception as exc:  # a corrupt file: refuse it, naming it
        raise DicomError(f"{path}: unreadable or truncated DICOM file ({_line(exc)})") from exc
    return (0x7FE0, 0x0010) in ds


def _group_series(headers: list[tuple[Path, object]]) -> list[SeriesInfo]:
    groups: dict[str, list[tuple[Path, object]]] = {}
    for f, ds in headers:
        groups.setdefault(_series_uid(ds, f), []).append((f, ds))
    out = []
    for uid, items in groups.items():
        f0, ds0 = items[0]
        out.append(
            SeriesInfo(
                uid=uid,
                number=tag_value(ds0, "SeriesNumber", f0, kind="int", default=None, lo=-(2**31)),
                description=tag_value(ds0, "SeriesDescription", f0, kind="str", default=""),
                modality=tag_value(ds0, "Modality", f0, kind="str", default=""),
                files=tuple(sorted(f for f, _ in items)),
            )
        )
    out.sort(key=lambda s: (s.number if s.number is not None else 1 << 30, s.uid))
    return out


def _image_headers(path: str | os.PathLike[str]) -> tuple[list[tuple[Path, object]], list[Path]]:
    headers, skipped = _read_headers(_candidate_files(Path(path)))
    keep = []
    for f, ds in headers:
        if "ImagePositionPatient" not in ds and "Rows" not in ds and not _has_pixels(f):
            skipped.append(f)  # DICOMDIR, structured report...: not an image
        else:
            keep.append((f, ds))
    if skipped:
        names = ", ".join(p.name for p in skipped[:10]) + (" ..." if len(skipped) > 10 else "")
        warnings.warn(
            f"{path}: skipped {len(skipped)} non-DICOM or non-image file(s): {names}",
            DicomWarning,
            stacklevel=3,
        )
    if not keep:
        raise DicomError(f"{path}: no DICOM image files found")
    return keep, skipped


def list_series(path: str | os.PathLike[str]) -> list[SeriesInfo]:
    """List the DICOM image series in a folder, ordered by SeriesNumber then UID.

    Parameters
    ----------
    path : path-like
        Folder holding DICOM files (not searched recursively), or a single file.
    """
    headers, _ = _image_headers(path)
    return _group_series(headers)


def _choose(series: list[SeriesInfo], choice: str | int | None, path: object) -> SeriesInfo:
    listing = "; ".join(f"[{i}] {s.label()}" for i, s in enumerate(series))
    if choice is None:
        if len(series) == 1:
            return series[0]
        raise SeriesChoiceError(
            f"{path}: holds {len(series)} series, choose one with --series INDEX|UID (in a case "
            f"file: [stages.ct] series): {listing}"
        )
    if isinstance(choice, int) or (isinstance(choice, str) and choice.isdigit()):
        i = int(choice)
        if not 0 <= i < len(series):
            raise SeriesChoiceError(f"{path}: series index {i} out of range: {listing}")
        return series[i]
    for s in series:
        if s.uid == choice:
            return s
    raise SeriesChoiceError(f"{path}: no series with UID {choice!r}: {listing}")


def _series_uid(ds: object, f: Path) -> str:
    return tag_value(ds, "SeriesInstanceUID", f, kind="str")


#: Range of each geometry tag: (lo, hi, open_lo).
_GEOMETRY = {
    "ImageOrientationPatient": (-1.001, 1.001, False),
    "PixelSpacing": (0.0, 1e3, True),
    "ImagePositionPatient": (-tags.MAX_ABS, tags.MAX_ABS, False),
}


def _floats(ds: object, name: str, n: int, f: Path) -> np.ndarray:
    lo, hi, open_lo = _GEOMETRY[name]
    return np.asarray(tag_value(ds, name, f, n=n, lo=lo, hi=hi, open_lo=open_lo), float)


def _shape(ds: object, f: Path) -> tuple[int, int]:
    return (
        tag_value(ds, "Rows", f, kind="int", lo=1, hi=65535),
        tag_value(ds, "Columns", f, kind="int", lo=1, hi=65535),
    )


def _check_geometry(items: list[tuple[Path, object]]) -> tuple[np.ndarray, np.ndarray, list]:
    """Return (iop (6,), pixel spacing (2,), sorted [(pos, file, ds)]) after the checks."""
    f0, ds0 = items[0]
    iop0 = _floats(ds0, "ImageOrientationPatient", 6, f0)
    ps0 = _floats(ds0, "PixelSpacing", 2, f0)
    shape0 = _shape(ds0, f0)
    normal = np.cross(iop0[:3], iop0[3:])
    if not np.isclose(np.linalg.norm(normal), 1.0, atol=1e-3):
        raise DicomError(f"{f0}: ImageOrientationPatient {list(iop0)} is not two unit vectors")
    placed = []
    for f, ds in items:
        iop = _floats(ds, "ImageOrientationPatient", 6, f)
        if not np.allclose(iop, iop0, atol=GEOM_ATOL):
            raise DicomError(
                f"{f}: mixed orientations: ImageOrientationPatient {list(iop)} differs from "
                f"{list(iop0)} in {f0.name}"
            )
        shape = _shape(ds, f)
        if shape != shape0:
            raise DicomError(
                f"{f}: Rows x Columns {shape[0]} x {shape[1]} differ from "
                f"{shape0[0]} x {shape0[1]} in {f0.name}"
            )
        ps = _floats(ds, "PixelSpacing", 2, f)
        if not np.allclose(ps, ps0, atol=GEOM_ATOL):
            raise DicomError(f"{f}: PixelSpacing {list(ps)} differs from {list(ps0)} in {f0.name}")
        pos = _floats(ds, "ImagePositionPatient", 3, f)
        placed.append((float(pos @ normal), pos, f, ds))
    placed.sort(key=lambda t: t[0])
    return iop0, ps0, placed


def _check_spacing(placed: list, rtol: float) -> float:
    """Check duplicates, gaps and uniformity of slice positions; return the slice spacing (mm)."""
    if len(placed) == 1:
        return tag_value(
            placed[0][3], "SliceThickness", placed[0][2], default=1.0, lo=0.0, open_lo=True
        )
    d = np.array([p[0] for p in placed])
    steps = np.diff(d)
    tiny = 1e-3
    dup = np.flatnonzero(steps < tiny)
    if dup.size:
        i = dup[0]
        raise DicomError(
            f"{placed[i + 1][2]}: duplicate slice position {d[i + 1]:.3f} mm along the normal, "
            f"same as {placed[i][2].name}"
        )
    step = float(np.median(steps))
    # a gap is a step that is (close to) a whole multiple >= 2 of the typical step
    ratio = steps / step
    for i in np.flatnonzero(ratio > 1.5):
        missing = round(ratio[i]) - 1
        raise DicomError(
            f"{placed[i + 1][2]}: gap in the series between position {d[i]:.3f} mm "
            f"({placed[i][2].name}) and {d[i + 1]:.3f} mm ({placed[i + 1][2].name}): "
            f"step {steps[i]:.3f} mm vs {step:.3f} mm, about {missing} slice(s) missing"
        )
    bad = np.flatnonzero(np.abs(steps - step) > rtol * step)
    if bad.size:
        i = bad[0]
        raise DicomError(
            f"{placed[i + 1][2]}: non-uniform slice spacing: step {steps[i]:.4f} mm from "
            f"{placed[i][2].name} differs from the median {step:.4f} mm by more than "
            f"{rtol * 100:.1f} %"
        )
    return step


def _slice_pixels(f: Path, shape: tuple[int, int]) -> tuple[np.ndarray, float, float]:
    import pydicom

    try:
        ds = pydicom.dcmread(f)
    except Exception as exc:
        raise DicomError(f"{f}: unreadable or truncated DICOM file ({_line(exc)})") from exc
    ts = tags.transfer_syntax(ds, f)
    tags.pixel_format(ds, f)
    slope, intercept = tags.rescale(ds, f)
    try:
        arr = ds.pixel_array
    except (RuntimeError, NotImplementedError, ImportError) as exc:
        if ts is not None and ts.is_compressed:
            raise DicomError(
                f"{f}: pixel data is compressed ({ts.name}, {ts}) and no decoder is installed: "
                f"{DECODER_HINT}"
            ) from exc
        raise DicomError(f"{f}: cannot decode pixel data ({_line(exc)})") from exc
    except Exception as exc:  # pydicom raises many types on corrupt pixel data
        raise DicomError(f"{f}: truncated or invalid pixel data ({_line(exc)})") from exc
    if arr.shape != shape:
        raise DicomError(f"{f}: pixel array shape {arr.shape} differs from Rows x Columns {shape}")
    return arr, slope, intercept


def _line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:200]


def _rescale(raw: list[np.ndarray], rescale: np.ndarray) -> np.ndarray:
    """Apply per-slice slope/intercept slice by slice (no full-volume temporaries).

    int16 when every slope and intercept is an integer and the HU range fits, else float32.
    """
    shape = (len(raw), *raw[0].shape)
    integral = bool(np.all(rescale == np.round(rescale)))
    if integral:
        lims = [
            (float(a.min()) * m + b, float(a.max()) * m + b)
            for a, (m, b) in zip(raw, rescale, strict=True)
        ]
        lo = min(min(t) for t in lims)
        hi = max(max(t) for t in lims)
        integral = np.iinfo(np.int16).min <= lo and hi <= np.iinfo(np.int16).max
    out = np.zeros(shape, np.int16 if integral else np.float32)
    for k, (a, (m, b)) in enumerate(zip(raw, rescale, strict=True)):
        if integral:
            out[k] = a.astype(np.int32) * int(m) + int(b)
        else:
            out[k] = a.astype(np.float32) * np.float32(m) + np.float32(b)
    return out


def read_ct(
    path: str | os.PathLike[str],
    series: str | int | None = None,
    *,
    allow_non_ct: bool = False,
    spacing_rtol: float = SPACING_RTOL,
) -> Volume:
    """Read a CT DICOM series into a :class:`~biofoot.imaging.volume.Volume`.

    Slices are ordered by ImagePositionPatient projected on the slice normal (never by file
    name) and RescaleSlope/RescaleIntercept are applied per slice.

    Parameters
    ----------
    path : path-like
        Folder of DICOM files (one or more series) or a single file.
    series : int or str, optional
        Index into :func:`list_series` or a SeriesInstanceUID; needed when the folder holds
        more than one series.
    allow_non_ct : bool
        Accept a modality other than CT (with a warning) instead of refusing it.
    spacing_rtol : float
        Allowed deviation of each slice step from the median step, as a fraction of it.

    Returns
    -------
    Volume
        ``hu`` of shape (planes, rows, cols): int16 when every slice's rescale is an integer
        map, else float32; spacing in mm; affine voxel index → patient LPS mm.

    Raises
    ------
    DicomError
        With the offending file named: mixed orientation/size/pixel spacing, duplicate
        positions, missing slices (gap position given), non-uniform spacing, non-CT modality,
        truncated files, compressed data without a decoder.
    SeriesChoiceError
        Several series and no (valid) choice.
    """
    headers, skipped = _image_headers(path)
    info = _choose(_group_series(headers), series, path)
    items = [(f, ds) for f, ds in headers if _series_uid(ds, f) == info.uid]
    if info.modality.upper() != "CT":
        msg = f"{items[0][0]}: Modality is {info.modality or 'missing'!r}, expected 'CT'"
        if not allow_non_ct:
            raise DicomError(msg + " (--allow-non-ct reads it anyway)")
        warnings.warn(msg + "; reading it as CT anyway", DicomWarning, stacklevel=2)
    tags.check_slices(items, info.modality)
    iop, ps, placed = _check_geometry(items)
    step = _check_spacing(placed, spacing_rtol)
    shape = _shape(placed[0][3], placed[0][2])

    raw = []
    rescale = np.zeros((len(placed), 2))
    for k, (_, _, f, _) in enumerate(track(placed, "reading DICOM pixels", total=len(placed))):
        arr, slope, intercept = _slice_pixels(f, shape)
        raw.append(arr)
        rescale[k] = slope, intercept
    hu = _rescale(raw, rescale)

    row_dir, col_dir = iop[:3], iop[3:]
    normal = np.cross(row_dir, col_dir)
    affine = np.eye(4)
    affine[:3, 0] = normal * step
    affine[:3, 1] = col_dir * ps[0]  # rows advance along the column direction cosine
    affine[:3, 2] = row_dir * ps[1]
    affine[:3, 3] = placed[0][1]
    # positions must lie on the normal through the first slice (no gantry tilt / shear)
    origin = placed[0][1]
    for _, pos, f, _ in placed[1:]:
        off = pos - origin
        inplane = off - (off @ normal) * normal
        if np.linalg.norm(inplane) > max(0.01, 0.05 * step):
            raise DicomError(
                f"{f}: ImagePositionPatient {list(pos)} is offset {np.linalg.norm(inplane):.3f} mm "
                "in-plane from the first slice (gantry tilt or sheared stack is not supported)"
            )
    ds0 = placed[0][3]
    meta = {
        "series_uid": info.uid,
        "series_number": info.number,
        "series_description": info.description,
        "modality": info.modality,
        "patient_id": tag_value(ds0, "PatientID", placed[0][2], kind="str", default=""),
        "study_uid": tag_value(ds0, "StudyInstanceUID", placed[0][2], kind="str", default=""),
        "n_slices": len(placed),
        "files": tuple(str(p[2]) for p in placed),
        "skipped_files": tuple(str(p) for p in skipped),
        "source": str(path),
    }
    log.info(
        "read %d slices of %s: shape %s, spacing %s mm",
        len(placed),
        info.uid,
        hu.shape,
        (round(step, 4), float(ps[0]), float(ps[1])),
    )
    return Volume(hu=hu, spacing=(step, float(ps[0]), float(ps[1])), affine=affine, meta=meta)


def write_ct(
    volume: Volume,
    out_dir: str | os.PathLike[str],
    *,
    series_description: str = "biofoot",
    patient_id: str = "BIOFOOT",
    uid_seed: str | None = None,
) -> list[Path]:
    """Write a volume as a CT DICOM series, one file per plane (Explicit VR Little Endian).

    HU values are rounded to integers and stored as int16 ``HU + 1024`` with RescaleIntercept
    -1024, so a read back returns the same integers. The folder is written atomically.

    Parameters
    ----------
    volume : Volume
        The CT; its affine must have orthogonal axes with the plane axis along
        ``row_dir x col_dir``.
    out_dir : path-like
        Output folder (replaced atomically if it exists).
    uid_seed : str, optional
        Makes the generated UIDs deterministic.

    Returns
    -------
    list of Path
        The written files, in plane order.
    """
    import pydicom
    from pydicom.dataset import FileDataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    from biofoot.io.atomic import atomic_dir

    hu = np.asarray(volume.hu)
    stored = np.rint(hu.astype(np.float64)) + 1024
    if stored.min() < np.iinfo(np.int16).min or stored.max() > np.iinfo(np.int16).max:
        raise DicomError(f"HU range {hu.min()}..{hu.max()} does not fit int16 storage")
    stored = stored.astype(np.int16)
    a = volume.affine
    sp = volume.spacing
    col_dir = a[:3, 1] / sp[1]
    row_dir = a[:3, 2] / sp[2]
    normal = a[:3, 0] / sp[0]
    if not np.allclose(np.cross(row_dir, col_dir), normal, atol=1e-6):
        raise DicomError("volume affine is not right-handed orthogonal; cannot write as DICOM")
    seed = uid_seed or f"{id(volume)}"

    def uid(tag: str) -> str:
        return generate_uid(entropy_srcs=[seed, tag]) if uid_seed else generate_uid()

    study, series, frame = uid("study"), uid("series"), uid("frame")
    written = []
    out_dir = Path(out_dir)
    with atomic_dir(out_dir) as tmp:
        for k in track(range(hu.shape[0]), "writing DICOM", total=hu.shape[0]):
            meta = FileMetaDataset()
            meta.MediaStorageSOPClassUID = CTImageStorage
            sop = uid(f"sop{k}")
            meta.MediaStorageSOPInstanceUID = sop
            meta.TransferSyntaxUID = ExplicitVRLittleEndian
            name = f"IM{k + 1:05d}.dcm"
            ds = FileDataset(str(tmp / name), {}, file_meta=meta, preamble=b"\0" * 128)
            ds.SOPClassUID = CTImageStorage
            ds.SOPInstanceUID = sop
            ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame
            ds.Modality = "CT"
            ds.PatientName = patient_id
            ds.PatientID = patient_id
            ds.SeriesDescription = series_description
            ds.SeriesNumber = 1
            ds.InstanceNumber = k + 1
            ds.ImageOrientationPatient = [float(f"{v:.8f}") for v in (*row_dir, *col_dir)]
            pos = a[:3, :3] @ np.array([k, 0.0, 0.0]) + a[:3, 3]
            ds.ImagePositionPatient = [float(f"{v:.6f}") for v in pos]
            ds.PixelSpacing = [float(sp[1]), float(sp[2])]
            ds.SliceThickness = float(sp[0])
            ds.Rows, ds.Columns = hu.shape[1], hu.shape[2]
            ds.SamplesPerPixel = 1
            ds.PhotometricInterpretation = "MONOCHROME2"
            ds.BitsAllocated = ds.BitsStored = 16
            ds.HighBit = 15
            ds.PixelRepresentation = 1
            ds.RescaleIntercept = -1024
            ds.RescaleSlope = 1
            ds.RescaleType = "HU"
            ds.PixelData = np.ascontiguousarray(stored[k]).tobytes()
            pydicom.dcmwrite(tmp / name, ds, enforce_file_format=True)
            written.append(out_dir / name)
    return written

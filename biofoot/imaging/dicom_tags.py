"""One checked accessor for every DICOM header value biofoot uses.

pydicom parses most values lazily, so a malformed value ("0\\xdb0" as a decimal string) raises
deep inside whatever code touches it first. Every value the CT reader uses goes through
:func:`tag_value` instead, which turns a missing, malformed, non-finite or out-of-range value
into one message::

    FILE: tag RescaleSlope (0028,1053) has an unreadable value 'nan' (expected a number > 0)

:func:`pixel_format` and :func:`transfer_syntax` check the values that decide how the pixel
bytes are decoded, so a slice whose format differs from the others is refused by name.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from biofoot.errors import DicomError

_MISSING = object()
#: Largest |value| accepted for a position, spacing or rescale number (mm or HU): beyond it
#: the header is corrupt (a foot CT spans < 1 m; HU run from -1024 to ~3e4 for metal).
MAX_ABS = 1e6
#: RescaleIntercept beyond this (HU) is corrupt.
MAX_INTERCEPT = 1e5
#: RescaleSlope range (HU per stored unit).
SLOPE_RANGE = (1e-6, 1e3)
#: Photometric interpretations of a greyscale CT.
MONOCHROME = ("MONOCHROME1", "MONOCHROME2")


def _tag_text(name: str) -> str:
    from pydicom.datadict import tag_for_keyword

    t = tag_for_keyword(name)
    return "(????,????)" if t is None else f"({t >> 16:04X},{t & 0xFFFF:04X})"


def _raw(ds: Any, name: str) -> Any:
    """The undecoded value of a tag (for the message when decoding fails)."""
    from pydicom.datadict import tag_for_keyword

    try:
        t = tag_for_keyword(name)
        elem = ds.get_item(t) if t is not None else None
        val = getattr(elem, "value", elem)
    except Exception:  # a header too broken even for the raw lookup
        return "?"
    if isinstance(val, bytes):
        return val.decode("latin-1", "replace").strip("\0 ")
    return val


def unreadable(f: Path | str, name: str, value: Any, expect: str = "") -> DicomError:
    """The error for a bad header value."""
    text = str(value)
    text = text if len(text) <= 60 else text[:57] + "..."
    why = f" (expected {expect})" if expect else ""
    return DicomError(f"{f}: tag {name} {_tag_text(name)} has an unreadable value {text!r}{why}")


def tag_value(
    ds: Any,
    name: str,
    f: Path | str,
    *,
    kind: str = "float",
    n: int = 1,
    default: Any = _MISSING,
    lo: float = -MAX_ABS,
    hi: float = MAX_ABS,
    open_lo: bool = False,
    expect: str = "",
) -> Any:
    """A checked header value.

    Parameters
    ----------
    ds : pydicom.Dataset
    name : str
        DICOM keyword (``"PixelSpacing"``).
    f : path
        The file (for messages).
    kind : {"float", "int", "str"}
        Value type; numbers must be finite and in ``lo..hi`` (``open_lo``: ``> lo``).
    n : int
        Number of values for a multi-valued number (returned as a tuple when ``n > 1``).
    default
        Returned when the tag is absent or empty; without it an absent tag is an error.

    Raises
    ------
    DicomError
        ``FILE: tag NAME (gggg,eeee) has an unreadable value 'X'``, or
        ``FILE: missing NAME (gggg,eeee)``.
    """
    try:
        val = ds.get(name, None)
    except Exception as exc:  # lazy decoding of a malformed value
        raise unreadable(f, name, _raw(ds, name), expect or kind) from exc
    if val is None or (isinstance(val, str | bytes) and not str(val).strip()):
        if default is not _MISSING:
            return default
        raise DicomError(f"{f}: missing {name} {_tag_text(name)}")
    if kind == "str":
        try:
            return str(val).strip()
        except Exception as exc:
            raise unreadable(f, name, _raw(ds, name), "text") from exc
    items = list(val) if _is_multi(val) else [val]
    rng = f"{'>' if open_lo else '>='} {lo:g}" if hi >= MAX_ABS else f"in {lo:g}..{hi:g}"
    what = expect or (f"{n} number(s) {rng}" if n > 1 else f"a number {rng}")
    if len(items) != n:
        raise unreadable(f, name, _raw(ds, name), what)
    out = []
    for x in items:
        try:
            v = float(x)
            if kind == "int":
                if v != int(v):
                    raise ValueError(v)
                v = int(v)
        except (TypeError, ValueError, OverflowError) as exc:
            raise unreadable(f, name, _raw(ds, name), what) from exc
        if not math.isfinite(v) or v > hi or (v <= lo if open_lo else v < lo):
            raise unreadable(f, name, _raw(ds, name), what)
        out.append(v)
    return tuple(out) if n > 1 else out[0]


def _is_multi(val: Any) -> bool:
    from pydicom.multival import MultiValue

    return isinstance(val, MultiValue | list | tuple)


def pixel_format(ds: Any, f: Path | str) -> tuple:
    """(SamplesPerPixel, Photometric, BitsAllocated, BitsStored, PixelRepresentation), checked.

    A CT slice is one greyscale sample of 8, 16 or 32 bits, signed or unsigned.
    """
    spp = tag_value(ds, "SamplesPerPixel", f, kind="int", default=1, lo=1, hi=4)
    photo = tag_value(ds, "PhotometricInterpretation", f, kind="str", default="MONOCHROME2")
    if spp != 1 or photo.upper() not in MONOCHROME:
        raise DicomError(
            f"{f}: a {photo} image with {spp} sample(s) per pixel is not a greyscale CT slice "
            f"(tags PhotometricInterpretation (0028,0004), SamplesPerPixel (0028,0002))"
        )
    bits = tag_value(ds, "BitsAllocated", f, kind="int", lo=1, hi=64, expect="8, 16 or 32")
    if bits not in (8, 16, 32):
        raise unreadable(f, "BitsAllocated", bits, "8, 16 or 32")
    stored = tag_value(ds, "BitsStored", f, kind="int", default=bits, lo=1, hi=bits)
    rep = tag_value(ds, "PixelRepresentation", f, kind="int", default=0, lo=0, hi=1)
    return spp, photo.upper(), bits, stored, rep


def rescale(ds: Any, f: Path | str) -> tuple[float, float]:
    """(RescaleSlope, RescaleIntercept), finite and in range (defaults 1, 0)."""
    slope = tag_value(ds, "RescaleSlope", f, default=1.0, lo=SLOPE_RANGE[0], hi=SLOPE_RANGE[1])
    intercept = tag_value(
        ds, "RescaleIntercept", f, default=0.0, lo=-MAX_INTERCEPT, hi=MAX_INTERCEPT
    )
    return slope, intercept


def transfer_syntax(ds: Any, f: Path | str):
    """The file's TransferSyntaxUID as a pydicom UID (None if absent); refused if not one."""
    meta = getattr(ds, "file_meta", None)
    if meta is None:
        return None
    try:
        ts = meta.get("TransferSyntaxUID", None)
    except Exception as exc:
        raise unreadable(f, "TransferSyntaxUID", _raw(meta, "TransferSyntaxUID")) from exc
    if ts is None:
        return None
    from pydicom.uid import UID

    uid = UID(str(ts))
    try:
        uid.is_compressed  # noqa: B018 - raises for a UID that is not a transfer syntax
    except (ValueError, AttributeError) as exc:
        raise unreadable(f, "TransferSyntaxUID", str(ts), "a transfer syntax UID") from exc
    return uid


def check_slices(items: list[tuple[Path, object]], modality: str) -> None:
    """Every slice of a series has the series' modality and the first slice's pixel format."""
    f0, ds0 = items[0]
    fmt0 = pixel_format(ds0, f0)
    for f, ds in items:
        mod = tag_value(ds, "Modality", f, kind="str", default="")
        if mod != modality:
            raise DicomError(
                f"{f}: tag Modality (0008,0060) is {mod or 'missing'!r}, but {modality!r} in "
                f"{f0.name}: one series holds one modality"
            )
        fmt = pixel_format(ds, f)
        if fmt != fmt0:
            names = ("samples", "photometric", "bits allocated", "bits stored", "signed")
            diff = "; ".join(
                f"{n} {a} vs {b}" for n, a, b in zip(names, fmt, fmt0, strict=True) if a != b
            )
            raise DicomError(f"{f}: pixel format differs from {f0.name}: {diff}")

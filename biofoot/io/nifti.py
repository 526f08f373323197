"""Label maps as NIfTI files that 3D Slicer opens (nibabel), in patient geometry.

NIfTI stores RAS coordinates; biofoot volumes use DICOM LPS. The conversion happens here only:
``ras_affine = diag(-1, -1, 1, 1) @ lps_affine``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.io.atomic import atomic_path

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


def write_labels(path: str | os.PathLike[str], labels: np.ndarray, lps_affine: np.ndarray) -> Path:
    """Write an integer label map (planes, rows, cols) with its voxel → LPS mm affine."""
    import nibabel as nib

    labels = np.asarray(labels)
    if not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"label map must be integer, got {labels.dtype}")
    dtype = np.uint8 if labels.max(initial=0) < 256 and labels.min(initial=0) >= 0 else np.int16
    img = nib.Nifti1Image(labels.astype(dtype), LPS_TO_RAS @ np.asarray(lps_affine, float))
    img.header.set_intent("label")
    img.header.set_xyzt_units("mm")
    with atomic_path(path) as tmp:
        nib.save(img, tmp)
    return Path(path)


def read_labels(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read a NIfTI label map; returns (labels (planes, rows, cols) int, voxel → LPS affine)."""
    import nibabel as nib

    path = Path(path)
    try:
        img = nib.load(path)
    except Exception as exc:
        raise InputError(f"{path}: cannot read as NIfTI ({exc})") from exc
    data = np.asarray(img.dataobj)
    if data.ndim != 3:
        raise InputError(f"{path}: label map must be 3-D, got shape {data.shape}")
    if not np.allclose(data, np.rint(data)):
        raise InputError(f"{path}: label map holds non-integer values")
    return data.astype(np.int32), LPS_TO_RAS @ img.affine

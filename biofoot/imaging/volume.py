"""The :class:`Volume` type: a CT image on a regular grid in patient millimetres."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np


def _frozen_array(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Volume:
    """A CT volume with its geometry.

    Parameters
    ----------
    hu : (planes, rows, cols) int16 or float32
        Hounsfield units. Axis 0 runs along the slice normal (increasing position), axes 1 and 2
        are the DICOM rows and columns. Read-only.
    spacing : (3,) float
        Voxel size in mm along (planes, rows, cols).
    affine : (4, 4) float
        Maps a homogeneous voxel index ``(plane, row, col, 1)`` to patient coordinates in mm
        (DICOM LPS: +x patient left, +y posterior, +z superior). This is the only place voxel
        indices become millimetres: use :meth:`index_to_patient`.
    meta : mapping
        Key metadata (series UID, modality, description, patient id, files...).
    """

    hu: np.ndarray
    spacing: tuple[float, float, float]
    affine: np.ndarray
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        hu = np.asarray(self.hu)
        if hu.ndim != 3:
            raise ValueError(f"Volume.hu must be 3-D (planes, rows, cols), got shape {hu.shape}")
        affine = np.asarray(self.affine, dtype=float)
        if affine.shape != (4, 4):
            raise ValueError(f"Volume.affine must be 4x4, got shape {affine.shape}")
        spacing = tuple(float(s) for s in self.spacing)
        if len(spacing) != 3 or min(spacing) <= 0:
            raise ValueError(f"Volume.spacing must be 3 positive mm values, got {self.spacing}")
        object.__setattr__(self, "hu", _frozen_array(hu))
        object.__setattr__(self, "affine", _frozen_array(affine))
        object.__setattr__(self, "spacing", spacing)
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    @property
    def shape(self) -> tuple[int, int, int]:
        """Array shape (planes, rows, cols)."""
        return tuple(self.hu.shape)  # type: ignore[return-value]

    def index_to_patient(self, ijk: np.ndarray) -> np.ndarray:
        """Voxel indices ``(n, 3)`` (plane, row, col), fractional ok → patient mm ``(n, 3)``."""
        ijk = np.atleast_2d(np.asarray(ijk, dtype=float))
        return ijk @ self.affine[:3, :3].T + self.affine[:3, 3]

    def patient_to_index(self, xyz: np.ndarray) -> np.ndarray:
        """Patient mm ``(n, 3)`` → fractional voxel indices ``(n, 3)`` (plane, row, col)."""
        xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
        inv = np.linalg.inv(self.affine)
        return xyz @ inv[:3, :3].T + inv[:3, 3]

    def corners(self) -> np.ndarray:
        """Patient coordinates (8, 3) mm of the centres of the eight corner voxels."""
        n = np.array(self.shape) - 1
        idx = np.array([[i, j, k] for i in (0, n[0]) for j in (0, n[1]) for k in (0, n[2])])
        return self.index_to_patient(idx)

    def extent_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper patient coordinates (3,) mm of the voxel-centre bounding box."""
        c = self.corners()
        return c.min(axis=0), c.max(axis=0)

    def hu_range(self) -> tuple[float, float]:
        """Minimum and maximum HU."""
        return float(self.hu.min()), float(self.hu.max())

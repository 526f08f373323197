"""Slices in patient orientation: voxel arrays turned to patient axes, mm extents, letters.

A CT volume's array axes (plane, row, col) map to patient LPS millimetres through its affine
(+x patient left, +y posterior, +z superior). :func:`to_patient_axes` flips and transposes the
array so that its axes run along patient x, y, z in increasing order (the nearest patient axis
of each voxel axis: an oblique series is shown on its nearest axes and says so), and
:func:`show_slice` draws one slice in the radiological convention with patient-mm axes and an
orientation letter at each edge:

========  ===================  ==================
view      horizontal (left→right)  vertical (bottom→top)
========  ===================  ==================
axial     R → L (x)            P → A (y, inverted)
coronal   R → L (x)            I → S (z)
sagittal  A → P (y)            I → S (z)
========  ===================  ==================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Letter of the positive and negative direction of each patient axis (DICOM LPS).
LETTERS = (("L", "R"), ("P", "A"), ("S", "I"))
#: Axis names of the patient frame.
AXES = "xyz"
#: Views: name -> (axis cut, horizontal axis, vertical axis, vertical axis inverted).
VIEWS = {
    "axial": (2, 0, 1, True),
    "coronal": (1, 0, 2, False),
    "sagittal": (0, 1, 2, False),
}
#: Largest angle (degrees) between a voxel axis and its patient axis shown without a note.
OBLIQUE_DEG = 1.0


@dataclass(frozen=True)
class PatientGrid:
    """A voxel array with axes along patient x, y, z (increasing).

    Attributes
    ----------
    data : (nx, ny, nz) array
        A view of the original array (no copy).
    origin : (3,) float
        Patient mm of voxel (0, 0, 0).
    spacing : (3,) float
        Voxel size along x, y, z (mm, > 0).
    perm : (3,) int
        Original array axis of each patient axis.
    flip : (3,) bool
        Whether that original axis runs against the patient axis.
    oblique_deg : float
        Largest angle between a voxel axis and its patient axis.
    """

    data: np.ndarray
    origin: np.ndarray
    spacing: np.ndarray
    perm: tuple[int, int, int]
    flip: tuple[bool, bool, bool]
    oblique_deg: float

    def index(self, xyz_mm: np.ndarray) -> np.ndarray:
        """Nearest voxel index (3,) of ``data`` for a patient point (3,) mm, clipped."""
        i = np.rint((np.asarray(xyz_mm, float) - self.origin) / self.spacing).astype(int)
        return np.clip(i, 0, np.array(self.data.shape) - 1)

    def coord(self, axis: int, i: int) -> float:
        """Patient mm along ``axis`` of voxel index ``i``."""
        return float(self.origin[axis] + i * self.spacing[axis])

    def extent(self, h: int, v: int) -> tuple[float, float, float, float]:
        """imshow extent (left, right, bottom, top) in mm of a slice with axes (h, v)."""
        lo, sp, n = self.origin, self.spacing, self.data.shape
        return (
            lo[h] - sp[h] / 2,
            lo[h] + (n[h] - 0.5) * sp[h],
            lo[v] - sp[v] / 2,
            lo[v] + (n[v] - 0.5) * sp[v],
        )

    def slice(self, view: str, i: int) -> np.ndarray:
        """The slice ``i`` of ``view`` as (vertical, horizontal) for imshow(origin="lower")."""
        cut, h, _, _ = VIEWS[view]
        s = np.take(self.data, i, axis=cut)
        rest = [a for a in range(3) if a != cut]
        return s.T if rest.index(h) == 0 else s


def to_patient_axes(data: np.ndarray, affine: np.ndarray) -> PatientGrid:
    """Flip and transpose a (planes, rows, cols) array so its axes run along patient +x, +y, +z.

    Parameters
    ----------
    data : (planes, rows, cols) array
    affine : (4, 4) float
        Voxel index -> patient LPS mm.
    """
    a = np.asarray(affine, float)
    cols = a[:3, :3]  # column j: patient step of voxel axis j
    spacing_vox = np.linalg.norm(cols, axis=0)
    unit = cols / spacing_vox
    perm = [-1, -1, -1]
    for j in np.argsort(-np.abs(unit).max(axis=0)):  # most clearly aligned axes first
        order = np.argsort(-np.abs(unit[:, j]))
        p = next(int(k) for k in order if perm[k] < 0)
        perm[p] = int(j)
    flip = tuple(bool(unit[p, perm[p]] < 0) for p in range(3))
    cosines = [abs(unit[p, perm[p]]) for p in range(3)]
    oblique = float(np.degrees(np.arccos(np.clip(min(cosines), -1, 1))))
    arr = np.transpose(np.asarray(data), perm)
    sl = tuple(slice(None, None, -1) if f else slice(None) for f in flip)
    arr = arr[sl]
    n = np.array(data.shape)[perm]
    origin = a[:3, 3].copy()
    for p in range(3):
        if flip[p]:
            origin = origin + cols[:, perm[p]] * (n[p] - 1)
    spacing = spacing_vox[perm]
    return PatientGrid(arr, origin, spacing, tuple(perm), flip, oblique)


def show_slice(ax, grid: PatientGrid, view: str, i: int, *, letters: bool = True, **imshow_kw):
    """Draw slice ``i`` of ``view`` on ``ax``: patient-mm axes (x/y/z mm), radiological
    orientation and the anatomical letter at each edge; returns the image artist."""
    _, h, v, invert = VIEWS[view]
    img = ax.imshow(grid.slice(view, i), origin="lower", extent=grid.extent(h, v), **imshow_kw)
    if invert:
        ax.invert_yaxis()
    ax.set_xlabel(f"{AXES[h]} (mm)")
    ax.set_ylabel(f"{AXES[v]} (mm)")
    ax.set_aspect("equal")
    if letters:
        add_letters(ax, h, v, invert)
    return img


def add_letters(ax, h: int, v: int, invert_v: bool = False) -> None:
    """Anatomical letters (L/R, A/P, S/I) at the four edges of a slice with patient axes
    ``h`` (horizontal, increasing to the right) and ``v`` (vertical, increasing upwards unless
    ``invert_v``)."""
    style = {
        "transform": ax.transAxes,
        "color": "yellow",
        "fontsize": 12,
        "fontweight": "bold",
        "bbox": {"boxstyle": "round,pad=0.15", "fc": "black", "ec": "none", "alpha": 0.6},
    }
    pos_h, neg_h = LETTERS[h]
    pos_v, neg_v = LETTERS[v]
    top, bottom = (neg_v, pos_v) if invert_v else (pos_v, neg_v)
    ax.text(0.02, 0.5, neg_h, ha="left", va="center", **style)
    ax.text(0.98, 0.5, pos_h, ha="right", va="center", **style)
    ax.text(0.5, 0.98, top, ha="center", va="top", **style)
    ax.text(0.5, 0.02, bottom, ha="center", va="bottom", **style)

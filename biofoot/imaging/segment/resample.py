"""The working grid of the segmentation: fine CTs are segmented at :data:`WORK_MM`.

A cone-beam CT of 0.3–0.4 mm voxels holds 8–20 times the voxels of a 1 mm clinical CT, and
every stage of the segmentation (hole filling, sheetness, watershed) scales with the voxel
count. Every length of the method is in mm, so the segmentation runs on a grid whose axes
finer than :data:`NATIVE_MIN_MM` are resampled to :data:`WORK_MM` (partial-volume
anti-aliasing, :func:`to_work`: a Gaussian of ``sqrt((f^2 - 1) / 12)`` input voxels before
linear interpolation, f the step ratio), and
the labels come back to the input grid by interpolating each label's indicator linearly
(shape-based, so a boundary is placed to a fraction of a working voxel, not in steps).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

#: Axes at least this fine (mm) are segmented as they are.
NATIVE_MIN_MM = 0.7
#: Spacing of the working grid along the finer axes (mm).
WORK_MM = 1.0


def work_spacing(spacing) -> tuple[float, float, float]:
    """Working spacing (mm) of a grid of ``spacing`` (mm)."""
    return tuple(float(s) if s >= NATIVE_MIN_MM else WORK_MM for s in spacing)


def _grid(shape, spacing, work):
    step = np.asarray(work, float) / np.asarray(spacing, float)  # input voxels per work voxel
    n = np.maximum(np.floor((np.asarray(shape) - 1) / step).astype(int) + 1, 1)
    return step, tuple(int(x) for x in n)


def to_work(grey: np.ndarray, affine: np.ndarray, spacing, work) -> tuple[np.ndarray, np.ndarray]:
    """Resample a volume onto the working grid.

    A working voxel is given the partial-volume mean of the f input voxels it spans: a box
    of f input voxels has the variance ``f^2 / 12`` (input voxels^2), an input voxel already
    integrates over ``1 / 12`` of it, so the image is smoothed by a Gaussian of the
    difference, ``sigma = sqrt((f^2 - 1) / 12)``, then sampled linearly. (The Nyquist rule
    ``sqrt(f^2 - 1) / 2``, three times that variance, blurred every cortex by a further
    0.3–0.4 mm: on the corpus a bone's surface then lay a fine voxel outside the source's,
    res0.6 4/14 and cbct 6/14 bones at Dice >= 0.90 against 8/14 and 7/14 with this rule,
    docs/segment.md. Noise the smaller kernel leaves is :func:`.calibrate.denoise`'s.)

    Parameters
    ----------
    grey : (planes, rows, cols)
        Input values.
    affine : (4, 4) float
        Input voxel → patient mm.
    spacing, work : (3,) float
        Input and working spacing (mm).

    Returns
    -------
    values : (p', r', c') float32
        On the working grid (work voxel ``i`` sits at input index ``i * work / spacing``).
    affine : (4, 4) float
        Working voxel → patient mm.
    """
    step, shape = _grid(grey.shape, spacing, work)
    img = np.asarray(grey, np.float32)
    sigma = np.sqrt(np.maximum(step**2 - 1.0, 0.0) / 12.0)
    if np.any(sigma > 0):
        img = ndimage.gaussian_filter(img, sigma, mode="nearest")
    out = ndimage.affine_transform(
        img, step, output_shape=shape, order=1, mode="nearest", output=np.float32
    )
    a = np.array(affine, float)
    a[:3, :3] = a[:3, :3] * step[None, :]
    return out, a


def labels_to_grid(labels: np.ndarray, shape, spacing, work, *, dtype=np.uint8) -> np.ndarray:
    """Labels of the working grid → the input grid (``shape``), label by label.

    Each label's indicator is interpolated linearly onto the input voxels of its bounding
    box; a voxel takes the label of the largest interpolated value above 0.5.

    Parameters
    ----------
    labels : (p', r', c') int
        On the working grid.
    shape : (3,) int
        Input grid shape.
    spacing, work : (3,) float
        Input and working spacing (mm).

    Returns
    -------
    (planes, rows, cols) ``dtype``
    """
    step = np.asarray(work, float) / np.asarray(spacing, float)
    out = np.zeros(tuple(shape), dtype)
    best = np.zeros(tuple(shape), np.float32)
    lab = np.asarray(labels)
    boxes = ndimage.find_objects(lab.astype(np.int32))
    for k, box in enumerate(boxes, start=1):
        if box is None:
            continue
        wlo = np.array([max(s.start - 1, 0) for s in box])
        whi = np.array([min(s.stop + 1, n) for s, n in zip(box, lab.shape, strict=True)])
        ind = (lab[tuple(slice(a, b) for a, b in zip(wlo, whi, strict=True))] == k).astype(
            np.float32
        )
        lo = np.maximum(np.ceil(wlo * step).astype(int), 0)
        hi = np.minimum(np.floor((whi - 1) * step).astype(int) + 1, shape)
        # a label on the working grid's last plane reaches the input grid's last plane too
        # (the input voxels beyond the last working voxel take its value): a bone the view
        # cuts stays cut on the input grid
        hi = np.where(whi >= np.asarray(lab.shape), np.asarray(shape), hi)
        if np.any(hi <= lo):
            continue
        # input index x -> work index x / step, relative to the box start wlo
        val = ndimage.affine_transform(
            ind,
            1.0 / step,
            offset=lo / step - wlo,
            output_shape=tuple(int(v) for v in hi - lo),
            order=1,
            mode="nearest",
            output=np.float32,
        )
        sl = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        win = (val > 0.5) & (val > best[sl])
        out[sl][win] = k
        best[sl][win] = val[win]
    return out


def mask_to_grid(mask: np.ndarray, shape, spacing, work) -> np.ndarray:
    """A boolean mask of the working grid → the input grid (linear, > 0.5)."""
    return labels_to_grid(np.asarray(mask, np.uint8), shape, spacing, work).astype(bool)

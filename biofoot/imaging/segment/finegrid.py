"""Bone surfaces of a fine CT put back on its own voxels after the working-grid segmentation.

A CT finer than :data:`.resample.NATIVE_MIN_MM` is segmented on the 1 mm working grid and its
labels come back to the input grid by interpolating each label's indicator
(:func:`.resample.labels_to_grid`). A thresholded linear interpolation of an indicator cuts
into every curved surface, so each bone came back a fraction of a voxel too small: on the
phantom at 0.5 mm every bone's mean surface distance to the truth was 0.20-0.25 mm, against
0.01-0.07 mm at 1 mm, where the segmentation runs on the CT's own grid. :func:`refine_on_input`
grows each label, by at most one working voxel, over the input voxels at or above the edge
level the working grid's :func:`.regions.refine_surface` peels to
(:data:`.regions.EDGE_FRACTION` of the way from soft tissue to the local cortical peak within
:data:`.regions.PEAK_MM`): the phantom at 0.5 mm then reads 0.01-0.03 mm (docs/segment.md).
Borders between two bones stay where the working grid put them.

Peeling the label voxels under the level as well (both ways, as on the working grid) was
measured and not kept: on the phantom it changes nothing (0.21 mm before and after), and on
the corpus (references carried from a 1 mm segmentation) it cut each bone's Dice by 0.03-0.05.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy import ndimage

from biofoot.imaging.segment.calibrate import denoise
from biofoot.imaging.segment.regions import EDGE_FRACTION, PEAK_MM, SOFT_HU, sharpened

log = logging.getLogger(__name__)


def _neighbours(lab: np.ndarray, axes=(0, 1, 2)):
    """Largest and smallest non-zero label among each voxel's neighbours along ``axes``.

    Voxels beyond the block count as the voxel's own label.

    Returns
    -------
    hi, lo : (planes, rows, cols) uint8
        ``hi`` is 0 and ``lo`` 255 where no neighbour is labelled.
    """
    hi = np.zeros_like(lab)
    lo = np.full_like(lab, 255)
    for ax in axes:
        for sh in (1, -1):
            nb = lab.copy()
            dst = [slice(None)] * 3
            src = [slice(None)] * 3
            if sh == 1:
                dst[ax], src[ax] = slice(1, None), slice(None, -1)
            else:
                dst[ax], src[ax] = slice(None, -1), slice(1, None)
            nb[tuple(dst)] = lab[tuple(src)]
            np.maximum(hi, nb, out=hi)
            np.minimum(lo, np.where(nb > 0, nb, 255).astype(lab.dtype), out=lo)
    return hi, lo


def refine_on_input(
    labels: np.ndarray,
    hu: np.ndarray,
    spacing,
    work,
    *,
    bone_hu: float,
    to_hu=None,
    tissue_hu: float = SOFT_HU,
    skin: np.ndarray | None = None,
    deblur_mm: float = 0.0,
) -> np.ndarray:
    """Each bone label grown to the cortical edge of the input image.

    Up to ``ceil(work / spacing)`` times along each axis (one working voxel), a background
    voxel at or above the edge level whose labelled 6-neighbours all hold one label joins that
    label
    (a voxel touching two labels, a joint, stays out). The edge level is
    ``max(40 + EDGE_FRACTION * (peak - 40), bone_hu)`` (calibrated HU), ``peak`` the maximum
    within :data:`.regions.PEAK_MM` (mm). A noisy image is first smoothed to a clinical CT's
    noise (:func:`.calibrate.denoise`) and a blurrier one sharpened by ``deblur_mm``, as on
    the working grid, for the decision only.

    Parameters
    ----------
    labels : (planes, rows, cols) uint8
        Labels on the input grid (:func:`.resample.labels_to_grid`).
    hu : (planes, rows, cols) float
        The input CT: calibrated HU, or grey values that ``to_hu`` maps to them.
    spacing, work : (3,) float
        Input and working spacing (mm).
    bone_hu : float
        Bone threshold (calibrated HU): no voxel under it is bone.
    to_hu : callable, optional
        Grey values -> calibrated HU (:meth:`.calibrate.Levels.to_hu`), applied to the block
        about the labels only.
    tissue_hu : float
        Soft-tissue level (calibrated HU) the noise is measured at.
    skin : (planes, rows, cols) bool, optional
        No voxel outside it joins a label.
    deblur_mm : float
        Extra blur (mm) of the CT over the VHF's (:func:`.pipeline.deblur_sigma`).

    Returns
    -------
    (planes, rows, cols) uint8
        The grown labels (a copy).
    """
    lab = np.asarray(labels)
    if lab.dtype != np.uint8:
        raise ValueError(f"labels must be uint8, got {lab.dtype}")
    sp = np.asarray(spacing, float)
    # layers per axis: one working voxel (an axis segmented as it is, e.g. the 1.25 mm slices
    # of a CT with 0.4 mm pixels, grows by one voxel only)
    per_axis = np.ceil(np.asarray(work, float) / sp - 1e-9).astype(int)
    layers = int(per_axis.max())
    out = lab.copy()
    if layers < 1 or not lab.any():
        return out
    # the labels' bounding box, grown by the layers and the peak's reach
    (bb,) = ndimage.find_objects((lab > 0).astype(np.int8))
    reach = layers + np.ceil(PEAK_MM / sp).astype(int) + 1
    box = tuple(
        slice(max(b.start - r, 0), min(b.stop + r, n))
        for b, r, n in zip(bb, reach, lab.shape, strict=True)
    )
    img = np.asarray(hu[box], np.float32)
    if to_hu is not None:
        img = np.asarray(to_hu(img), np.float32)
    img, _ = denoise(img, tuple(sp), tissue_hu)
    img = sharpened(img, deblur_mm, sp)  # as on the working grid (refine_surface)
    size = tuple(int(2 * np.ceil(PEAK_MM / s) + 1) for s in sp)
    peak = ndimage.maximum_filter(img, size=size)
    strong = img >= np.maximum(SOFT_HU + EDGE_FRACTION * (peak - SOFT_HU), bone_hu)
    del peak, img
    sub = out[box]
    before = int(np.count_nonzero(sub))
    allowed = strong if skin is None else strong & np.asarray(skin[box], bool)
    added = 0
    for step in range(layers):
        hi, lo = _neighbours(sub, tuple(ax for ax in range(3) if step < per_axis[ax]))
        add = (sub == 0) & allowed & (hi > 0) & (hi == lo)
        if not add.any():
            break
        added += int(add.sum())
        sub[add] = hi[add]
    out[box] = sub
    log.info("segment: surfaces on the input grid: %d voxels added to %d (%d layers at most)",
             added, before, layers)  # fmt: skip
    return out

"""Split a CT into feet and tell left from right.

Each foot's skeleton (voxels above the bone threshold) is one connected piece, and the two
skeletons of a two-foot scan do not touch even where the skin does. The skeletons are the
markers of a watershed on the distance-to-air of the body, which cuts touching feet at the
neck of the contact. In DICOM LPS, +x is the patient's left, so of two feet the one with the
larger mean x is the left foot.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from biofoot.errors import InputError
from biofoot.imaging.segment.masks import BONE_HU, SKIN_HU, fill_closed, largest_component
from biofoot.imaging.volume import Volume

log = logging.getLogger(__name__)

#: A skeleton piece counts as a foot when it holds at least this bone volume (mm^3) and this
#: fraction of the largest piece; a foot skeleton with tibia is ~200 cm^3.
MIN_FOOT_BONE_MM3 = 20_000.0
MIN_FOOT_FRACTION = 0.25
#: Margin kept around each foot's bounding box (voxels).
MARGIN_VOX = 3


@dataclass(frozen=True)
class Foot:
    """One foot of a scan.

    Attributes
    ----------
    box : tuple of 3 slices
        Bounding box (plane, row, col) of the foot in the volume.
    mask : (p, r, c) bool
        The foot's body region inside ``box``.
    x_mm : float
        Mean patient x (mm) of the foot.
    side : str or None
        "left" / "right" when told by a second foot, else None (decided from anatomy).
    """

    box: tuple[slice, slice, slice]
    mask: np.ndarray
    x_mm: float
    side: str | None


def _box(mask: np.ndarray, shape, margin: int) -> tuple[slice, slice, slice]:
    idx = np.argwhere(mask)
    lo = np.maximum(idx.min(axis=0) - margin, 0)
    hi = np.minimum(idx.max(axis=0) + margin + 1, shape)
    return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))


def split_feet(volume: Volume, *, bone_hu: float = BONE_HU) -> list[Foot]:
    """Find the feet of a CT.

    Parameters
    ----------
    volume : Volume
    bone_hu : float
        Bone threshold (HU).

    Returns
    -------
    list of Foot
        One or two feet, in order of increasing patient x (right foot first).

    Raises
    ------
    InputError
        When no body or no bone of foot size is found.
    """
    from skimage.segmentation import watershed

    hu = volume.hu
    body_all = hu > SKIN_HU
    if not body_all.any():
        raise InputError(f"no tissue above {SKIN_HU:g} HU in the CT: is it a CT in HU?")
    box = _box(body_all, hu.shape, MARGIN_VOX)
    body = largest_component(body_all[box])
    voxel_mm3 = float(np.prod(volume.spacing))
    bone = (hu[box] > bone_hu) & body
    lab, _ = ndimage.label(bone, structure=np.ones((3, 3, 3), bool))
    sizes = np.bincount(lab.ravel()).astype(float) * voxel_mm3
    sizes[0] = 0
    big = np.flatnonzero(
        (sizes >= MIN_FOOT_BONE_MM3) & (sizes >= MIN_FOOT_FRACTION * sizes.max(initial=0))
    )
    if big.size == 0:
        raise InputError(
            f"no bone found: the largest piece above {bone_hu:g} HU is "
            f"{sizes.max(initial=0) / 1000:.1f} cm^3, a foot needs >= "
            f"{MIN_FOOT_BONE_MM3 / 1000:.0f} cm^3 (no foot in the CT, or wrong threshold?)"
        )
    big = big[np.argsort(sizes[big])[::-1][:2]]
    if big.size == 1:
        parts = [body]
    else:
        markers = np.zeros(lab.shape, np.int32)
        for i, b in enumerate(big, start=1):
            markers[lab == b] = i
        filled = fill_closed(body)
        dist = ndimage.distance_transform_edt(filled, sampling=volume.spacing)
        ws = watershed(-dist, markers, mask=filled)
        parts = [(ws == i) & body for i in (1, 2)]
    feet = []
    offset = np.array([s.start for s in box])
    for part in parts:
        sub = _box(part, part.shape, MARGIN_VOX)
        idx = np.argwhere(part[sub]) + offset + [s.start for s in sub]
        x = float(volume.index_to_patient(idx[:: max(1, len(idx) // 20000)])[:, 0].mean())
        full = tuple(slice(o + s.start, o + s.stop) for o, s in zip(offset, sub, strict=True))
        feet.append(Foot(box=full, mask=part[sub], x_mm=x, side=None))
    feet.sort(key=lambda f: f.x_mm)
    if len(feet) == 2:
        feet = [
            Foot(f.box, f.mask, f.x_mm, side)
            for f, side in zip(feet, ("right", "left"), strict=True)
        ]
    log.info("feet: %d found (%s)", len(feet), ", ".join(str(f.side) for f in feet))
    return feet

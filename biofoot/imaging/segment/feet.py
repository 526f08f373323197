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
#: Less bone than this in all (mm^3) is "no bone"; more, in small pieces only, "no foot".
MIN_BONE_TOTAL_MM3 = 5_000.0
#: Pieces counted in the "no foot" message (mm^3).
MIN_BONE_PIECE_MM3 = 50.0
#: Margin kept around each foot's bounding box (voxels).
MARGIN_VOX = 3
#: Coarsening step of the feet-split watershed (voxels).
SPLIT_STEP = 2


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
    out = []
    for ax in range(3):
        hit = np.flatnonzero(np.any(mask, axis=tuple(a for a in range(3) if a != ax)))
        lo = max(int(hit[0]) - margin, 0)
        hi = min(int(hit[-1]) + margin + 1, shape[ax])
        out.append(slice(lo, hi))
    return tuple(out)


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
        total = float(sizes.sum())
        n_pieces = int(np.count_nonzero(sizes >= MIN_BONE_PIECE_MM3))
        if total >= MIN_BONE_TOTAL_MM3:
            raise InputError(
                f"no foot found: the bone above {bone_hu:g} HU is {total / 1000:.1f} cm^3 in "
                f"{n_pieces} pieces, the largest {sizes.max(initial=0) / 1000:.1f} cm^3; a foot's "
                f"skeleton is one piece of >= {MIN_FOOT_BONE_MM3 / 1000:.0f} cm^3 (a hand?)"
            )
        raise InputError(
            f"no bone found: the largest piece above {bone_hu:g} HU is "
            f"{sizes.max(initial=0) / 1000:.1f} cm^3, a foot needs >= "
            f"{MIN_FOOT_BONE_MM3 / 1000:.0f} cm^3 (no foot in the CT, or wrong threshold?)"
        )
    big = big[np.argsort(sizes[big])[::-1][:2]]
    if big.size == 1:
        parts = [body]
    else:
        # the split runs on a grid coarsened by SPLIT_STEP (the contact neck is wide)
        st = SPLIT_STEP
        markers = np.zeros(lab.shape, np.int32)
        for i, b in enumerate(big, start=1):
            markers[lab == b] = i
        coarse = ndimage.binary_dilation(fill_closed(body[::st, ::st, ::st]))
        mk = markers[::st, ::st, ::st] * coarse
        sp = [s * st for s in volume.spacing]
        dist = ndimage.distance_transform_edt(coarse, sampling=sp)
        ws = watershed(-dist, mk, mask=coarse)
        idx = np.ogrid[tuple(slice(0, n) for n in body.shape)]
        ws_full = ws[tuple(np.minimum(i // st, n - 1) for i, n in zip(idx, ws.shape, strict=True))]
        parts = [(ws_full == i) & body for i in (1, 2)]
    feet = []
    offset = np.array([s.start for s in box])
    for part in parts:
        sub = _box(part, part.shape, MARGIN_VOX)
        idx = np.argwhere(part[sub][::2, ::2, ::2]) * 2 + offset + [s.start for s in sub]
        x = float(volume.index_to_patient(idx)[:, 0].mean())
        full = tuple(slice(o + s.start, o + s.stop) for o, s in zip(offset, sub, strict=True))
        feet.append(Foot(box=full, mask=part[sub], x_mm=x, side=None))
    feet.sort(key=lambda f: f.x_mm)
    if len(feet) == 2:
        feet = [
            Foot(f.box, f.mask, f.x_mm, side)
            for f, side in zip(feet, ("right", "left"), strict=True)
        ]
    log.debug("feet: %d found", len(feet))
    return feet

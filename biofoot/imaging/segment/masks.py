"""Body, skin and filled-bone masks of a CT block.

Hole filling treats the six faces of the block as *closed*: a bone or a leg cut by the end of
the scan is capped with its own filled cross-section, so its interior counts as a hole.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

#: Soft-tissue/air boundary (HU): halfway between air (-1000) and fat (-100).
SKIN_HU = -300.0
#: Bone threshold (HU): above soft tissue (~40) and blood, below osteopenic cortex (700+).
BONE_HU = 250.0
#: Depth under the skin where no bone is looked for (mm): removes the thin dense wires and
#: tubes lying on the skin of the VHF specimen.
SKIN_MARGIN_MM = 1.5
#: Radius of the opening that detaches thin objects lying on the skin (mm): wires, tubes,
#: markers, the edge of a cushion (the VHF's right heel rests on a ~3 mm tube that the
#: threshold joins to the skin; it made the lowest "skin" point and a ridge under the heel).
SKIN_OPEN_MM = 2.0
#: Smallest connected bone piece kept (mm^3): drops specks of noise and calcification.
MIN_PIECE_MM3 = 50.0
#: Closing radius that fills cancellous pores before hole filling (mm).
CLOSE_MM = 2.0


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 26-connected component of a boolean mask (empty stays empty)."""
    lab, n = ndimage.label(mask, structure=np.ones((3, 3, 3), bool))
    if n == 0:
        return np.zeros_like(mask, bool)
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    return lab == sizes.argmax()


def fill_closed(mask: np.ndarray) -> np.ndarray:
    """3-D hole filling with the block faces capped by their filled cross-sections.

    Parameters
    ----------
    mask : (planes, rows, cols) bool

    Returns
    -------
    (planes, rows, cols) bool
    """
    m = np.pad(np.asarray(mask, bool), 1)
    for ax in range(3):
        a = np.moveaxis(m, ax, 0)
        a[0] = ndimage.binary_fill_holes(a[1])
        a[-1] = ndimage.binary_fill_holes(a[-2])
    return ndimage.binary_fill_holes(m)[1:-1, 1:-1, 1:-1]


def fill_slices(mask: np.ndarray) -> np.ndarray:
    """Union of the 2-D hole fillings of every slice along each of the three axes."""
    out = np.asarray(mask, bool).copy()
    for ax in range(3):
        a = np.moveaxis(np.asarray(mask, bool), ax, 0)
        filled = np.stack([ndimage.binary_fill_holes(s) for s in a])
        out |= np.moveaxis(filled, 0, ax)
    return out


def skin_mask(hu: np.ndarray, foot: np.ndarray | None = None) -> np.ndarray:
    """Skin envelope: tissue above :data:`SKIN_HU`, largest component, holes filled.

    Parameters
    ----------
    hu : (planes, rows, cols)
        HU block.
    foot : (planes, rows, cols) bool, optional
        Restrict to this region (one foot of a two-foot scan).
    """
    body = np.asarray(hu) > SKIN_HU
    if foot is not None:
        body &= foot
    return fill_slices(fill_closed(largest_component(body)))


def detach_objects(
    skin: np.ndarray, spacing: tuple[float, float, float], radius_mm: float = SKIN_OPEN_MM
) -> np.ndarray:
    """The skin envelope without the thin objects that touch it (an opening by a ball).

    Erodes by ``radius_mm``, keeps the largest piece, dilates back inside the envelope: an
    object thinner than ``2 * radius_mm`` joined to the skin by a neck (a wire, a tube, a
    marker, a cushion's edge) is removed; convex edges of the foot are rounded to the radius,
    concave ones (between the toes) are kept. Outside the block counts as tissue, so a leg cut
    by the end of the scan keeps its cut face.

    Parameters
    ----------
    skin : (planes, rows, cols) bool
        Filled skin envelope (:func:`skin_mask`).
    spacing : (3,) float
        Voxel size (mm) along the array axes.
    radius_mm : float
        Opening radius (mm); ``0`` returns ``skin`` unchanged.

    Returns
    -------
    (planes, rows, cols) bool
    """
    skin = np.asarray(skin, bool)
    if radius_mm <= 0 or not skin.any():
        return skin
    ball = _ball(radius_mm / np.asarray(spacing, float))
    core = largest_component(ndimage.binary_erosion(skin, ball, border_value=1))
    if not core.any():  # thinner than the ball everywhere: nothing to open
        return skin
    return ndimage.binary_dilation(core, ball) & skin


def _ball(radius_vox: np.ndarray) -> np.ndarray:
    r = np.maximum(np.asarray(radius_vox, float), 0.5)
    n = np.ceil(r).astype(int)
    g = np.ogrid[-n[0] : n[0] + 1, -n[1] : n[1] + 1, -n[2] : n[2] + 1]
    return sum((gi / ri) ** 2 for gi, ri in zip(g, r, strict=True)) <= 1.0


def bone_mask(
    hu: np.ndarray,
    skin: np.ndarray,
    spacing: tuple[float, float, float],
    *,
    bone_hu: float = BONE_HU,
    close_mm: float = CLOSE_MM,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thresholded cortex and the filled bone masks.

    The threshold finds the cortical shells and the denser trabeculae; a small closing and
    3-D plus slice-wise hole filling make the low-HU cancellous interior solid. Joints the
    closing bridges are separated again later from the image (:mod:`.joints`).

    Returns
    -------
    shell : (planes, rows, cols) bool
        Voxels above ``bone_hu`` (inside the skin margin, specks removed).
    solid : (planes, rows, cols) bool
        Closed and 3-D hole-filled only: never fills soft tissue that reaches the outside
        (sinus tarsi, joint recesses) — the conservative mask the markers come from.
    filled : (planes, rows, cols) bool
        ``solid`` also filled slice by slice along the three axes (leaky osteopenic cortex).
    """
    sp = np.asarray(spacing, float)
    inner = ndimage.binary_erosion(skin, _ball(SKIN_MARGIN_MM / sp), border_value=1)
    shell = (np.asarray(hu) > bone_hu) & inner
    lab, n = ndimage.label(shell, structure=np.ones((3, 3, 3), bool))
    if n:
        sizes = np.bincount(lab.ravel()) * float(np.prod(sp))
        keep = sizes >= MIN_PIECE_MM3
        keep[0] = False
        shell = keep[lab]
    pad = int(np.ceil(close_mm / sp.min())) + 1
    closed = ndimage.binary_closing(np.pad(shell, pad), _ball(close_mm / sp))
    closed = closed[pad:-pad, pad:-pad, pad:-pad] | shell
    solid = fill_closed(closed) & skin
    filled = fill_slices(solid) & skin
    return shell, solid, filled


#: Value (calibrated HU) given to the enclosed cavities of hollow bones before the joint
#: filter: solid cancellous bone, so a marrow cavity between two cortices is no "joint".
CAVITY_HU = 400.0


def fill_cavities(
    hu: np.ndarray, shell: np.ndarray, solid: np.ndarray, spacing, *, close_mm: float = CLOSE_MM
) -> np.ndarray:
    """The image with the cavities that closed cortical shells enclose raised to bone.

    A cone-beam CT shows a bone as a bright cortical shell over cancellous bone that reads
    barely above soft tissue. Between two cortices such a cavity looks to the joint filter
    (:mod:`.joints`) exactly like a joint space. The voxels that 3-D hole filling added to the
    closed shells (``solid`` minus the closing) are enclosed by cortex on every side, so they
    are bone interior, never a joint (a joint space is bridged by the closing or open to the
    outside), and get at least :data:`CAVITY_HU`.

    Parameters
    ----------
    hu : (planes, rows, cols) float
        Calibrated HU block.
    shell, solid : (planes, rows, cols) bool
        From :func:`bone_mask`.
    spacing : (3,) float

    Returns
    -------
    (planes, rows, cols) float32
    """
    sp = np.asarray(spacing, float)
    pad = int(np.ceil(close_mm / sp.min())) + 1
    closed = ndimage.binary_closing(np.pad(shell, pad), _ball(close_mm / sp))
    closed = closed[pad:-pad, pad:-pad, pad:-pad] | shell
    cav = solid & ~closed
    out = np.asarray(hu, np.float32).copy()
    out[cav] = np.maximum(out[cav], CAVITY_HU)
    return out

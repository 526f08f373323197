"""Score a segmentation against a reference one, bone by bone (Dice, merged, split, missing).

A reference bone counts as **correct** when exactly one label carries its name and that label's
voxels overlap the reference bone with Dice >= :data:`DICE_OK`. Otherwise it is

- **merged** — the label holding most of it also holds most of another reference bone;
- **boundary** — its named label holds at least :data:`MAJOR` of it and no other whole bone,
  but the border with a neighbour is off (detail: where the label gains and loses voxels);
- **split** — no label holds :data:`MAJOR` of it, or its named label is a fragment;
- **misnamed** — one label holds it (Dice >= :data:`DICE_OK`) under another name;
- **missing** — no label overlaps it.

Used by the tests and ``benchmarks/segment.py --evaluate`` to count the correct bones of the
automatic routes against the seeded references (``cases/vhf_*_seeds.toml``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from biofoot.anatomy import BONE_NAMES

#: Dice of a correct bone (issue 3).
DICE_OK = 0.8
#: Share of a reference bone one label must hold for it not to count as split.
MAJOR = 0.6

#: The 14 bones of the issue-3 acceptance.
KEY_BONES = BONE_NAMES


@dataclass(frozen=True)
class BoneScore:
    """Score of one reference bone.

    Attributes
    ----------
    name : str
    status : str
        "correct", "merged", "boundary", "split", "misnamed" or "missing".
    dice : float
        Dice of the label with the bone's name (0 when absent).
    volume_cm3 : float
        Volume of the label with the bone's name (cm^3, 0 when absent).
    ref_cm3 : float
        Volume of the reference bone (cm^3).
    detail : str
        e.g. the bone it is merged with.
    """

    name: str
    status: str
    dice: float
    volume_cm3: float
    ref_cm3: float
    detail: str = ""


def score_bones(
    labels: np.ndarray,
    names: dict,
    ref_labels: np.ndarray,
    ref_names: dict,
    *,
    voxel_mm3: float = 1.0,
    bones=KEY_BONES,
) -> list[BoneScore]:
    """Score ``labels`` (names ``{label: name}``) against ``ref_labels`` (``ref_names``).

    Parameters
    ----------
    labels, ref_labels : (planes, rows, cols) int
        Same grid.
    names, ref_names : dict
        label -> bone name.
    voxel_mm3 : float
    bones : sequence of str
        Reference bones scored (default the 14 of :data:`KEY_BONES`).

    Returns
    -------
    list of BoneScore
        One per bone of ``bones``, in that order.
    """
    if np.shape(labels) != np.shape(ref_labels):
        raise ValueError(f"grids differ: {np.shape(labels)} vs {np.shape(ref_labels)}")
    a = np.asarray(labels).ravel().astype(np.int64)
    b = np.asarray(ref_labels).ravel().astype(np.int64)
    na, nb = int(a.max(initial=0)) + 1, int(b.max(initial=0)) + 1
    both = (a > 0) | (b > 0)
    joint = np.bincount(a[both] * nb + b[both], minlength=na * nb).reshape(na, nb)
    size_a = np.bincount(a, minlength=na)
    size_b = np.bincount(b, minlength=nb)
    by = {n: k for k, n in names.items()}
    ref_by = {n: k for k, n in ref_names.items()}
    inv_ref = {k: n for n, k in ref_by.items()}
    out = []
    for name in bones:
        r = ref_by.get(name)
        ref_cm3 = float(size_b[r]) * voxel_mm3 / 1000 if r is not None else 0.0
        k = by.get(name)
        dice = 0.0
        vol = 0.0
        if k is not None and k < na and r is not None:
            dice = 2.0 * joint[k, r] / max(size_a[k] + size_b[r], 1)
            vol = float(size_a[k]) * voxel_mm3 / 1000
        elif k is not None and k < na:
            vol = float(size_a[k]) * voxel_mm3 / 1000
        if r is None:
            out.append(BoneScore(name, "missing", dice, vol, ref_cm3, "no reference"))
            continue
        col = joint[1:, r]
        if col.sum() == 0:
            out.append(BoneScore(name, "missing", dice, vol, ref_cm3))
            continue
        if dice >= DICE_OK:
            out.append(BoneScore(name, "correct", dice, vol, ref_cm3))
            continue
        best = int(col.argmax()) + 1  # the label holding most of the bone
        share = joint[best, r] / size_b[r]
        # which other reference bones does that label mostly hold?
        others = [
            inv_ref.get(j, str(j))
            for j in range(1, nb)
            if j != r and size_b[j] and joint[best, j] / size_b[j] >= 0.5
        ]
        if others:
            out.append(BoneScore(name, "merged", dice, vol, ref_cm3, "+".join(others)))
        elif share < MAJOR or (k is not None and k != best):
            pieces = int((col / size_b[r] >= 0.1).sum())
            got = names.get(best, str(best))
            if share >= MAJOR and k != best:
                out.append(BoneScore(name, "misnamed", dice, vol, ref_cm3, f"as {got}"))
            else:
                out.append(BoneScore(name, "split", dice, vol, ref_cm3, f"{pieces} pieces"))
        else:  # its own label holds most of it: the border is off
            row = joint[best] / max(size_a[best], 1)
            gain = [(row[j], inv_ref.get(j, "bone" if j else "background")) for j in range(nb)]
            gain = [
                f"{g:.0%} from {n}"
                for g, n in sorted(gain, reverse=True)
                if g >= 0.05 and n != name
            ]
            lost = col / size_b[r]
            lost_to = [
                f"{lost[j - 1]:.0%} to {names.get(j, j)}"
                for j in np.argsort(lost)[::-1][:2] + 1
                if j != best and lost[j - 1] >= 0.05
            ]
            detail = f"holds {share:.0%}; " + ", ".join(gain[:2] + lost_to)
            out.append(BoneScore(name, "boundary", dice, vol, ref_cm3, detail))
    return out


def _boundary(mask: np.ndarray) -> np.ndarray:
    """Voxels of ``mask`` with a 6-neighbour outside it (a face of the block counts)."""
    inner = ndimage.binary_erosion(mask, border_value=0)
    return mask & ~inner


def surface_distance(a: np.ndarray, b: np.ndarray, spacing) -> float:
    """Mean symmetric surface distance between two masks of one grid (mm).

    The surface of a mask is its boundary voxels (a 6-neighbour outside); each surface voxel
    of ``a`` takes its distance to the nearest surface voxel of ``b`` and vice versa (an
    exact Euclidean distance transform with the voxel spacing), and the mean is over both
    sets together. Two equal masks give 0; a mask and its copy shifted by one voxel along an
    axis give at most that voxel's size (the faces along the shift keep their voxels).

    Parameters
    ----------
    a, b : (planes, rows, cols) bool
        Same grid.
    spacing : (3,) float
        Voxel size (mm) along the array axes.

    Returns
    -------
    float
        mm; ``inf`` when one mask is empty and the other is not, 0 when both are empty.
    """
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"grids differ: {a.shape} vs {b.shape}")
    if not a.any() and not b.any():
        return 0.0
    if not a.any() or not b.any():
        return float("inf")
    idx = np.argwhere(a | b)
    lo = np.maximum(idx.min(axis=0) - 2, 0)
    hi = np.minimum(idx.max(axis=0) + 3, a.shape)
    box = tuple(slice(int(x), int(y)) for x, y in zip(lo, hi, strict=True))
    sa, sb = _boundary(a[box]), _boundary(b[box])
    sp = np.asarray(spacing, float)
    da = ndimage.distance_transform_edt(~sb, sampling=sp)[sa]  # a's surface to b's
    db = ndimage.distance_transform_edt(~sa, sampling=sp)[sb]
    return float((da.sum() + db.sum()) / (da.size + db.size))


def bone_surface_distances(
    labels, names: dict, ref_labels, ref_names: dict, spacing, *, bones=KEY_BONES
) -> dict[str, float]:
    """Mean symmetric surface distance (mm, :func:`surface_distance`) per reference bone.

    The label named like the bone against the reference bone; ``inf`` for a bone absent from
    one of the two. ``labels`` and ``ref_labels`` (planes, rows, cols) share one grid of
    ``spacing`` (mm).
    """
    by = {n: k for k, n in names.items()}
    ref_by = {n: k for k, n in ref_names.items()}
    lab = np.asarray(labels)
    ref = np.asarray(ref_labels)
    out = {}
    for name in bones:
        a = lab == by[name] if name in by else np.zeros(lab.shape, bool)
        b = ref == ref_by[name] if name in ref_by else np.zeros(ref.shape, bool)
        out[name] = surface_distance(a, b, spacing)
    return out


def count_correct(scores: list[BoneScore]) -> int:
    """Number of ``correct`` bones."""
    return sum(s.status == "correct" for s in scores)


def format_scores(scores: list[BoneScore]) -> str:
    """One line per bone: name, status, Dice, volume and reference volume (cm^3)."""
    lines = [f"{'bone':24s} {'status':9s} {'dice':>5s} {'cm3':>6s} {'ref':>6s}"]
    for s in scores:
        lines.append(
            f"{s.name:24s} {s.status:9s} {s.dice:5.2f} {s.volume_cm3:6.1f} {s.ref_cm3:6.1f}"
            + (f"  {s.detail}" if s.detail else "")
        )
    lines.append(f"correct: {count_correct(scores)}/{len(scores)}")
    return "\n".join(lines)


def edge_ceiling(
    hu: np.ndarray, spacing, ref_labels, ref_names: dict, *, bone_hu: float, deblur_mm: float = 0.0
) -> dict[str, float]:
    """Dice an edge decision reaches with every reference bone's interior given (the ceiling).

    Each reference bone keeps its interior (the bone eroded by one voxel, 6-connected); of
    the voxels within one voxel of its surface (its own or background in the reference) it
    takes those the surface rule of :func:`.regions.refine_surface` keeps: at or above
    ``max(SOFT_HU + EDGE_FRACTION (peak - SOFT_HU), bone_hu)`` on ``hu`` sharpened by
    ``deblur_mm``. No race between two bones and no flood is left to go wrong, so the Dice of
    this against the reference is the most the method's edge rule can give on that image.
    A reference made by the rule on the same grid reads ~1 (the VHF: 0.95–0.99); one carried
    to another grid by its indicator (a resampled or rotated variant) reads lower, by the
    half-voxel steps of the source grid that the new grid's image does not show.

    Parameters
    ----------
    hu : (planes, rows, cols) float
        The image the segmentation decides on (calibrated HU, denoised as it does).
    spacing : (3,) float
        mm.
    ref_labels : (planes, rows, cols) int
    ref_names : dict
        label -> bone name.
    bone_hu : float
        The bone threshold (HU).
    deblur_mm : float
        Sharpening of the decision (mm, :func:`.regions.sharpened`).

    Returns
    -------
    dict
        bone name -> Dice.
    """
    from biofoot.imaging.segment.regions import EDGE_FRACTION, PEAK_MM, SOFT_HU, sharpened

    sp = np.asarray(spacing, float)
    img = sharpened(np.asarray(hu, np.float32), deblur_mm, sp)
    size = tuple(int(2 * np.ceil(PEAK_MM / s) + 1) for s in sp)
    peak = ndimage.maximum_filter(img, size=size)
    strong = img >= np.maximum(SOFT_HU + EDGE_FRACTION * (peak - SOFT_HU), bone_hu)
    ref = np.asarray(ref_labels)
    cross = ndimage.generate_binary_structure(3, 1)
    out = {}
    boxes = ndimage.find_objects(ref.astype(np.int32))
    for k, name in ref_names.items():
        if k > len(boxes) or boxes[k - 1] is None:
            continue
        sl = tuple(
            slice(max(b.start - 2, 0), min(b.stop + 2, n))
            for b, n in zip(boxes[k - 1], ref.shape, strict=True)
        )
        a = ref[sl] == k
        inner = ndimage.binary_erosion(a, cross)
        band = ndimage.binary_dilation(a, cross) & ((ref[sl] == 0) | a) & ~inner
        got = inner | (band & strong[sl])
        out[name] = float(2.0 * (a & got).sum() / max(int(a.sum() + got.sum()), 1))
    return out

"""``segment_ct``: CT volume → named bone labels and skin mask, one foot or both."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from biofoot.errors import InputError
from biofoot.imaging.segment.atlas import (
    ATLASES,
    DEFAULT_ATLAS,
    atlas_labels,
    atlas_seeds,
    refit,
    resolve_atlas,
)
from biofoot.imaging.segment.atlas import MAX_RESIDUAL_MM as ATLAS_MAX_RESIDUAL_MM
from biofoot.imaging.segment.calibrate import Levels, calibrate, denoise, edge_sigma_mm
from biofoot.imaging.segment.feet import Foot, split_feet
from biofoot.imaging.segment.finegrid import refine_on_input
from biofoot.imaging.segment.joints import sheetness
from biofoot.imaging.segment.masks import (
    BONE_HU,
    bone_mask,
    detach_objects,
    fill_cavities,
    skin_mask,
)
from biofoot.imaging.segment.naming import name_regions
from biofoot.imaging.segment.regions import (
    JOINT_SHEET,
    MERGE_SHEET,
    fill_region_holes,
    ray_markers,
    refine_surface,
    seeded_flood,
    separate,
)
from biofoot.imaging.segment.resample import labels_to_grid, mask_to_grid, to_work, work_spacing
from biofoot.imaging.segment.seeds import Seed, seed_markers
from biofoot.imaging.volume import Volume

log = logging.getLogger(__name__)

SIDES = ("auto", "right", "left", "both")


@dataclass(frozen=True)
class Segmentation:
    """Segmented feet of one CT.

    Attributes
    ----------
    labels : (planes, rows, cols) uint8
        Bone labels on the CT grid: ``names`` maps label → name (see
        :data:`biofoot.imaging.segment.naming.ALL_NAMES`); for ``side="both"`` the left foot's
        labels are offset by 100.
    names : dict
        label -> bone name (left-foot names prefixed ``left_`` when both feet are kept).
    skin : (planes, rows, cols) bool
        Skin envelope of the kept feet.
    sides : tuple of str
        The feet segmented, e.g. ("right",).
    affine : (4, 4) float
        Voxel → patient LPS mm (the CT's).
    spacing : (3,) float
    timings : dict
        Stage name -> seconds.
    levels : Levels or None
        The intensity levels the thresholds were set from (:mod:`.calibrate`).
    work_spacing : (3,) float or None
        Spacing of the grid the segmentation ran on (mm; :mod:`.resample`).
    edge_sigma_mm, sharpen_mm : float or None
        The CT's skin-edge blur (:func:`.calibrate.edge_sigma_mm`, mm) and the extra blur the
        bone surface decision was sharpened by (:func:`deblur_sigma`, mm; 0 = none).
    """

    labels: np.ndarray
    names: dict
    skin: np.ndarray
    sides: tuple
    affine: np.ndarray
    spacing: tuple
    timings: dict = field(default_factory=dict)
    levels: Levels | None = None
    work_spacing: tuple | None = None
    edge_sigma_mm: float | None = None
    sharpen_mm: float | None = None


LEFT_OFFSET = 100
#: With seed points of at least this many bones inside a foot the seeds alone are the markers
#: (:func:`.regions.seeded_flood`); fewer seeds are hints added to the automatic markers.
SEED_FLOOD_MIN = 8
#: Skin-edge blur of the VHF CT's 1 mm grid (:func:`.calibrate.edge_sigma_mm`, mm): the
#: sharpness the surface level (:func:`.regions.refine_surface`) was set on.
REF_EDGE_SIGMA_MM = 0.86
#: A smaller extra blur (mm) is not sharpened.
MIN_DEBLUR_MM = 0.25
#: A larger one is sharpened by this much only (mm): ``2 I - G(I)`` inverts a Gaussian to first
#: order, measured on the corpus up to 0.55 mm; a wide one rings around every cortex.
MAX_DEBLUR_MM = 0.75


#: A bone surface farther than this (median, mm) from every reference foot after the similarity
#: fit is no foot: the phantom fits its own reference within 0.7 mm and the VHF feet 2.7–2.8
#: mm, the VHF feet each other within 2 mm; a synthetic knee 4.6–5.0 mm
#: (tests/test_segment_calibrate.py).
NO_FOOT_MM = 4.0


def _bone_found(filled, spacing) -> str:
    """What bone was found, for a "no foot found" message: its volume (cm^3) and extent (mm)."""
    idx = np.argwhere(filled)
    ext = (idx.max(axis=0) - idx.min(axis=0) + 1) * np.asarray(spacing)
    vol = filled.sum() * float(np.prod(spacing)) / 1000.0
    return f"the bone ({vol:.0f} cm^3, extent {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm)"


def _check_foot(filled, affine, spacing, side, resid):
    """Refuse bone that fits no reference foot (a knee, a hand), naming what was found."""
    best = resid
    for name in ATLASES:
        _, r, _ = atlas_seeds(filled, affine, spacing, side, atlas=name)
        best = min(best, r)
        if best <= NO_FOOT_MM:
            return
    raise InputError(
        f"no foot found: {_bone_found(filled, spacing)} fits no reference foot "
        f"(best median surface distance {best:.1f} mm "
        f"> {NO_FOOT_MM:g} mm over {', '.join(ATLASES)})"
    )


#: Bones every foot CT holds, whatever its field of view (a cone-beam view centred on the
#: ankle, a clinical CT of the foot).
HINDFOOT = ("talus", "calcaneus")


def _check_hindfoot(filled, spacing, names, resid):
    """Refuse bone that no reference foot fits and in which no hindfoot bone is found (a knee:
    its halves fit a foot at 3.8-4.0 mm median, no better than the atlas rejection)."""
    found = sorted(set(names.values()))
    if set(HINDFOOT) & set(found):
        return
    raise InputError(
        f"no foot found: {_bone_found(filled, spacing)} fits no reference foot "
        f"(median surface distance {resid:.1f} mm > "
        f"{ATLAS_MAX_RESIDUAL_MM:g} mm) and holds no {' or '.join(HINDFOOT)} (found: "
        f"{', '.join(found) or 'no named bone'})"
    )


def _one_foot(
    volume: Volume,
    foot: Foot,
    seeds,
    label_map,
    bone_hu,
    joint,
    merge,
    timings,
    atlas=True,
    hollow=False,
    deform=False,
    deblur_mm=0.0,
):
    t = time.perf_counter()
    resid = None

    def lap(name):
        nonlocal t
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - t
        log.info("segment: %s %.1f s", name, now - t)
        t = now

    box = foot.box
    side = foot.side
    hu = np.asarray(volume.hu[box], np.float32)
    sub_affine = np.array(volume.affine, float)
    sub_affine[:3, 3] = volume.index_to_patient([[s.start for s in box]])[0]
    skin = skin_mask(hu, foot.mask)
    lap("skin")
    shell, solid, filled = bone_mask(hu, skin, volume.spacing, bone_hu=bone_hu)
    if not filled.any():
        raise InputError(f"no bone above {bone_hu:g} HU inside the skin of the foot")
    lap("bone mask")
    img = fill_cavities(hu, shell, solid, volume.spacing) if hollow else hu
    _, sheet = sheetness(img, volume.spacing, mask=filled)  # the two-sided (gated) response
    lap("joint sheetness")
    fitted = None
    if atlas and not seeds and label_map is None:
        name = DEFAULT_ATLAS if atlas is True else atlas
        got, resid, fit_side = atlas_seeds(
            filled, sub_affine, volume.spacing, foot.side, atlas=name, deform=deform
        )
        if resid > NO_FOOT_MM:
            _check_foot(filled, sub_affine, volume.spacing, foot.side, resid)
        ok = resid <= ATLAS_MAX_RESIDUAL_MM and len({s.name for s in got}) >= SEED_FLOOD_MIN
        log.info(
            "segment: atlas fit %.2f mm median, %d seeds %s",
            resid,
            len(got),
            "used" if ok else "rejected",
        )
        if side is None:  # a lone foot: the mirroring that fits is its side
            side = fit_side
        if ok:
            seeds = got
            fitted = name
        lap("atlas")

    def label_foot(seeds, local=None):
        """Markers, flood, holes, surface and names of the foot (the atlas's prior with its
        per-bone corrections ``local`` on the atlas route)."""
        mask, relief, prior = filled, sheet, None
        if fitted is not None:
            # bone interior the threshold missed, where the reference has deep bone
            full = atlas_labels(filled, sub_affine, foot.side, fitted, skin, local=local)
            mask, relief = complete_from_prior(hu, filled, sheet, skin, full, volume.spacing)
            # the markers from the labels on the completed mask: a hollow bone's interior
            # (not in the thresholded mask) is its own, not a race for its neighbours
            prior = (np.where(mask, full[0], 0).astype(np.uint8), full[1])
        hints, forced_at = seed_markers(
            mask.shape, sub_affine, volume.spacing, seeds, label_map, box
        )
        if prior is not None and hints is not None:
            hints = prior_markers(hints, seeds, forced_at, prior, mask, relief, volume.spacing)
        if seeds and label_map is None and len({n for _, n in forced_at}) >= SEED_FLOOD_MIN:
            # one seed per bone: the seeds are the markers (see regions.seeded_flood)
            got = {name for _, name in forced_at}
            by_bone: dict[str, list] = {}
            for sd in seeds:  # several atlas seeds of a bone: their mean (~ mid-shaft)
                if sd.name in got:
                    by_bone.setdefault(sd.name, []).append(sd.point)
            pts = {n: np.mean(p, axis=0) for n, p in by_bone.items()}
            # a first flood of the seeds alone: each metatarsal runs on through its toe, and
            # the toe markers are the automatic ones beyond the metatarsal head
            first = seeded_flood(mask, relief, volume.spacing, hints)
            rays = {n: int(first[tuple(p)]) for p, n in forced_at if n.startswith("metatarsal_")}
            shafts, toes = ray_markers(
                solid & mask, relief, volume.spacing, sub_affine, pts, first=first, rays=rays
            )
            if shafts is not None:
                hints = np.where(hints > 0, hints, shafts)
            if prior is not None:  # the atlas's toes, where the automatic markers are not
                toes = with_prior_toes(toes, prior_toe_markers(prior, relief, volume.spacing))
            regions = seeded_flood(mask, relief, volume.spacing, hints, extra=toes)
        else:
            regions = separate(
                mask, relief, volume.spacing, seeds=hints, joint=joint, merge=merge, core=solid
            )
        regions = fill_region_holes(regions, skin)
        regions = refine_surface(regions, hu, volume.spacing, bone_hu=bone_hu, deblur_mm=deblur_mm)
        forced = {}
        for p, name in forced_at:
            k = int(regions[tuple(p)])
            if k:
                forced[k] = name
        return name_regions(regions, sub_affine, volume.spacing, side=side, forced=forced)

    labels, names, got_side = label_foot(seeds)
    lap("separate")
    if fitted is not None and REFIT_TO_LABELS:
        # the atlas bones refitted one by one onto the bones just found, whose joint faces
        # the image decided: a better prior, and the foot labelled again from it
        local = refit(filled, sub_affine, foot.side, fitted, labels, names)
        seeds = atlas_seeds(filled, sub_affine, volume.spacing, foot.side, atlas=fitted,
                            deform=deform, local=local)[0]  # fmt: skip
        labels, names, got_side = label_foot(seeds, local)
        lap("refit")
    side = got_side
    if resid is not None and resid > ATLAS_MAX_RESIDUAL_MM:
        _check_hindfoot(filled, volume.spacing, names, resid)
    return labels, names, detach_objects(skin, volume.spacing), side


#: On the atlas route, refit the atlas bones one by one onto the first segmentation and
#: segment again from that prior (:func:`.local.refit_to_labels`; issue 13, tenth session).
REFIT_TO_LABELS = True

#: A transferred atlas label becomes its bone's marker where it lies this deep inside the
#: label (mm): deeper than the registration error, so a marker stays in its own bone.
PRIOR_DEPTH_MM = 2.5


#: A transferred atlas toe (phalanges) label becomes a toe marker where it lies this deep
#: inside the label (mm): a phalanx is 6-12 mm thick, so less than the bones'
#: :data:`PRIOR_DEPTH_MM`.
PRIOR_TOE_DEPTH_MM = 1.5
#: Toe markers only this near the transferred metatarsals (mm): the proximal phalanges' bases.
#: Further out the reference's toes, curled another way (the VHF's second toes), would name
#: the new foot's toe pieces.
PRIOR_TOE_REACH_MM = 8.0
#: Smallest toe marker piece kept (voxels).
PRIOR_TOE_MIN_VOXELS = 3


def prior_toe_markers(prior, sheet, spacing) -> np.ndarray:
    """Toe markers from the atlas's toes carried onto the foot (label transfer).

    A metatarsal's seeded flood runs on through its toe wherever the joint with the proximal
    phalanx shows weakly (a noisy or blurred CT), and the automatic toe markers beyond the
    head (:func:`.regions.ray_markers`) start late: on the 1 mm corpus variants metatarsals
    2 and 3 took 350-450 voxels of their phalanges. Each transferred ``phalanges_*`` label,
    :data:`PRIOR_TOE_DEPTH_MM` deep and off the joint sheets, gives the flood a marker of the
    toe in its pieces (:data:`PRIOR_TOE_MIN_VOXELS` or more) within
    :data:`PRIOR_TOE_REACH_MM` of the transferred metatarsals, so the metatarsophalangeal
    border is a race between two markers about where the reference puts it.

    Parameters
    ----------
    prior : (labels (planes, rows, cols) uint8, names dict)
        Reference labels carried onto the block (:func:`.atlas.atlas_labels`).
    sheet : (planes, rows, cols) float
        Gated sheetness.
    spacing : (3,) float
        mm.

    Returns
    -------
    (planes, rows, cols) int32
        Toe markers 1..k (0 = none).
    """
    lab, names = prior
    out = np.zeros(lab.shape, np.int32)
    n = 0
    mts = [k for k, name in names.items() if name.startswith("metatarsal_")]
    if not mts or not any(name.startswith("phalanges_") for name in names.values()):
        return out
    # the proximal phalanges only: their base is the race with the metatarsal head
    near = ndimage.distance_transform_edt(~np.isin(lab, mts), sampling=spacing)
    near = near <= PRIOR_TOE_REACH_MM
    boxes = ndimage.find_objects(np.asarray(lab, np.int32))
    for k, name in sorted(names.items()):
        if not name.startswith("phalanges_") or k > len(boxes) or boxes[k - 1] is None:
            continue
        box = tuple(
            slice(max(b.start - 1, 0), min(b.stop + 1, m))
            for b, m in zip(boxes[k - 1], lab.shape, strict=True)
        )
        depth = ndimage.distance_transform_edt(lab[box] == k, sampling=spacing)
        mk = (depth >= PRIOR_TOE_DEPTH_MM) & (sheet[box] < JOINT_SHEET) & near[box]
        pieces, count = ndimage.label(mk)
        if count == 0:
            continue
        sizes = ndimage.sum(mk, pieces, range(1, count + 1))
        sub = out[box]
        for i in np.flatnonzero(sizes >= PRIOR_TOE_MIN_VOXELS) + 1:
            n += 1
            sub[pieces == i] = n
    return out


def with_prior_toes(toes, prior_toes: np.ndarray):
    """The automatic toe markers (None: none) with the atlas's toe markers added where they
    are not (ids after theirs)."""
    if not prior_toes.any():
        return toes
    if toes is None:
        return prior_toes
    base = int(toes.max())
    return np.where((toes == 0) & (prior_toes > 0), prior_toes + base, toes).astype(np.int32)


#: A prior marker cut by the joint sheets keeps each piece of at least this volume (mm^3) ...
PRIOR_PIECE_MM3 = 20.0
#: ... and at least this fraction of its largest piece: a sliver across a joint (the
#: registration a few mm off) lies in the neighbour.
PRIOR_PIECE_FRAC = 0.2


def marker_pieces(sizes, spacing) -> np.ndarray:
    """Ids (1-based) of the pieces of a bone's prior marker that are kept.

    A metatarsal's marker, 2.5 mm deep, runs through the medullary canal, and the sheetness
    of the canal's walls cuts it in two or more pieces of the same bone: on the VHF corpus
    metatarsal 2's marker came in a 190-voxel shaft and a 164-voxel base. Keeping only the
    largest let metatarsal 3's flood take the base (434 voxels, Dice 0.897 on the original
    variant). Every piece of :data:`PRIOR_PIECE_MM3` or more and :data:`PRIOR_PIECE_FRAC` of
    the largest or more is kept, the largest always.

    Parameters
    ----------
    sizes : (n,) int
        Voxels of pieces 1..n.
    spacing : (3,) float
        mm.

    Returns
    -------
    (k,) int
        The kept piece ids.
    """
    sizes = np.asarray(sizes)
    vol = sizes * float(np.prod(spacing))
    keep = (vol >= PRIOR_PIECE_MM3) & (sizes >= PRIOR_PIECE_FRAC * sizes.max())
    keep[np.argmax(sizes)] = True
    return np.flatnonzero(keep) + 1


def prior_markers(hints, seeds, forced_at, prior, filled, sheet, spacing):
    """Seed markers grown to the atlas labels carried onto the foot (label transfer).

    A seeded flood's borders fall where two floods meet wherever the joint does not show, so
    they move with the seeds. Each bone's marker is instead the transferred atlas label of
    that bone (:func:`.atlas.transfer_labels`) eroded by :data:`PRIOR_DEPTH_MM` and cut by
    the joint sheets, its pieces chosen by :func:`marker_pieces`; the flood then only decides
    a band around each border, where the sheetness shows a joint or, where it shows none,
    about where the atlas puts the border.

    Parameters
    ----------
    hints : (planes, rows, cols) int32
        Seed markers (:func:`.seeds.seed_markers`), kept where set.
    seeds : list of Seed
    forced_at : list of ((3,) int, str)
        The seeds inside the block (only their bones get a prior marker).
    prior : (labels (planes, rows, cols) uint8, names dict)
    filled : (planes, rows, cols) bool
    sheet : (planes, rows, cols) float
        Gated sheetness.
    spacing : (3,) float

    Returns
    -------
    (planes, rows, cols) int32
    """
    lab, names = prior
    ids: dict[str, int] = {}
    for j, s in enumerate(seeds, start=1):
        ids.setdefault(s.name, j)
    inside = {n for _, n in forced_at}
    free = (hints == 0) & filled & (sheet < JOINT_SHEET)
    out = hints.copy()
    boxes = ndimage.find_objects(lab)
    for k, name in names.items():
        if name not in inside or k > len(boxes) or boxes[k - 1] is None:
            continue
        box = tuple(slice(max(b.start - 1, 0), b.stop + 1) for b in boxes[k - 1])
        depth = ndimage.distance_transform_edt(lab[box] == k, sampling=spacing)
        mk = (depth >= PRIOR_DEPTH_MM) & free[box]
        pieces, n = ndimage.label(mk)
        if n > 1:
            mk = np.isin(pieces, marker_pieces(np.bincount(pieces.ravel())[1:], spacing))
        sub = out[box]
        sub[mk] = ids[name]
    return out


#: The transferred atlas labels add to the bone mask the voxels this deep inside them (mm):
#: deeper than the registration error (median surface distance 1.2-1.5 mm on the VHF corpus).
PRIOR_FILL_MM = 2.5
#: ... and above this (calibrated HU): not fat.
PRIOR_FILL_MIN_HU = -50.0


def complete_from_prior(hu, filled, sheet, skin, prior, spacing, depth_mm=PRIOR_FILL_MM):
    """The bone mask completed by the interior of the transferred atlas labels.

    Where blur lowers a thin cortex under the bone threshold the shell opens and hole filling
    leaves the cancellous interior out (the osteopenic calcaneus of the VHF resampled to
    0.6 mm: 77 % of it in the mask). The voxels at least ``depth_mm`` inside a transferred
    reference bone, in the skin and above :data:`PRIOR_FILL_MIN_HU`, are bone interior
    whatever the threshold says; the flood then reaches them and
    :func:`.regions.fill_region_holes` closes each bone around them.

    Parameters
    ----------
    hu : (planes, rows, cols) float
        Calibrated HU block.
    filled, skin : (planes, rows, cols) bool
    sheet : (planes, rows, cols) float
        Gated sheetness (computed on ``filled``): computed on the added voxels too.
    prior : (labels (planes, rows, cols) uint8, names dict)
        Reference labels carried onto the skin (:func:`.atlas.atlas_labels`).
    spacing : (3,) float
        mm.
    depth_mm : float

    Returns
    -------
    filled : (planes, rows, cols) bool
    sheet : (planes, rows, cols) float32
    """
    lab, names = prior
    deep = np.zeros(filled.shape, bool)
    boxes = ndimage.find_objects(lab)
    for k in names:
        if k > len(boxes) or boxes[k - 1] is None:
            continue
        box = tuple(slice(max(b.start - 1, 0), b.stop + 1) for b in boxes[k - 1])
        d = ndimage.distance_transform_edt(lab[box] == k, sampling=spacing)
        deep[box] |= d >= depth_mm
    new = deep & skin & ~filled & (np.asarray(hu) > PRIOR_FILL_MIN_HU)
    log.info("segment: %d voxels of bone interior from the atlas labels", int(new.sum()))
    if not new.any():
        return filled, sheet
    _, extra = sheetness(hu, spacing, mask=new)
    return filled | new, np.where(new, extra, sheet).astype(np.float32)


def check_seeds_inside(volume: Volume, seeds: list[Seed] | None) -> None:
    """Refuse a seed point outside the CT volume, with its coordinates (it would drop a bone)."""
    if not seeds:
        return
    inv = np.linalg.inv(np.asarray(volume.affine, float))
    shape = np.asarray(volume.shape, float)
    corners = np.array([volume.affine[:3, :3] @ (c * (shape - 1)) for c in ((0, 0, 0), (1, 1, 1))])
    lo, hi = corners.min(axis=0) + volume.affine[:3, 3], corners.max(axis=0) + volume.affine[:3, 3]
    for s in seeds:
        p = np.asarray(s.point, float)
        ijk = p @ inv[:3, :3].T + inv[:3, 3]
        if not np.all(np.isfinite(ijk)) or np.any(ijk < -0.5) or np.any(ijk > shape - 0.5):
            raise InputError(
                f"seed {s.name!r} at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm (patient LPS) lies "
                f"outside the CT volume ({lo[0]:.1f}..{hi[0]:.1f}, {lo[1]:.1f}..{hi[1]:.1f}, "
                f"{lo[2]:.1f}..{hi[2]:.1f} mm): is the seed file for this CT?"
            )


#: Smallest CT accepted: voxels and extent (mm) along every axis.
MIN_VOXELS = 8
MIN_EXTENT_MM = 30.0


def check_volume(volume: Volume) -> None:
    """Refuse a CT that cannot hold a foot: too few slices or too small an extent."""
    shape = volume.shape
    ext = [n * s for n, s in zip(shape, volume.spacing, strict=True)]
    for ax, (n, e) in enumerate(zip(shape, ext, strict=True)):
        if n < MIN_VOXELS or e < MIN_EXTENT_MM:
            raise InputError(
                f"the CT is {shape[0]} x {shape[1]} x {shape[2]} voxels ({ext[0]:.0f} x "
                f"{ext[1]:.0f} x {ext[2]:.0f} mm): axis {ax} has {n} voxel(s), {e:.1f} mm; a "
                f"foot CT needs >= {MIN_VOXELS} voxels and >= {MIN_EXTENT_MM:g} mm on every axis"
            )


def deblur_sigma(work: Volume, levels: Levels) -> tuple[float, float]:
    """Gaussian sigma (mm) a CT's working image is blurrier by than the VHF's, 0 if not more.

    The blur is :func:`.calibrate.edge_sigma_mm` of the skin edge; the VHF CT (the scan every
    level and threshold was set on) reads :data:`REF_EDGE_SIGMA_MM`, and a blur adds in
    quadrature. Under :data:`MIN_DEBLUR_MM` (the spread of one scan's crops: 0.83-0.86 mm) it
    is taken as none, above :data:`MAX_DEBLUR_MM` as that.

    Returns
    -------
    extra : float
        mm, 0 = none.
    sigma : float
        The skin edge's sigma (mm).
    """
    sigma = edge_sigma_mm(
        work.hu, float(levels.to_hu(levels.air)), float(levels.to_hu(levels.soft)), work.spacing
    )
    extra = float(np.sqrt(max(sigma**2 - REF_EDGE_SIGMA_MM**2, 0.0)))
    extra = min(extra, MAX_DEBLUR_MM) if extra >= MIN_DEBLUR_MM else 0.0
    log.info("segment: skin edge sigma %.2f mm (VHF %.2f): sharpened by %.2f mm at the bone "
             "surface", sigma, REF_EDGE_SIGMA_MM, extra)  # fmt: skip
    return extra, float(sigma)


def working_volume(volume: Volume, levels: Levels) -> tuple[Volume, bool]:
    """The CT in calibrated HU on the working grid (:mod:`.resample`); True if resampled."""
    work = work_spacing(volume.spacing)
    resampled = work != tuple(volume.spacing)
    if resampled:
        grey, affine = to_work(volume.hu, volume.affine, volume.spacing, work)
        log.info("segment: working grid %s mm, %s voxels", work, grey.shape)
    else:
        grey, affine = volume.hu, volume.affine
    hu = grey if levels.calibrated else levels.to_hu(grey)
    # heavy noise smoothed down to a clinical CT's
    hu, _ = denoise(hu, work, float(levels.to_hu(levels.soft)))
    return Volume(hu, work, affine, volume.meta), resampled


def segment_ct(
    volume: Volume,
    side: str = "auto",
    seeds: list[Seed] | None = None,
    *,
    label_map: np.ndarray | None = None,
    bone_hu: float | None = None,
    joint: float = JOINT_SHEET,
    merge: float = MERGE_SHEET,
    atlas: bool | str = True,
    levels: Levels | None = None,
    hollow: bool | None = None,
    deform: bool = False,
    surface_on_input: bool = True,
) -> Segmentation:
    """Segment the feet of a CT into named bones and skin.

    The CT's intensity levels are found from its histogram (:mod:`.calibrate`) and every
    threshold applies to the calibrated scale; a CT finer than 0.7 mm is segmented on a
    1 mm working grid (:mod:`.resample`) and its labels come back to the input grid.

    Parameters
    ----------
    volume : Volume
        Any foot CT: HU or uncalibrated grey values, 0.3–1.5 mm voxels.
    side : {"auto", "right", "left", "both"}
        Which foot to keep; "auto" (default): every foot found (a two-foot scan gives both,
        names prefixed ``right_``/``left_``; a one-foot scan its foot, side from its anatomy).
    seeds : list of Seed, optional
        User hints: one point (mm, patient LPS) per bone with its name.
    label_map : (planes, rows, cols) int, optional
        External label map on the CT grid (e.g. from 3D Slicer); each label is a hint marker.
    bone_hu : float, optional
        Bone threshold in the CT's own values (an override); default
        :data:`.masks.BONE_HU` on the calibrated scale.
    joint, merge : float
        Sheetness thresholds of markers and merging (see :mod:`.regions`).
    atlas : bool or str
        Without seeds or a label map, place one seed per bone from a registered reference
        foot (:mod:`.atlas`) when it fits: True = :data:`.atlas.DEFAULT_ATLAS` (the VHF foot
        of the other side, mirrored), or a name (``"vhf_right"``, ``"vhf_left"``,
        ``"phantom"``, ``"contralateral"``); False: automatic markers only.
    levels : Levels, optional
        Intensity levels to use instead of those found (:func:`.calibrate.calibrate`).
    hollow : bool, optional
        Raise the cavities enclosed by closed cortical shells to bone before the joint
        filter (:func:`.masks.fill_cavities`). Default off: no gain measured (the hollow
        phantom is 14/14 with and without it, docs/segment.md).
    deform : bool
        Carry the atlas seeds by a smooth deformation after the similarity fit
        (:mod:`.deform`).
    surface_on_input : bool
        For a CT segmented on a coarser working grid, grow each bone's outer surface to the
        cortical edge of the input image (:func:`.finegrid.refine_on_input`; default on).

    Returns
    -------
    Segmentation

    Raises
    ------
    InputError
        A CT too small or constant, no foot/bone found, the asked side is absent, or hints
        do not fit the CT.
    """
    if side not in SIDES:
        raise InputError(f"side must be one of {SIDES}, got {side!r}")
    if isinstance(atlas, str):
        resolve_atlas(atlas, "right")  # raises on an unknown name
    if label_map is not None and np.shape(label_map) != volume.shape:
        raise InputError(
            f"label map grid {np.shape(label_map)} does not match the CT grid {volume.shape}"
        )
    check_seeds_inside(volume, seeds)
    check_volume(volume)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if levels is None:
        levels = calibrate(volume.hu)
    work, resampled = working_volume(volume, levels)
    thr = BONE_HU if bone_hu is None else float(levels.to_hu(bone_hu))
    fill = False if hollow is None else bool(hollow)
    if label_map is not None and resampled:
        step = np.asarray(work.spacing) / np.asarray(volume.spacing)
        idx = np.ix_(
            *[np.rint(np.arange(n) * f).astype(int) for n, f in zip(work.shape, step, strict=True)]
        )
        label_map = np.asarray(label_map)[idx]
    deblur, edge_sigma = deblur_sigma(work, levels)
    timings["calibrate"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        feet = split_feet(work, bone_hu=thr)
    except InputError as exc:
        raise InputError(f"{exc}; {levels.describe()}") from None
    timings["feet"] = time.perf_counter() - t0
    known = [f.side for f in feet if f.side is not None]
    if side == "auto":
        want = tuple(known) if known else ("right", "left")
    else:
        want = ("right", "left") if side == "both" else (side,)
    prefix = side == "both" or (side == "auto" and len(feet) == 2)
    if known and not set(want) <= set(known):
        raise InputError(f"--side {side}: the CT holds the {' and '.join(known)} foot only")
    if known:
        feet = [f for f in feet if f.side in want]
    labels = np.zeros(work.shape, np.uint8)
    skin = np.zeros(work.shape, bool)
    names: dict[int, str] = {}
    sides = []
    for foot in feet:
        lab, nm, sk, got = _one_foot(
            work, foot, seeds, label_map, thr, joint, merge, timings, atlas, fill, deform, deblur
        )
        if got not in want:
            raise InputError(f"--side {side}: the CT holds a {got} foot only")
        off = LEFT_OFFSET if (prefix and got == "left") else 0
        pre = f"{got}_" if prefix else ""
        region = labels[foot.box]
        region[lab > 0] = lab[lab > 0] + off
        skin[foot.box] |= sk
        names.update({k + off: pre + n for k, n in nm.items()})
        sides.append(got)
    if resampled:
        t0 = time.perf_counter()
        labels = labels_to_grid(labels, volume.shape, volume.spacing, work.spacing)
        skin = mask_to_grid(skin, volume.shape, volume.spacing, work.spacing)
        if surface_on_input:
            labels = refine_on_input(
                labels,
                volume.hu,
                volume.spacing,
                work.spacing,
                bone_hu=thr,
                to_hu=None if levels.calibrated else levels.to_hu,
                tissue_hu=float(levels.to_hu(levels.soft)),
                skin=skin,
                deblur_mm=deblur,
            )
        timings["input grid"] = time.perf_counter() - t0
    return Segmentation(
        labels=labels,
        names=dict(sorted(names.items())),
        skin=skin,
        sides=tuple(sides),
        affine=np.array(volume.affine, float),
        spacing=tuple(volume.spacing),
        timings=timings,
        levels=levels,
        work_spacing=tuple(work.spacing),
        edge_sigma_mm=round(edge_sigma, 3),
        sharpen_mm=round(deblur, 3),
    )

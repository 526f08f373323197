"""``segment_ct``: CT volume → named bone labels and skin mask, one foot or both."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from biofoot.errors import InputError
from biofoot.imaging.segment.atlas import DEFAULT_ATLAS, atlas_seeds, resolve_atlas
from biofoot.imaging.segment.atlas import MAX_RESIDUAL_MM as ATLAS_MAX_RESIDUAL_MM
from biofoot.imaging.segment.feet import Foot, split_feet
from biofoot.imaging.segment.joints import sheetness
from biofoot.imaging.segment.masks import BONE_HU, bone_mask, skin_mask
from biofoot.imaging.segment.naming import name_regions
from biofoot.imaging.segment.regions import (
    JOINT_SHEET,
    MERGE_SHEET,
    ray_markers,
    refine_surface,
    seeded_flood,
    separate,
)
from biofoot.imaging.segment.seeds import Seed, seed_markers
from biofoot.imaging.volume import Volume

log = logging.getLogger(__name__)

SIDES = ("right", "left", "both")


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
    """

    labels: np.ndarray
    names: dict
    skin: np.ndarray
    sides: tuple
    affine: np.ndarray
    spacing: tuple
    timings: dict = field(default_factory=dict)


LEFT_OFFSET = 100
#: With seed points of at least this many bones inside a foot the seeds alone are the markers
#: (:func:`.regions.seeded_flood`); fewer seeds are hints added to the automatic markers.
SEED_FLOOD_MIN = 8


def _one_foot(
    volume: Volume, foot: Foot, seeds, label_map, bone_hu, joint, merge, timings, atlas=True
):
    t = time.perf_counter()

    def lap(name):
        nonlocal t
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - t
        log.info("segment: %s %.1f s", name, now - t)
        t = now

    box = foot.box
    hu = np.asarray(volume.hu[box], np.float32)
    sub_affine = np.array(volume.affine, float)
    sub_affine[:3, 3] = volume.index_to_patient([[s.start for s in box]])[0]
    skin = skin_mask(hu, foot.mask)
    lap("skin")
    _, solid, filled = bone_mask(hu, skin, volume.spacing, bone_hu=bone_hu)
    if not filled.any():
        raise InputError(f"no bone above {bone_hu:g} HU inside the skin of the foot")
    lap("bone mask")
    _, sheet = sheetness(hu, volume.spacing, mask=filled)  # the two-sided (gated) response
    lap("joint sheetness")
    if atlas and not seeds and label_map is None:
        name = DEFAULT_ATLAS if atlas is True else atlas
        got, resid, _ = atlas_seeds(filled, sub_affine, volume.spacing, foot.side, atlas=name)
        ok = resid <= ATLAS_MAX_RESIDUAL_MM and len({s.name for s in got}) >= SEED_FLOOD_MIN
        log.info(
            "segment: atlas fit %.2f mm median, %d seeds %s",
            resid,
            len(got),
            "used" if ok else "rejected",
        )
        if ok:
            seeds = got
        lap("atlas")
    hints, forced_at = seed_markers(filled.shape, sub_affine, volume.spacing, seeds, label_map, box)
    if seeds and label_map is None and len({n for _, n in forced_at}) >= SEED_FLOOD_MIN:
        # one seed per bone: the seeds are the markers (see regions.seeded_flood)
        got = {name for _, name in forced_at}
        by_bone: dict[str, list] = {}
        for s in seeds:  # several atlas seeds of a bone: their mean (~ mid-shaft)
            if s.name in got:
                by_bone.setdefault(s.name, []).append(s.point)
        pts = {n: np.mean(p, axis=0) for n, p in by_bone.items()}
        # a first flood of the seeds alone: each metatarsal runs on through its toe, and the
        # toe markers are the automatic ones beyond the metatarsal head
        first = seeded_flood(filled, sheet, volume.spacing, hints)
        rays = {n: int(first[tuple(p)]) for p, n in forced_at if n.startswith("metatarsal_")}
        shafts, toes = ray_markers(
            solid & filled, sheet, volume.spacing, sub_affine, pts, first=first, rays=rays
        )
        if shafts is not None:
            hints = np.where(hints > 0, hints, shafts)
        regions = seeded_flood(filled, sheet, volume.spacing, hints, extra=toes)
    else:
        regions = separate(
            filled, sheet, volume.spacing, seeds=hints, joint=joint, merge=merge, core=solid
        )
    regions = refine_surface(regions, hu, volume.spacing, bone_hu=bone_hu)
    lap("separate")
    forced = {}
    for p, name in forced_at:
        k = int(regions[tuple(p)])
        if k:
            forced[k] = name
    labels, names, side = name_regions(
        regions, sub_affine, volume.spacing, side=foot.side, forced=forced
    )
    lap("naming")
    return labels, names, skin, side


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


def segment_ct(
    volume: Volume,
    side: str = "right",
    seeds: list[Seed] | None = None,
    *,
    label_map: np.ndarray | None = None,
    bone_hu: float = BONE_HU,
    joint: float = JOINT_SHEET,
    merge: float = MERGE_SHEET,
    atlas: bool | str = True,
) -> Segmentation:
    """Segment the feet of a CT into named bones and skin.

    Parameters
    ----------
    volume : Volume
    side : {"right", "left", "both"}
        Which foot to keep.
    seeds : list of Seed, optional
        User hints: one point (mm, patient LPS) per bone with its name.
    label_map : (planes, rows, cols) int, optional
        External label map on the CT grid (e.g. from 3D Slicer); each label is a hint marker.
    bone_hu : float
        Bone threshold (HU).
    joint, merge : float
        Sheetness thresholds of markers and merging (see :mod:`.regions`).
    atlas : bool or str
        Without seeds or a label map, place one seed per bone from a registered reference
        foot (:mod:`.atlas`) when it fits: True = :data:`.atlas.DEFAULT_ATLAS` (the VHF foot
        of the other side, mirrored), or a name (``"vhf_right"``, ``"vhf_left"``,
        ``"phantom"``, ``"contralateral"``); False: automatic markers only.

    Returns
    -------
    Segmentation

    Raises
    ------
    InputError
        No foot/bone found, the asked side is absent, or hints do not fit the CT.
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
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    feet = split_feet(volume, bone_hu=bone_hu)
    timings["feet"] = time.perf_counter() - t0
    want = ("right", "left") if side == "both" else (side,)
    known = [f.side for f in feet if f.side is not None]
    if known and not set(want) <= set(known):
        raise InputError(f"--side {side}: the CT holds the {' and '.join(known)} foot only")
    if known:
        feet = [f for f in feet if f.side in want]
    labels = np.zeros(volume.shape, np.uint8)
    skin = np.zeros(volume.shape, bool)
    names: dict[int, str] = {}
    sides = []
    for foot in feet:
        lab, nm, sk, got = _one_foot(
            volume, foot, seeds, label_map, bone_hu, joint, merge, timings, atlas
        )
        if got not in want:
            raise InputError(f"--side {side}: the CT holds a {got} foot only")
        off = LEFT_OFFSET if (side == "both" and got == "left") else 0
        pre = f"{got}_" if side == "both" else ""
        region = labels[foot.box]
        region[lab > 0] = lab[lab > 0] + off
        skin[foot.box] |= sk
        names.update({k + off: pre + n for k, n in nm.items()})
        sides.append(got)
    return Segmentation(
        labels=labels,
        names=dict(sorted(names.items())),
        skin=skin,
        sides=tuple(sides),
        affine=np.array(volume.affine, float),
        spacing=tuple(volume.spacing),
        timings=timings,
    )

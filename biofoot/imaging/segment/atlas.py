"""Atlas seeds: one seed point per bone for a new foot, from a registered reference foot.

The automatic markers of :mod:`.regions` cut thin bones at their medullary canal and miss
tight joints, so the automatic path can instead *place the seeds itself*: a reference foot
(an :class:`Atlas`: the surface of its filled bone mask and one seed point per bone) is
mirrored when it is of the other side, aligned to the new foot's bone surface by principal
axes (all four proper sign choices) and refined by a similarity ICP (rotation, translation,
uniform scale in :data:`SCALE_RANGE`, trimmed to the closest :data:`TRIM` of the pairs); the
mapped seed points, each moved to the deepest bone voxel within :data:`SNAP_MM`, then drive
:func:`.regions.seeded_flood`. A fit whose median surface distance exceeds
:data:`MAX_RESIDUAL_MM` is rejected (the caller falls back to the automatic markers).
An accepted fit is then refined bone by bone (:mod:`.local`: each reference bone's free
surface by its own point-to-plane rigid ICP, within a few mm and degrees), and the seeds and
the transferred labels of a refined bone follow its own transform.

References (:data:`ATLASES`, data in the package file
``biofoot/imaging/segment/data/atlases.json``, made by :mod:`.atlas_build`):

- ``vhf_right`` / ``vhf_left``: the Visible Human Female right / left foot, from its seeded
  segmentation (``cases/vhf_*_seeds.toml``); seeds = the deepest voxel of each bone.
- ``phantom``: the truth of :func:`biofoot.imaging.make_phantom` (analytic bones, neutral
  ankle, no toes); seeds = the deepest voxel of each bone.

The default (:data:`DEFAULT_ATLAS` = ``"contralateral"``) takes the VHF foot of the *other*
side, mirrored: on the VHF CT no foot is ever segmented with its own labels (but the two
feet are of one specimen, so this is a leave-one-side-out test, not a new anatomy).
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from importlib.resources import files

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from biofoot.errors import InputError
from biofoot.imaging.segment.local import (
    LEG,
    MAX_SHIFT_MM,
    MAX_TURN_DEG,
    _angle_deg,
    refine_bones,
    refit_to_labels,
)
from biofoot.imaging.segment.local import apply as apply_move
from biofoot.imaging.segment.local import undo as undo_move
from biofoot.imaging.segment.seeds import Seed

log = logging.getLogger(__name__)

#: Uniform scale range of the fit (new foot / reference).
SCALE_RANGE = (0.8, 1.25)
#: Fraction of closest point pairs used per ICP step.
TRIM = 0.9
#: ICP iterations per start (at most): it stops when no point moves by
#: :data:`CONVERGED_MM` any more. 40 fixed steps (before) left the VHF crop fits unconverged
#: (2.34 mm median instead of 1.45 after 150, the transferred labels 2-5 mm off).
ITERATIONS = 300
CONVERGED_MM = 0.01
#: ICP steps of each of the four starts before the best one runs on.
SCREEN_STEPS = 40
#: Largest accepted median surface distance (mm): with the ICP converged the VHF feet and every
#: corpus variant fit each other at 1.16-1.46 mm; the phantom (analytic bones, no toes) at
#: 2.42 mm, rejected (2.5 mm, chosen for the unconverged fits of 2.0-2.4 mm, took it).
MAX_RESIDUAL_MM = 2.0
#: A fit worse than this (median, mm) starts again from reference crops of the view's size
#: (:func:`fit`): the converged fit of the VHF crop is 1.45 mm; the cone-beam-like corpus view
#: ends at 2.33 mm from the whole reference's axes, at 1.16 mm from a crop's.
RESTART_MM = 1.5
#: A mapped seed moves to the deepest bone voxel within this distance (mm).
SNAP_MM = 2.0
#: A fit needs this share of the reference points inside the target's field of view.
MIN_INSIDE = 0.3
#: A fit to a cut view worse than RESTART_MM starts again from reference crops of the
#: view's size centred at these quantiles of the reference's long axis.
CROP_QUANTILES = (0.2, 0.35, 0.5, 0.65, 0.8)
#: A crop is centred on the median of the reference points this near (mm, along the axis).
CROP_SLAB_MM = 10.0
#: A fit that maps at least this share of the reference points inside the field of view sees
#: the whole foot: no crop restarts (they are for cut views; the phantom maps 100 %).
COMPLETE_VIEW = 0.99
#: Registrations kept per process (:func:`atlas_seeds`): the same foot block is fitted once.
CACHE_SIZE = 16
#: Target surface points used (at most).
MAX_TARGET_POINTS = 40000
#: Surface points stored per reference.
ATLAS_POINTS = 4000
#: After the whole-foot fit, each reference bone is refined by its own rigid fit
#: (:mod:`.local`).
LOCAL_REFINE = True
#: Default reference: the VHF foot of the other side (see the module docstring).
DEFAULT_ATLAS = "contralateral"
#: Seed points per bone in a reference (at most): the deepest voxel, then farthest-point
#: samples of the bone's deep interior. Several seeds per bone make the flood of a large or
#: irregular bone (calcaneus, cuboid, cuneiforms) reach its far parts before a neighbour
#: does; on the VHF contralateral test 1 seed gave 10/9 correct bones (right/left), 4 seeds
#: 12/12 (3–5 seeds and spacings 6–10 mm gave 12–13 / 9–12).
SEEDS_PER_BONE = 4
#: Smallest spacing of the seeds of one bone (mm).
SEED_SPACING_MM = 10.0
#: Seeds lie at least this deep in their bone, or half its largest depth if that is more
#: (mm): deeper than the registration error, so that a mapped seed stays in its bone.
SEED_DEPTH_MM = 2.5


@dataclass(frozen=True)
class Atlas:
    """A reference foot for :func:`atlas_seeds`.

    Attributes
    ----------
    name : str
    side : {"right", "left"}
    points : (n, 3) float
        Surface points of the filled bone mask, patient LPS mm.
    seeds : dict
        bone name -> (k, 3) float seed points (mm) inside the bone, the deepest first.
    source : str
        Where it comes from (one line).
    labels : (planes, rows, cols) uint8 or None
        The reference's label map (cropped to its bones), for label transfer
        (:func:`transfer_labels`); None for a reference without one.
    label_affine : (4, 4) float or None
        Voxel → patient LPS mm of ``labels``.
    label_names : dict
        label -> bone name of ``labels``.
    """

    name: str
    side: str
    points: np.ndarray
    seeds: dict
    source: str
    labels: np.ndarray | None = None
    label_affine: np.ndarray | None = None
    label_names: dict = field(default_factory=dict)


def encode_points(points: np.ndarray) -> str:
    """Points (n, 3) mm → base64 of little-endian int16 triples in 0.1 mm."""
    q = np.rint(np.asarray(points, float) * 10.0)
    if np.abs(q).max(initial=0) > np.iinfo(np.int16).max:
        raise InputError("atlas points beyond +-3276 mm cannot be stored")
    return base64.b64encode(q.astype("<i2").tobytes()).decode("ascii")


def decode_points(text: str) -> np.ndarray:
    """Inverse of :func:`encode_points`: (n, 3) float mm."""
    raw = base64.b64decode(text)
    return np.frombuffer(raw, "<i2").reshape(-1, 3).astype(float) / 10.0


def encode_labels(labels: np.ndarray) -> str:
    """A uint8 label volume → base64 of its zlib-compressed C-order bytes (deterministic)."""
    raw = np.ascontiguousarray(labels, np.uint8).tobytes()
    return base64.b64encode(zlib.compress(raw, 9)).decode("ascii")


def decode_labels(text: str, shape) -> np.ndarray:
    """Inverse of :func:`encode_labels`: (planes, rows, cols) uint8."""
    raw = zlib.decompress(base64.b64decode(text))
    return np.frombuffer(raw, np.uint8).reshape(tuple(int(n) for n in shape)).copy()


def atlas_from_labels(
    labels: np.ndarray,
    names: dict,
    affine: np.ndarray,
    spacing,
    *,
    side: str,
    name: str,
    source: str,
    n_points: int = ATLAS_POINTS,
    seeded=None,
) -> Atlas:
    """Reference foot from a label map: surface of the bones' union, seeds per bone.

    A bone's seeds are its deepest voxel, then up to :data:`SEEDS_PER_BONE` - 1 farthest-point
    samples, at least :data:`SEED_SPACING_MM` apart, of its voxels deeper than
    ``max(SEED_DEPTH_MM, half its largest depth)``.

    Parameters
    ----------
    labels : (planes, rows, cols) int
        Bone labels (0 = background).
    names : dict
        label -> bone name: the bones of the stored label map.
    affine : (4, 4) float
        Voxel → patient LPS mm.
    spacing : (3,) float
    side, name, source : str
    n_points : int
        Surface points kept (evenly strided).
    seeded : collection of str, optional
        The bone names that get seeds (default: every name of ``names``).

    Returns
    -------
    Atlas
    """
    lab = np.asarray(labels)
    a = np.asarray(affine, float)
    bone = ndimage.binary_fill_holes(lab > 0)
    surf = np.argwhere(bone & ~ndimage.binary_erosion(bone))
    if len(surf) == 0:
        raise InputError(f"atlas {name}: the label map holds no bone")
    surf = surf[np.linspace(0, len(surf) - 1, min(n_points, len(surf))).astype(int)]
    seeds = {}
    for k, nm in names.items():
        if seeded is not None and nm not in seeded:
            continue
        m = lab == k
        if not m.any():
            continue
        box = ndimage.find_objects(m.astype(np.uint8))[0]
        box = tuple(slice(max(s.start - 1, 0), s.stop + 1) for s in box)
        depth = ndimage.distance_transform_edt(m[box], sampling=spacing)
        deep = np.argwhere(depth >= min(max(SEED_DEPTH_MM, 0.5 * depth.max()), depth.max()))
        xyz = (deep + [s.start for s in box]) @ a[:3, :3].T + a[:3, 3]
        chosen = [int(depth[tuple(deep.T)].argmax())]
        dist = np.linalg.norm(xyz - xyz[chosen[0]], axis=1)
        while len(chosen) < SEEDS_PER_BONE and dist.max() >= SEED_SPACING_MM:
            chosen.append(int(dist.argmax()))
            dist = np.minimum(dist, np.linalg.norm(xyz - xyz[chosen[-1]], axis=1))
        seeds[nm] = np.round(xyz[chosen], 1)
    pts = surf @ a[:3, :3].T + a[:3, 3]
    # the label map of the named bones, cropped to them (+ 1 voxel)
    keep = np.zeros(int(lab.max()) + 1, np.uint8)
    for k in names:
        if 0 < int(k) < keep.size:
            keep[int(k)] = int(k)
    kept = keep[lab]
    idx = np.argwhere(kept > 0)
    lo = np.maximum(idx.min(axis=0) - 1, 0)
    hi = np.minimum(idx.max(axis=0) + 2, lab.shape)
    crop = kept[tuple(slice(int(i), int(j)) for i, j in zip(lo, hi, strict=True))]
    crop_aff = a.copy()
    crop_aff[:3, 3] = a[:3, :3] @ lo + a[:3, 3]
    return Atlas(
        name,
        side,
        np.round(pts, 1),
        seeds,
        source,
        labels=crop.astype(np.uint8),
        label_affine=crop_aff,
        label_names={int(k): n for k, n in names.items() if (crop == int(k)).any()},
    )


#: The package data file of the stored references (written by :mod:`.atlas_build`).
ATLAS_FILE = "atlases.json"


@lru_cache(maxsize=1)
def _atlas_file() -> dict:
    """The stored references: name -> {side, source, seeds {bone: [[x, y, z], ...] mm},
    points: surface points, patient LPS in 0.1 mm as little-endian int16 triples, base64}."""
    res = files("biofoot.imaging.segment").joinpath("data", ATLAS_FILE)
    try:
        return json.loads(res.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"atlas data {res}: cannot be read ({exc}); reinstall biofoot") from exc


@lru_cache(maxsize=8)
def get_atlas(name: str) -> Atlas:
    """The stored reference ``name`` (one of :data:`ATLASES`)."""
    data = _atlas_file()
    if name not in data:
        raise InputError(f"unknown atlas {name!r}; expected one of {', '.join(ATLASES)}")
    d = data[name]
    pts = decode_points(d["points"])
    seeds = {k: np.asarray(v, float).reshape(-1, 3) for k, v in d["seeds"].items()}
    lab = d.get("labels")
    if lab is None:
        return Atlas(name, d["side"], pts, seeds, d["source"])
    return Atlas(
        name,
        d["side"],
        pts,
        seeds,
        d["source"],
        labels=decode_labels(lab["data"], lab["shape"]),
        label_affine=np.asarray(lab["affine"], float).reshape(4, 4),
        label_names={int(k): v for k, v in lab["names"].items()},
    )


#: Stored references (see the module docstring).
ATLASES = ("vhf_right", "vhf_left", "phantom")


def resolve_atlas(name: str, side: str | None) -> str:
    """Reference name for a foot: ``"contralateral"`` → the VHF foot of the other side."""
    if name == "contralateral":
        return "vhf_left" if side == "right" else "vhf_right"
    if name not in ATLASES:
        raise InputError(
            f"unknown atlas {name!r}; expected 'contralateral' or one of {', '.join(ATLASES)}"
        )
    return name


def reference() -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Surface points (n, 3) mm and seeds {name: (k, 3) mm} of the ``vhf_right`` reference."""
    a = get_atlas("vhf_right")
    return a.points, a.seeds


def _surface_points(filled: np.ndarray, affine: np.ndarray) -> np.ndarray:
    surf = filled & ~ndimage.binary_erosion(filled)
    idx = np.argwhere(surf)
    if len(idx) > MAX_TARGET_POINTS:
        idx = idx[:: int(np.ceil(len(idx) / MAX_TARGET_POINTS))]
    a = np.asarray(affine, float)
    return idx @ a[:3, :3].T + a[:3, 3]


def _pca(p):
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    return c, vt


def _inside(x: np.ndarray, box) -> np.ndarray:
    if box is None:
        return np.ones(len(x), bool)
    return np.all((x >= box[0]) & (x <= box[1]), axis=1)


def _icp_run(ref, target, tree, box, rot, s, t, steps):
    """Similarity ICP from (rot, s, t), at most ``steps`` iterations (stops when converged);
    returns (median distance, rot, s, t)."""
    prev = None
    for _ in range(steps):
        x = s * ref @ rot.T + t
        if prev is not None and np.abs(x - prev).max() < CONVERGED_MM:
            break
        prev = x
        keep = _inside(x, box)
        if keep.sum() < MIN_INSIDE * len(ref):
            keep[:] = True
        dist, j = tree.query(x[keep])
        ok = dist <= np.quantile(dist, TRIM)
        a, b = ref[keep][ok], target[j[ok]]
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        u, sg, wt = np.linalg.svd((a - ca).T @ (b - cb))
        d = np.diag([1.0, 1.0, np.sign(np.linalg.det(wt.T @ u.T))])
        rot = wt.T @ d @ u.T
        s = float(np.clip((sg * np.diag(d)).sum() / ((a - ca) ** 2).sum(), *SCALE_RANGE))
        t = cb - s * rot @ ca
    x = s * ref @ rot.T + t
    keep = _inside(x, box)
    if keep.sum() < MIN_INSIDE * len(ref):
        med = np.inf
    else:
        med = float(np.median(tree.query(x[keep])[0]))
    return med, rot, s, t


def _icp(ref, target, tree, box, cr, vr, ct, vt, converge=True):
    """The four proper sign choices of the principal axes, :data:`SCREEN_STEPS` ICP steps
    each; the best one then runs on to convergence (at most :data:`ITERATIONS`)."""
    best = None
    for sx in (1, -1):
        for sy in (1, -1):
            rot = vt.T @ np.diag([sx, sy, sx * sy]) @ vr
            got = _icp_run(ref, target, tree, box, rot, 1.0, ct - rot @ cr, SCREEN_STEPS)
            if best is None or got[0] < best[0]:
                best = got
    if not converge or not np.isfinite(best[0]):
        return best
    return _converge(ref, target, tree, box, best)


def _converge(ref, target, tree, box, best):
    """Run a screened fit on to convergence; the better of the two."""
    _, rot, s, t = best
    done = _icp_run(ref, target, tree, box, rot, s, t, ITERATIONS)
    # in a cut view the points mapped outside the box drop out of the fit, and a long run can
    # slide the reference out of the view (fewer, better-fitting points): keep the better one
    return done if done[0] <= best[0] else best


def fit(
    ref: np.ndarray, target: np.ndarray, box=None, *, restart: bool = True, start=None
) -> tuple[float, np.ndarray, float, np.ndarray]:
    """Similarity ICP of ``ref`` (n, 3) onto ``target`` (m, 3), from the principal axes.

    ``box`` = (lo (3,), hi (3,)) mm: the field of view of the target. Reference points mapped
    outside it (toes, a tibia shaft the scan does not hold) take no part in the fit or its
    residual; when the fit is poor (a view that cuts much of the foot), it starts again from
    the principal axes of reference crops of the view's size (:data:`CROP_QUANTILES`).

    ``start``: the result of an earlier ``fit(ref, target, box, restart=False)`` (the same
    inputs), so that only the restarts run.

    Returns (median distance mm, R (3, 3), scale, t (3,)): ``x -> scale * R @ x + t``.
    """
    tree = cKDTree(target)
    cr, vr = _pca(ref)
    ct, vt = _pca(target)
    best = _icp(ref, target, tree, box, cr, vr, ct, vt) if start is None else start
    if restart and box is not None and best[0] > RESTART_MM:
        # a cut view: start again from the axes of the reference parts of the view's size,
        # centred along the reference's long axis
        half = 0.5 * (np.asarray(box[1]) - np.asarray(box[0]))
        along = (ref - cr) @ vr[0]
        for q in CROP_QUANTILES:
            near = np.abs(along - np.quantile(along, q)) <= CROP_SLAB_MM
            centre = np.median(ref[near], axis=0)
            crop = ref[np.all(np.abs(ref - centre) <= half, axis=1)]
            if len(crop) < MIN_INSIDE * len(ref) * 0.5:
                continue
            cr2, vr2 = _pca(crop)
            again = _icp(ref, target, tree, box, cr2, vr2, ct, vt, converge=False)
            if again[0] < best[0]:
                again = _converge(ref, target, tree, box, again)  # only a better start runs on
                if again[0] < best[0]:
                    best = again
    return best


def atlas_seeds(
    filled: np.ndarray,
    affine: np.ndarray,
    spacing,
    side: str | None,
    *,
    atlas: str | Atlas = DEFAULT_ATLAS,
    radius_mm: float = 2.0,
    deform: bool = False,
    labels: bool = False,
    local: dict | None = None,
) -> tuple:
    """Seeds for a foot block from a registered reference.

    Parameters
    ----------
    filled : (planes, rows, cols) bool
        Filled bone mask of the foot block.
    affine : (4, 4) float
        Block voxel → patient LPS mm.
    spacing : (3,) float
    side : {"right", "left"} or None
        None: both mirrorings are tried, the better fit wins.
    atlas : str or Atlas
        A name of :data:`ATLASES`, ``"contralateral"`` (:func:`resolve_atlas`) or a reference.
    radius_mm : float
        Radius of the seed balls (mm).
    deform : bool
        After the similarity fit, carry the seeds by a smooth deformation of the reference
        surface onto the target (:mod:`.deform`).
    labels : bool
        Also return the reference's label map carried onto the block by the similarity fit
        (:func:`transfer_labels`).
    local : dict, optional
        Per-bone corrections to use instead of the fit's own (:func:`refit`).

    Returns
    -------
    seeds : list of Seed
        Several per bone (same name), the deepest first.
    residual : float
        Median surface distance of the fit (mm).
    side : str
    prior : (labels (planes, rows, cols) uint8, names dict)
        Only with ``labels=True``.
    """
    a = np.asarray(affine, float)
    ((med, rot, s, t), sd, m, ref, own), target, box = _register_block(filled, a, side, atlas)
    local = own if local is None else local
    if labels:
        prior = transfer_labels(ref, filled, a, rot, s, t, m, local=local)
    inv = np.linalg.inv(a)
    depth = ndimage.distance_transform_edt(filled, sampling=spacing)
    r = np.ceil(SNAP_MM / np.asarray(spacing, float)).astype(int)
    warp = None
    if deform:
        from biofoot.imaging.segment.deform import apply_warp, warp_field

        src = s * (ref.points * m) @ rot.T + t
        u = warp_field(src, target, inside=_inside(src, box))
        warp = (apply_warp, src, u)
    out = []
    for name, pts in ref.seeds.items():
        for p in np.asarray(pts, float).reshape(-1, 3):
            q = s * rot @ (p * m) + t
            if warp is not None:
                q = warp[0](q, warp[1], warp[2])[0]
            elif name in local:
                q = apply_move(q[None], local[name])[0]
            c = np.rint(q @ inv[:3, :3].T + inv[:3, 3]).astype(int)
            lo = np.clip(c - r, 0, np.array(filled.shape) - 1)
            hi = np.clip(c + r + 1, 1, np.array(filled.shape))
            sub = depth[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
            if sub.size == 0 or sub.max() <= 0:
                continue
            b = np.array(np.unravel_index(int(sub.argmax()), sub.shape)) + lo
            x = b @ a[:3, :3].T + a[:3, 3]
            out.append(Seed(name, tuple(float(v) for v in x), radius_mm))
    if labels:
        return out, med, sd, prior
    return out, med, sd


def atlas_labels(filled, affine, side, atlas, within, local=None) -> tuple[np.ndarray, dict]:
    """The reference's labels carried onto every voxel of ``within`` by the fit of
    :func:`atlas_seeds` to ``filled`` (the same fit: cached).

    Parameters
    ----------
    filled : (planes, rows, cols) bool
        The bone mask the fit was made to.
    affine : (4, 4) float
        Block voxel -> patient LPS mm.
    side : str or None
    atlas : str or Atlas
    within : (planes, rows, cols) bool
        Voxels to label (e.g. the skin: bone the threshold missed).
    local : dict, optional
        Per-bone corrections to use instead of the fit's own (:func:`refit`).

    Returns
    -------
    labels : (planes, rows, cols) uint8
    names : dict
        label -> bone name.
    """
    a = np.asarray(affine, float)
    ((_, rot, s, t), _, m, ref, own), _, _ = _register_block(filled, a, side, atlas)
    return transfer_labels(ref, within, a, rot, s, t, m, local=own if local is None else local)


def refit(filled, affine, side, atlas, labels, names) -> dict:
    """Per-bone corrections of the fit of :func:`atlas_seeds` to ``filled``, refitted onto a
    first segmentation of the block (``labels``, ``names``: :func:`.local.refit_to_labels`).
    Pass the result as ``local`` to :func:`atlas_seeds` and :func:`atlas_labels`."""
    a = np.asarray(affine, float)
    ((_, rot, s, t), _, m, ref, local), _, _ = _register_block(filled, a, side, atlas)
    return refit_to_labels(ref, m, rot, s, t, local, labels, names, a)


_CACHE: dict = {}


def _register_block(filled, a, side, atlas):
    """:func:`_register` of the filled bone mask's surface, the block's corners as the box;
    returns its result, the surface points and the box."""
    target = _surface_points(filled, a)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    corners = (corners * (np.array(filled.shape) - 1)) @ a[:3, :3].T + a[:3, 3]
    box = (corners.min(axis=0), corners.max(axis=0))
    return _register(filled, a, target, box, side, atlas), target, box


#: A whole-foot fit up to this median (mm) is judged again after the bones' corrections when
#: the leg turns (:func:`.local.refine_leg`): the VHF with its leg turned 45 degrees forward
#: over the foot fits at 2.19 mm, 1.26 mm with the leg turned back and the foot refitted.
LEG_RESIDUAL_MM = 3.0


_BONES: dict = {}


def _leg_turned(local: dict) -> bool:
    """Whether :func:`.local.refine_leg` turned the leg (its bones' corrections beyond one
    bone's own limit)."""
    return any(
        n in local
        and (_angle_deg(local[n][0]) > MAX_TURN_DEG or np.linalg.norm(local[n][2]) > MAX_SHIFT_MM)
        for n in LEG
    )


def _point_bones(ref: Atlas) -> np.ndarray:
    """The reference bone (label name, '' for none) nearest to each of ``ref.points``."""
    key = (ref.name, id(ref.points))
    if key not in _BONES:
        lab = np.asarray(ref.labels)
        la = np.asarray(ref.label_affine, float)
        _, near = ndimage.distance_transform_edt(lab == 0, return_indices=True)
        q = np.rint((ref.points - la[:3, 3]) @ np.linalg.inv(la[:3, :3]).T).astype(np.int64)
        q = np.clip(q, 0, np.array(lab.shape) - 1)
        k = lab[tuple(near[:, q[:, 0], q[:, 1], q[:, 2]])]
        names = np.array([""] + [ref.label_names.get(i, "") for i in range(1, int(lab.max()) + 1)])
        _BONES[key] = names[k]
    return _BONES[key]


def corrected_median(ref: Atlas, mirror, rot, scale, t, local: dict, target, box) -> float:
    """Median distance (mm) of the reference's surface points to the target, each point carried
    by the whole-foot fit and its bone's correction in ``local`` (points mapped outside the
    box take no part)."""
    x = scale * (ref.points * mirror) @ np.asarray(rot).T + t
    bones = _point_bones(ref)
    for name, move in local.items():
        sel = bones == name
        if sel.any():
            x[sel] = apply_move(x[sel], move)
    keep = _inside(x, box)
    if not keep.any():
        return float("inf")
    return float(np.median(cKDTree(target).query(x[keep])[0]))


def _register(filled, affine, target, box, side, atlas):
    """The similarity fit of :func:`atlas_seeds`, cached per process on the inputs' bytes.

    Returns ((median mm, R (3, 3), scale, t (3,)), side, mirror (3,), Atlas, local): ``local``
    holds the bone-by-bone rigid corrections of :func:`.local.refine_bones` (name -> (R, c,
    t); empty for a rejected fit or with :data:`LOCAL_REFINE` off).
    """
    h = hashlib.sha1()
    for arr in (np.packbits(np.asarray(filled, bool)), np.asarray(filled.shape), affine):
        h.update(np.ascontiguousarray(arr).tobytes())
    h.update(repr(side).encode())
    if isinstance(atlas, Atlas):
        h.update(np.ascontiguousarray(atlas.points, float).tobytes())
        h.update(repr((atlas.side, sorted(atlas.seeds))).encode())
    else:
        h.update(repr(atlas).encode())
    key = h.hexdigest()
    hit = _CACHE.get(key)
    if hit is not None and (not isinstance(atlas, Atlas) or hit[3] is atlas):
        (med, rot, s, t), sd, m, ref, local = hit
        return (med, rot.copy(), s, t.copy()), sd, m.copy(), ref, dict(local)
    tries = [side] if side else ["right", "left"]
    best = None
    for sd in tries:
        ref = atlas if isinstance(atlas, Atlas) else get_atlas(resolve_atlas(atlas, sd))
        m = np.array([1.0, 1.0, 1.0]) if sd == ref.side else np.array([-1.0, 1.0, 1.0])
        res = fit(ref.points * m, target, box=box, restart=False)
        if best is None or res[0] < best[0][0]:
            best = (res, sd, m, ref)
    (med, rot, s, t), sd, m, ref = best
    if med > RESTART_MM:  # a cut view: the restarts, for the better side only
        x = s * (ref.points * m) @ rot.T + t
        if _inside(x, box).mean() < COMPLETE_VIEW:  # (a view of the whole foot: none)
            best = (fit(ref.points * m, target, box=box, start=best[0]), sd, m, ref)
    (med, rot, s, t), sd, m, ref = best
    local = {}
    if LOCAL_REFINE and med <= MAX_RESIDUAL_MM:
        local = refine_bones(ref, m, rot, s, t, target, box)
    elif LOCAL_REFINE and med <= LEG_RESIDUAL_MM:
        local = refine_bones(ref, m, rot, s, t, target, box, only_if_leg=True)
    if local and _leg_turned(local):
        # the leg at another ankle angle than the reference's pulls the whole-foot fit: the
        # foot is fitted again without it, its bones refined from there, the fit judged again
        foot = ~np.isin(_point_bones(ref), LEG)
        _, rot, s, t = _icp_run(ref.points[foot] * m, target, cKDTree(target), box, rot, s, t,
                                ITERATIONS)  # fmt: skip
        local = refine_bones(ref, m, rot, s, t, target, box)
        med = corrected_median(ref, m, rot, s, t, local, target, box)
        log.info("segment: the foot fitted again without the leg: %.2f mm median", med)
    if med > MAX_RESIDUAL_MM:
        local = {}
    best = ((med, rot, s, t), sd, m, ref, local)
    if len(_CACHE) >= CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = best
    return (med, rot.copy(), s, t.copy()), sd, m.copy(), ref, dict(local)


def transfer_labels(
    ref: Atlas, filled, affine, rot, scale, t, mirror, *, local=None
) -> tuple[np.ndarray, dict]:
    """The reference's label map carried onto a foot block by the fit ``x = s R (m p) + t``.

    Each voxel of the target's filled bone mask takes the label of the reference voxel its
    position maps back to (nearest voxel; 0 outside the reference's bones). A bone with a
    correction in ``local`` (:func:`.local.refine_bones`: name -> (R, c, t)) is carried by
    the fit followed by its correction instead: its voxels are those that map back into it
    through its own transform; a voxel two bones claim that way stays 0 (unknown).

    Returns
    -------
    labels : (planes, rows, cols) uint8
        Reference label ids on the block (0 = none or outside the filled mask).
    names : dict
        label -> bone name.
    """
    out = np.zeros(filled.shape, np.uint8)
    if ref.labels is None:
        return out, {}
    a = np.asarray(affine, float)
    inv = np.linalg.inv(np.asarray(ref.label_affine, float))
    shape = np.asarray(ref.labels.shape)

    def back(x, move=None):
        """Target points (k, 3) mm -> reference voxel indices (k, 3) and in-bounds flags."""
        x = undo_move(x, move)
        p = ((x - t) @ np.asarray(rot)) / scale * mirror  # rows: R^T (x - t) / s, then m
        q = np.rint(p @ inv[:3, :3].T + inv[:3, 3]).astype(np.int64)
        return q, np.all((q >= 0) & (q < shape), axis=1)

    idx = np.argwhere(filled)
    x = idx @ a[:3, :3].T + a[:3, 3]
    q, ok = back(x)
    got = np.zeros(len(idx), np.uint8)
    got[ok] = ref.labels[tuple(q[ok].T)]
    local = local or {}
    moved = {k for k, n in ref.label_names.items() if n in local}
    if moved:
        got[np.isin(got, list(moved))] = 0
        claims = np.zeros(len(idx), np.uint8)
        boxes = ndimage.find_objects(ref.labels.astype(np.int32))
        la = np.asarray(ref.label_affine, float)
        for k in sorted(moved):
            if k > len(boxes) or boxes[k - 1] is None:
                continue
            # the bone's reference box, carried to the target: the voxels to look at
            ends = [(bb.start - 1, bb.stop) for bb in boxes[k - 1]]
            corners = np.array([[i, j, m] for i in ends[0] for j in ends[1] for m in ends[2]])
            move = local[ref.label_names[k]]
            pc = corners @ la[:3, :3].T + la[:3, 3]
            xc = apply_move(scale * (pc * mirror) @ np.asarray(rot).T + t, move)
            near = np.all((x >= xc.min(axis=0) - 1.0) & (x <= xc.max(axis=0) + 1.0), axis=1)
            sel = np.flatnonzero(near)
            qk, okk = back(x[sel], move)
            hit = np.zeros(len(sel), bool)
            hit[okk] = ref.labels[tuple(qk[okk].T)] == k
            sel = sel[hit]
            claims[sel] += 1
            got[sel] = np.where(got[sel] == 0, k, got[sel])
        # a voxel claimed by a moved bone and by another bone: unknown
        clash = (claims > 1) | ((claims == 1) & ~np.isin(got, list(moved)) & (got > 0))
        got[clash] = 0
    out[tuple(idx.T)] = got
    return out, dict(ref.label_names)

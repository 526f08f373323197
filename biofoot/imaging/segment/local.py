"""Bone-by-bone rigid refinement of an atlas fit.

One similarity transform (:func:`.atlas.fit`) carries a whole reference foot onto a new one,
but two feet differ by more than that: the toes, the tibia and the forefoot bones move at
their joints (standing against lying, another person's arch). After the whole-foot fit each
reference bone's *free* surface — its surface points farther than :data:`FREE_MM` from every
other bone, i.e. not a joint face, which a tight joint hides in the new foot's bone mask —
is refined by its own trimmed rigid ICP onto the new foot's bone surface, within
:data:`MAX_SHIFT_MM` and :data:`MAX_TURN_DEG` of the whole-foot fit (a farther move is a
slide onto a neighbour's surface: refused, the bone keeps the whole-foot fit). A refinement
is kept only where it lowers the bone's median surface distance.

Units: millimetres, patient LPS.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

#: A reference bone's surface point counts as free surface this far from every other bone (mm).
FREE_MM = 2.0
#: Free surface points per bone used in its fit (at most, evenly strided).
BONE_POINTS = 1500
#: Fewest free surface points inside the field of view for a bone to be refined.
MIN_POINTS = 60
#: ICP iterations per bone (at most); stops when no point moves by CONVERGED_MM.
ITERATIONS = 40
CONVERGED_MM = 0.01
#: Neighbours of a target point that give its normal.
NORMAL_K = 12
#: Share of the closest pairs that pull, and the farthest pair that may (mm).
TRIM = 0.8
MAX_PAIR_MM = 4.0
#: Largest accepted move of a bone from the whole-foot fit: centroid shift (mm), rotation (deg).
MAX_SHIFT_MM = 4.0
MAX_TURN_DEG = 15.0
#: Fit the tibia and fibula together about the ankle first (:func:`refine_leg`).
REFINE_LEG = True

log = logging.getLogger(__name__)

_POINTS: dict = {}


def free_surface(
    labels: np.ndarray,
    names: dict,
    affine: np.ndarray,
    *,
    free_mm: float = FREE_MM,
    max_points: int = BONE_POINTS,
) -> dict[str, np.ndarray]:
    """Free surface points of each bone of a reference label map.

    Parameters
    ----------
    labels : (planes, rows, cols) int
        Reference labels (0 = background).
    names : dict
        label -> bone name.
    affine : (4, 4) float
        Voxel -> patient LPS mm.
    free_mm : float
        Distance from every other bone (mm); 0: every surface voxel, joint faces included.
    max_points : int
        Points kept per bone (at most, evenly strided).

    Returns
    -------
    dict
        bone name -> (n, 3) float points (mm): surface voxels of the bone farther than
        ``free_mm`` from any other bone.
    """
    a = np.asarray(affine, float)
    sp = np.linalg.norm(a[:3, :3], axis=0)
    lab = np.asarray(labels)
    boxes = ndimage.find_objects(lab.astype(np.int32))
    pad = int(np.ceil(FREE_MM / sp.min())) + 2
    out = {}
    for k, name in sorted(names.items()):
        if k > len(boxes) or boxes[k - 1] is None:
            continue
        box = tuple(
            slice(max(b.start - pad, 0), min(b.stop + pad, n))
            for b, n in zip(boxes[k - 1], lab.shape, strict=True)
        )
        sub = lab[box]
        m = sub == k
        surf = m & ~ndimage.binary_erosion(m)
        other = (sub > 0) & ~m
        if other.any() and free_mm > 0:
            surf &= ndimage.distance_transform_edt(~other, sampling=sp) > free_mm
        idx = np.argwhere(surf) + [b.start for b in box]
        if len(idx) > max_points:
            idx = idx[np.linspace(0, len(idx) - 1, max_points).astype(int)]
        out[name] = idx @ a[:3, :3].T + a[:3, 3]
    return out


def reference_free_surface(ref) -> dict[str, np.ndarray]:
    """:func:`free_surface` of an :class:`.atlas.Atlas` (kept per process)."""
    key = (ref.name, id(ref.labels))
    if key not in _POINTS:
        _POINTS[key] = free_surface(ref.labels, ref.label_names, ref.label_affine)
    return _POINTS[key]


def _angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def surface_normals(
    points: np.ndarray, tree: cKDTree | None = None, k: int = NORMAL_K
) -> np.ndarray:
    """Unit normals (m, 3) of a surface point set: the least-variance direction of each
    point's ``k`` nearest neighbours (sign arbitrary: point-to-plane distances do not need it).
    """
    tree = cKDTree(points) if tree is None else tree
    _, j = tree.query(points, k=min(k, len(points)))
    nb = points[j] - points[j].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    return np.linalg.eigh(cov)[1][:, :, 0]


def refine_bone(
    x: np.ndarray, tree: cKDTree, normals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Trimmed point-to-plane rigid ICP of one bone's mapped points onto the target surface.

    Point-to-plane (each pair pulls along the target's normal only), because a bone slid along
    its own long axis is held only by its ends: point-to-point pairs on the sides pull it back
    and stall the fit short of the move.

    Parameters
    ----------
    x : (n, 3) float
        The bone's free surface points after the whole-foot fit (mm).
    tree : cKDTree
        Of the target's bone-surface points (mm).
    normals : (m, 3) float
        The target points' unit normals (:func:`surface_normals`).

    Returns
    -------
    (R (3, 3), c (3,), t (3,)) or None
        ``x -> R (x - c) + c + t``; None where the refinement is refused or does not lower
        the median distance.
    """
    got = _icp(x, tree, normals)
    if got is None:
        return None
    rot, c, t = got
    if np.linalg.norm(t) > MAX_SHIFT_MM or _angle_deg(rot) > MAX_TURN_DEG:
        return None
    before = float(np.median(tree.query(x)[0]))
    after = float(np.median(tree.query((x - c) @ rot.T + c + t)[0]))
    if after >= before:
        return None
    return rot, c, t


def _icp(x, tree, normals, iterations=ITERATIONS):
    """The trimmed point-to-plane ICP of :func:`refine_bone`, without its limits:
    ``(R, c, t)``, or None where too few pairs pull."""
    c = x.mean(axis=0)
    rot = np.eye(3)
    t = np.zeros(3)
    for _ in range(iterations):
        y = (x - c) @ rot.T + c + t
        d, j = tree.query(y)
        ok = (d <= np.quantile(d, TRIM)) & (d <= MAX_PAIR_MM)
        if ok.sum() < MIN_POINTS:
            return None
        a, b, n = y[ok], tree.data[j[ok]], normals[j[ok]]
        ca = a.mean(axis=0)
        # small rotation w about ca and shift v: minimise sum(((a - ca) x w + v + a - b) . n)^2
        m = np.hstack([np.cross(a - ca, n), n])
        r = ((b - a) * n).sum(axis=1)
        sol = np.linalg.lstsq(m, r, rcond=None)[0]
        w, v = sol[:3], sol[3:]
        step = Rotation.from_rotvec(w).as_matrix()
        # y' = step (y - ca) + ca + v, y = rot (x - c) + c + t
        rot = step @ rot
        t = step @ (c + t - ca) + ca + v - c
        if np.linalg.norm(v) + np.linalg.norm(w) * 50.0 < CONVERGED_MM:
            break
    return rot, c, t


#: The leg's bones, turned together about the ankle before each is refined (:func:`refine_leg`).
LEG = ("tibia", "fibula")
#: Turns of the leg about the ankle tried as starts (degrees, about the fitted foot's
#: medio-lateral axis): a lying specimen's plantar-flexed ankle against a standing foot's
#: differ by 30-40 degrees, beyond one bone's :data:`MAX_TURN_DEG`.
LEG_TURNS_DEG = tuple(range(-45, 50, 5))
#: The leg's fit is kept where it lowers the median distance of its points by this much (mm).
LEG_GAIN_MM = 0.25
#: ICP steps from each turn tried, and the best screened turns fitted on to convergence.
LEG_SCREEN_STEPS = 8
LEG_KEEP = 2


def refine_leg(x: np.ndarray, hinge, axis, tree: cKDTree, normals: np.ndarray):
    """One rigid correction for the tibia and fibula together, turned about the ankle.

    The whole-foot fit is held by the foot's many bones, so the leg comes wherever the
    reference's ankle angle puts it (the VHF's: lying, plantar-flexed). From each turn of
    :data:`LEG_TURNS_DEG` about ``axis`` through ``hinge`` a trimmed rigid ICP (no move limit)
    fits the leg's free surface points to the target, :data:`LEG_SCREEN_STEPS` steps; the
    :data:`LEG_KEEP` best run on to convergence, and the best fit (lowest median distance) is
    kept where it lowers the median by :data:`LEG_GAIN_MM` or more.

    Parameters
    ----------
    x : (n, 3) float
        The leg bones' free surface points after the whole-foot fit (mm).
    hinge : (3,) float
        A point on the ankle axis (mm): the fitted talus's centre.
    axis : (3,) float
        The fitted foot's medio-lateral direction.
    tree : cKDTree
        Of the target's bone-surface points (mm).
    normals : (m, 3) float

    Returns
    -------
    (R, c, t) or None
    """
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    before = float(np.median(tree.query(x)[0]))
    screened = []
    for deg in LEG_TURNS_DEG:  # a few ICP steps from each turn ...
        start = (Rotation.from_rotvec(np.deg2rad(deg) * axis).as_matrix(), np.asarray(hinge),
                 np.zeros(3))  # fmt: skip
        got = _icp(apply(x, start), tree, normals, iterations=LEG_SCREEN_STEPS)
        if got is not None:
            move = compose(start, got)
            screened.append((float(np.median(tree.query(apply(x, move))[0])), deg, move))
    best = (before - LEG_GAIN_MM, None)
    for _, _, move in sorted(screened, key=lambda m: m[:2])[:LEG_KEEP]:  # ... the best on
        got = _icp(apply(x, move), tree, normals, iterations=3 * ITERATIONS)
        if got is None:
            continue
        move = compose(move, got)
        med = float(np.median(tree.query(apply(x, move))[0]))
        if med < best[0]:
            best = (med, move)
    if best[1] is not None:
        log.info("segment: the leg turned %.0f deg about the ankle (median %.2f -> %.2f mm)",
                 _angle_deg(best[1][0]), before, best[0])  # fmt: skip
    return best[1]


def refine_bones(
    ref, mirror, rot, scale, t, target: np.ndarray, box=None, *, only_if_leg: bool = False
) -> dict:
    """Per-bone rigid corrections of the whole-foot fit ``x = s R (m p) + t``.

    Parameters
    ----------
    ref : Atlas
        With a label map (else no corrections).
    mirror : (3,) float
    rot : (3, 3) float
    scale : float
    t : (3,) float
    target : (m, 3) float
        The new foot's bone-surface points (mm).
    box : (lo (3,), hi (3,)) or None
        The target's field of view (mm): points mapped outside take no part.
    only_if_leg : bool
        Refine the bones only when :func:`refine_leg` turns the leg (else return {}): for a
        fit over the acceptance limit, which only the leg's turn can bring under it.

    Returns
    -------
    dict
        bone name -> (R, c, t) of :func:`refine_bone` (bones left at the whole-foot fit are
        absent).
    """
    if ref.labels is None:
        return {}
    target = np.asarray(target, float)
    tree = cKDTree(target)
    normals = surface_normals(target, tree)
    out = {}
    surf = reference_free_surface(ref)

    def mapped(name):
        x = scale * (surf[name] * mirror) @ np.asarray(rot).T + t
        if box is not None:
            x = x[np.all((x >= box[0]) & (x <= box[1]), axis=1)]
        return x

    leg = None
    if REFINE_LEG and all(n in surf for n in (*LEG, "talus")):
        x = np.vstack([mapped(n) for n in LEG])
        if len(x) >= MIN_POINTS:
            hinge = (scale * (surf["talus"] * mirror) @ np.asarray(rot).T + t).mean(axis=0)
            leg = refine_leg(x, hinge, np.asarray(rot) @ np.array([1.0, 0.0, 0.0]), tree, normals)
    if only_if_leg and leg is None:
        return {}
    for name in surf:
        x = mapped(name)
        if len(x) < MIN_POINTS:
            continue
        start = leg if name in LEG else None
        got = refine_bone(apply(x, start), tree, normals)
        if got is not None:
            out[name] = compose(start, got) if start is not None else got
        elif start is not None:
            out[name] = start
    log.info(
        "segment: %d bones refined by their own rigid fit (%s)",
        len(out),
        ", ".join(
            f"{n} {np.linalg.norm(m[2]):.1f} mm {_angle_deg(m[0]):.0f} deg" for n, m in out.items()
        ),
    )
    return out


def apply(points: np.ndarray, move) -> np.ndarray:
    """Points (k, 3) mm moved by one bone's correction ``(R, c, t)`` (None: unchanged)."""
    if move is None:
        return np.asarray(points, float)
    r, c, t = move
    return (np.asarray(points, float) - c) @ r.T + c + t


def undo(points: np.ndarray, move) -> np.ndarray:
    """The inverse of :func:`apply`."""
    if move is None:
        return np.asarray(points, float)
    r, c, t = move
    return (np.asarray(points, float) - c - t) @ r + c


#: Surface points per bone used in the refit to a first segmentation (at most, strided).
REFIT_POINTS = 3000

_SURFACE: dict = {}


def reference_surface(ref) -> dict[str, np.ndarray]:
    """Every surface point (mm) of each bone of an :class:`.atlas.Atlas`'s label map, joint
    faces included (:func:`free_surface` with ``free_mm=0``, at most :data:`REFIT_POINTS`
    per bone; kept per process)."""
    key = (ref.name, id(ref.labels))
    if key not in _SURFACE:
        _SURFACE[key] = free_surface(
            ref.labels, ref.label_names, ref.label_affine, free_mm=0.0, max_points=REFIT_POINTS
        )
    return _SURFACE[key]


def compose(first, then) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The correction ``(R, c, t)`` that applies ``first`` (None: none) and then ``then``."""
    r1, c1, t1 = first if first is not None else (np.eye(3), np.zeros(3), np.zeros(3))
    r2, c2, t2 = then
    return r2 @ r1, np.zeros(3), r2 @ (c1 + t1 - r1 @ c1 - c2) + c2 + t2


def refit_to_labels(
    ref, mirror, rot, scale, t, local: dict, labels: np.ndarray, names: dict, affine
) -> dict:
    """Per-bone rigid corrections refitted onto a first segmentation of the new foot.

    :func:`refine_bones` fits each reference bone's free surface to the new foot's whole bone
    surface, because a tight joint hides the joint faces there. Once the foot is segmented
    (the joints decided by the image and the first corrections), each bone has a surface of
    its own: every surface point of the reference bone (joint faces included), carried by the
    fit and its first correction, is fitted by :func:`refine_bone` (same trims and limits) to
    the surface of the label of the same name. The labels' faces on the block's faces (a cut
    of the view) and the reference points carried outside the block take no part.

    Parameters
    ----------
    ref : Atlas
    mirror : (3,) float
    rot : (3, 3) float
    scale : float
    t : (3,) float
        The whole-foot fit ``x = s R (m p) + t``.
    local : dict
        The first corrections (name -> (R, c, t)).
    labels : (planes, rows, cols) int
        The first segmentation of the block.
    names : dict
        label -> bone name.
    affine : (4, 4) float
        Block voxel -> patient LPS mm.

    Returns
    -------
    dict
        name -> (R, c, t): ``local`` with each refitted bone's correction composed with its
        refit (:func:`compose`).
    """
    if ref.labels is None:
        return dict(local)
    a = np.asarray(affine, float)
    lab = np.asarray(labels)
    shape = np.array(lab.shape)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    corners = (corners * (shape - 1)) @ a[:3, :3].T + a[:3, 3]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    surf = reference_surface(ref)
    boxes = ndimage.find_objects(lab.astype(np.int32))
    out = dict(local)
    moved = []
    for k, name in sorted(names.items()):
        if name not in surf or k > len(boxes) or boxes[k - 1] is None:
            continue
        box = tuple(
            slice(max(b.start - 1, 0), min(b.stop + 1, n))
            for b, n in zip(boxes[k - 1], lab.shape, strict=True)
        )
        m = lab[box] == k
        idx = np.argwhere(m & ~ndimage.binary_erosion(m, border_value=1))
        idx += [b.start for b in box]
        if len(idx) < 2 * MIN_POINTS:
            continue
        target = idx @ a[:3, :3].T + a[:3, 3]
        x = apply(scale * (surf[name] * mirror) @ np.asarray(rot).T + t, local.get(name))
        x = x[np.all((x >= lo) & (x <= hi), axis=1)]
        if len(x) < MIN_POINTS:
            continue
        tree = cKDTree(target)
        got = refine_bone(x, tree, surface_normals(target, tree))
        if got is not None:
            out[name] = compose(local.get(name), got)
            moved.append(f"{name} {np.linalg.norm(got[2]):.1f} mm {_angle_deg(got[0]):.0f} deg")
    log.info("segment: %d bones refitted to the first segmentation (%s)", len(moved),
             ", ".join(moved))  # fmt: skip
    return out

"""Atlas seeds: one seed point per bone for a new foot, from a registered reference foot.

The automatic markers of :mod:`.regions` cut thin bones at their medullary canal and miss
tight joints, so the automatic path can instead *place the seeds itself*: the reference
(:mod:`.atlas_data`, the VHF right foot's filled-bone surface and its 14 seed points from
``cases/vhf_right_seeds.toml``) is mirrored for a left foot, aligned to the new foot's
bone surface by principal axes (all four proper sign choices) and refined by a
similarity ICP (rotation, translation, uniform scale in :data:`SCALE_RANGE`, trimmed to the
closest :data:`TRIM` of the pairs); the mapped seed points, each moved to the deepest bone
voxel within :data:`SNAP_MM`, then drive :func:`.regions.seeded_flood`. A fit whose median
surface distance exceeds :data:`MAX_RESIDUAL_MM` is rejected (the caller falls back to the
automatic markers).

Caveat: with one reference the atlas only knows one anatomy, and that reference is the VHF
specimen itself — on the VHF feet this is not an independent test.
"""

from __future__ import annotations

import base64
from functools import lru_cache

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from biofoot.imaging.segment.seeds import Seed

#: Uniform scale range of the fit (new foot / reference).
SCALE_RANGE = (0.8, 1.25)
#: Fraction of closest point pairs used per ICP step.
TRIM = 0.9
#: ICP iterations per start.
ITERATIONS = 40
#: Largest accepted median surface distance (mm).
MAX_RESIDUAL_MM = 2.0
#: A mapped seed moves to the deepest bone voxel within this distance (mm).
SNAP_MM = 2.0
#: Target surface points used (at most).
MAX_TARGET_POINTS = 40000


@lru_cache(maxsize=1)
def reference() -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Reference surface points (n, 3) mm and seeds {name: (3,) mm} (a right foot)."""
    from biofoot.imaging.segment import atlas_data

    raw = base64.b64decode("".join(atlas_data.POINTS))
    pts = np.frombuffer(raw, "<i2").reshape(-1, 3).astype(float) / 10.0
    return pts, {k: np.asarray(v, float) for k, v in atlas_data.SEEDS.items()}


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


def fit(ref: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
    """Similarity ICP of ``ref`` (n, 3) onto ``target`` (m, 3), from the principal axes.

    Returns (median distance mm, R (3, 3), scale, t (3,)): ``x -> scale * R @ x + t``.
    """
    tree = cKDTree(target)
    cr, vr = _pca(ref)
    ct, vt = _pca(target)
    best = None
    for sx in (1, -1):
        for sy in (1, -1):
            rot = vt.T @ np.diag([sx, sy, sx * sy]) @ vr
            s, t = 1.0, ct - rot @ cr
            for _ in range(ITERATIONS):
                dist, j = tree.query(s * ref @ rot.T + t)
                ok = dist <= np.quantile(dist, TRIM)
                a, b = ref[ok], target[j[ok]]
                ca, cb = a.mean(axis=0), b.mean(axis=0)
                u, sg, wt = np.linalg.svd((a - ca).T @ (b - cb))
                d = np.diag([1.0, 1.0, np.sign(np.linalg.det(wt.T @ u.T))])
                rot = wt.T @ d @ u.T
                s = float(np.clip((sg * np.diag(d)).sum() / ((a - ca) ** 2).sum(), *SCALE_RANGE))
                t = cb - s * rot @ ca
            med = float(np.median(tree.query(s * ref @ rot.T + t)[0]))
            if best is None or med < best[0]:
                best = (med, rot, s, t)
    return best


def atlas_seeds(
    filled: np.ndarray, affine: np.ndarray, spacing, side: str | None, *, radius_mm: float = 2.0
) -> tuple[list[Seed], float, str]:
    """Seeds for a foot block from the registered reference.

    Parameters
    ----------
    filled : (planes, rows, cols) bool
        Filled bone mask of the foot block.
    affine : (4, 4) float
        Block voxel → patient LPS mm.
    spacing : (3,) float
    side : {"right", "left"} or None
        None: both mirrorings are tried, the better fit wins.

    Returns
    -------
    seeds : list of Seed
    residual : float
        Median surface distance of the fit (mm).
    side : str
    """
    ref, seeds = reference()
    target = _surface_points(filled, affine)
    tries = [side] if side else ["right", "left"]
    best = None
    for sd in tries:
        m = np.array([1.0, 1.0, 1.0]) if sd == "right" else np.array([-1.0, 1.0, 1.0])
        res = fit(ref * m, target)
        if best is None or res[0] < best[0][0]:
            best = (res, sd, m)
    (med, rot, s, t), sd, m = best
    a = np.asarray(affine, float)
    inv = np.linalg.inv(a)
    depth = ndimage.distance_transform_edt(filled, sampling=spacing)
    r = np.ceil(SNAP_MM / np.asarray(spacing, float)).astype(int)
    out = []
    for name, p in seeds.items():
        q = s * rot @ (p * m) + t
        c = np.rint(q @ inv[:3, :3].T + inv[:3, 3]).astype(int)
        lo = np.clip(c - r, 0, np.array(filled.shape) - 1)
        hi = np.clip(c + r + 1, 1, np.array(filled.shape))
        sub = depth[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        if sub.size == 0 or sub.max() <= 0:
            continue
        b = np.array(np.unravel_index(int(sub.argmax()), sub.shape)) + lo
        x = b @ a[:3, :3].T + a[:3, 3]
        out.append(Seed(name, tuple(float(v) for v in x), radius_mm))
    return out, med, sd

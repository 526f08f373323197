"""Multi-view triangulation: epipolar correspondences, linear DLT, a joint nonlinear
refinement of reprojection error (scipy.optimize.least_squares with a sparse Jacobian), and
the thesis's three-stage outlier filter."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Tracks:
    """Correspondences: ``index[p, v]`` is the marker of point ``p`` in view ``v`` (-1 none).

    Attributes
    ----------
    index : (n_points, n_views) int
    points : (n_points, 3) float, mm (after refinement)
    rms_px : (n_points,) float, reprojection RMS over the point's views
    """

    index: np.ndarray
    points: np.ndarray
    rms_px: np.ndarray

    @property
    def views_per_point(self) -> np.ndarray:
        return (self.index >= 0).sum(axis=1)


def projection(cam: Camera) -> np.ndarray:
    """``(3, 4)`` projection matrix ``K [R | t]`` (no distortion)."""
    return cam.K @ np.column_stack([cam.R, cam.t])


def fundamental(a: Camera, b: Camera) -> np.ndarray:
    """``F`` with ``x_b^T F x_a = 0`` for pixels of the same point (homogeneous)."""
    R = b.R @ a.R.T
    t = b.t - R @ a.t
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return np.linalg.inv(b.K).T @ tx @ R @ np.linalg.inv(a.K)


def undistorted(cam: Camera, uv: np.ndarray) -> np.ndarray:
    """Pixels with the lens distortion removed (same K)."""
    if not np.any(cam.dist) or not len(uv):
        return np.asarray(uv, float)
    xy = cam.normalized(uv)
    return xy @ cam.K[:2, :2].T + cam.K[:2, 2]


def dlt(Ps: np.ndarray, uv: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Linear triangulation of many points at once.

    Ps : (n_views, 3, 4); uv : (n_points, n_views, 2) px; seen : (n_points, n_views) bool.
    Returns (n_points, 3) mm.
    """
    a = uv[..., 0:1] * Ps[None, :, 2, :] - Ps[None, :, 0, :]  # (n, v, 4)
    b = uv[..., 1:2] * Ps[None, :, 2, :] - Ps[None, :, 1, :]
    A = np.concatenate([a, b], axis=1) * np.concatenate([seen, seen], axis=1)[..., None]
    A = A / np.maximum(np.linalg.norm(A, axis=2, keepdims=True), 1e-12)
    _, _, vt = np.linalg.svd(A)
    X = vt[:, -1]
    return X[:, :3] / X[:, 3:4]


def match(
    cams: list[Camera],
    uv: list[np.ndarray],
    *,
    epipolar_px: float = 1.5,
    support_px: float = 1.5,
    min_support: int = 3,
) -> np.ndarray:
    """Tracks across views from the epipolar constraint.

    Every pair of markers in two views within ``epipolar_px`` of each other's epipolar line is
    a hypothesis; it is triangulated and projected into every view, where the nearest marker
    within ``support_px`` joins its track. Tracks are accepted greedily, most views first, and
    a marker belongs to one track only; a track needs ``min_support`` views (a pair alone
    cannot tell a true match from another marker on the same epipolar line).

    Returns
    -------
    index : (n_points, n_views) int (-1 where unseen)
    """
    from scipy.spatial import cKDTree

    nv = len(cams)
    trees = [cKDTree(u) if len(u) else None for u in uv]
    Ps = np.stack([projection(c) for c in cams])
    hyps = []
    for i in range(nv):
        for j in range(i + 1, nv):
            if not len(uv[i]) or not len(uv[j]):
                continue
            F = fundamental(cams[i], cams[j])
            hi = np.column_stack([uv[i], np.ones(len(uv[i]))])
            hj = np.column_stack([uv[j], np.ones(len(uv[j]))])
            lines = hi @ F.T  # epipolar lines in view j, (n_i, 3)
            d = np.abs(lines @ hj.T) / np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
            ai, bj = np.nonzero(d < epipolar_px)
            if not ai.size:
                continue
            obs = np.zeros((ai.size, nv, 2))
            seen = np.zeros((ai.size, nv), bool)
            obs[:, i], obs[:, j] = uv[i][ai], uv[j][bj]
            seen[:, i] = seen[:, j] = True
            hyps.append(dlt(Ps, obs, seen))
    if not hyps:
        return np.zeros((0, nv), np.int64)
    X = np.concatenate(hyps)
    index = np.full((len(X), nv), -1, np.int64)
    spread = np.zeros(len(X))  # summed support distances, px: ties go to the tighter track
    for v, (cam, tree) in enumerate(zip(cams, trees, strict=True)):
        if tree is None:
            continue
        p, z = cam.project(X)
        dist, k = tree.query(np.nan_to_num(p, nan=-1e9))
        ok = (z > 0) & (dist < support_px)
        index[ok, v] = k[ok]
        spread[ok] += dist[ok]
    score = (index >= 0).sum(axis=1)
    order = np.lexsort((spread / np.maximum(score, 1), -score))
    used = [np.zeros(len(u), bool) for u in uv]
    keep = []
    for p in order:
        if score[p] < min_support:
            break
        row = index[p]
        vs = np.nonzero(row >= 0)[0]
        if any(used[v][row[v]] for v in vs):
            continue
        for v in vs:
            used[v][row[v]] = True
        keep.append(p)
    return index[keep]


def refine(cams: list[Camera], uv: list[np.ndarray], index: np.ndarray) -> Tracks:
    """DLT then one joint Levenberg-Marquardt-type refinement (``least_squares`` 'trf' with a
    block-sparse Jacobian) of every point's reprojection error."""
    from scipy.optimize import least_squares
    from scipy.sparse import coo_matrix

    n, nv = index.shape
    if n == 0:
        return Tracks(index, np.zeros((0, 3)), np.zeros(0))
    Ps = np.stack([projection(c) for c in cams])
    seen = index >= 0
    obs = np.zeros((n, nv, 2))
    for v in range(nv):
        obs[seen[:, v], v] = uv[v][index[seen[:, v], v]]
    X0 = dlt(Ps, obs, seen)
    pi, vi = np.nonzero(seen)
    target = obs[pi, vi]

    def resid(x):
        Xh = np.column_stack([x.reshape(-1, 3)[pi], np.ones(pi.size)])
        q = np.einsum("kij,kj->ki", Ps[vi], Xh)
        return (q[:, :2] / q[:, 2:3] - target).ravel()

    m = pi.size
    rr = np.repeat(2 * np.arange(m), 6) + np.tile([0, 0, 0, 1, 1, 1], m)
    cc = np.repeat(3 * pi, 6) + np.tile([0, 1, 2, 0, 1, 2], m)
    sp = coo_matrix((np.ones(6 * m, np.int8), (rr, cc)), shape=(2 * m, 3 * n))
    sol = least_squares(resid, X0.ravel(), jac_sparsity=sp, method="trf", x_scale="jac")
    X = sol.x.reshape(-1, 3)
    r2 = (resid(sol.x).reshape(-1, 2) ** 2).sum(axis=1)
    rms = np.sqrt(np.bincount(pi, r2, n) / np.bincount(pi, minlength=n))
    return Tracks(index, X, rms)


def outlier_filter(
    t: Tracks,
    *,
    max_rms_px: float = 1.0,
    min_views: int = 2,
    neighbours: int = 6,
    std_ratio: float = 3.0,
) -> tuple[np.ndarray, dict]:
    """The three-stage filter: reprojection RMS, multi-view consistency (seen in
    ``>= min_views`` views), statistical neighbour distance (mean distance to the
    ``neighbours`` nearest points above the mean + ``std_ratio`` std). Returns the kept mask
    and the count removed by each stage."""
    from scipy.spatial import cKDTree

    keep = t.rms_px <= max_rms_px
    rej = {"reprojection": int((~keep).sum())}
    multi = t.views_per_point >= min_views
    rej["views"] = int((keep & ~multi).sum())
    keep &= multi
    rej["neighbour_distance"] = 0
    idx = np.nonzero(keep)[0]
    if idx.size > neighbours + 1:
        d, _ = cKDTree(t.points[idx]).query(t.points[idx], neighbours + 1)
        md = d[:, 1:].mean(axis=1)
        far = md > md.mean() + std_ratio * md.std()
        rej["neighbour_distance"] = int(far.sum())
        keep[idx[far]] = False
    return keep, rej


def check_tracks(index: np.ndarray, names: list[str], min_support: int) -> None:
    """Refuse a capture where no marker is seen (and matched) in enough views."""
    if not len(index) or (index >= 0).sum(axis=1).max() < max(min_support, 2):
        raise InputError(
            f"stereo: no marker is seen in {max(min_support, 2)} or more views (markers must "
            f"be matched across views of: {', '.join(names)}; [match] min_support)"
        )

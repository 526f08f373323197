"""The measured surface displacement: a smooth non-rigid registration of the unloaded scan onto
the loaded scan (non-rigid ICP with a regularised Gaussian radial-basis field).

The field is an affine part plus Gaussian radial basis functions of width ``beta`` (mm) on
control points spread over the unloaded scan::

    u(x) = A (x - o) / L + b + sum_k exp(-|x - c_k|^2 / (2 beta^2)) w_k

Each iteration pairs every (sub-sampled) unloaded point ``y`` moved by the current field with
the plane of its nearest loaded points (k-d tree; the centroid ``p`` and least principal axis
``n`` of its :data:`NORMAL_NEIGHBOURS` neighbours, which also averages the scanner noise),
keeps the closest pairs (trimmed: what one scan sees and the other does not — the sole under
load, the edges of partial scans — does not pull) and solves one linear least-squares problem
for all the parameters: point-to-plane residuals ``n . (y + u(y) - p)`` plus a small
point-to-point share, and the field's RKHS norm
``lambda sum_c w_c^T G w_c`` (``G`` the kernel between control points) as the regulariser; the
affine part is not penalised. The regularisation is relaxed over the iterations (coarse to
fine). The field is then evaluated anywhere, here at the model's skin vertices seen by both
scans.

Why not coherent point drift (``pycpd``, used before): CPD fits the moved points as a Gaussian
mixture to the *density* of the target points, so two scans of one surface sampled differently
(other views, partial coverage, random sub-samples) pull the field towards the sampling
pattern; and ``pycpd`` works in the caller's units, where its default regularisation
``alpha = 2`` in mm is ``2 x (40 mm)^2 = 3200`` in the normalised units of the CPD paper. On a
known 3 mm field on an ellipsoid it gave 3.6 mm RMS error unnormalised and 6.8-8.1 mm normalised
(450 random points each side); the point-to-plane field here compares surfaces, not sampling
(0.18 mm RMS error on a 2.3 mm field on the scanned small foot, tests/test_validate.py).

Without surface texture only the motion normal to the surface is observed locally; a surface
sliding along itself (the leg column moving down its own axis) looks unchanged, and the
regulariser picks the smoothest field, so sliding is underestimated where the shape does not
pin it (docs/validate.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Kernel width (mm): the foot's surface deforms smoothly over a few centimetres.
BETA_MM = 30.0
#: Control point spacing as a fraction of beta (farthest-point sampling of the unloaded scan).
CONTROL_SPACING = 0.6
#: Unloaded scan points used (random sub-sample; the loaded scan is used whole for pairing).
SOURCE_POINTS = 2500
#: Loaded scan points used for the k-d tree and the normals (random sub-sample).
TARGET_POINTS = 150000
#: Neighbours of a moved point in the loaded scan whose plane it is pulled onto.
NORMAL_NEIGHBOURS = 12
#: Regularisation weight (per pair and control point, dimensionless) at the end, and the
#: factors it starts from (coarse to fine): ``lambda = LAMBDA x f x pairs / controls``.
LAMBDA = 1e-2
SCHEDULE = (1e3, 1e2, 1e1, 1.0)
#: ICP iterations per schedule step.
ITERATIONS = 5
#: Share of the point-to-point residual beside the point-to-plane one.
POINT_WEIGHT = 0.02
#: Trimming: pairs farther than ``max(TRIM_FACTOR x median, TRIM_MIN_MM)`` are dropped, and at
#: most the closest ``TRIM_KEEP`` share is kept.
TRIM_FACTOR, TRIM_MIN_MM, TRIM_KEEP = 3.0, 0.5, 0.9


@dataclass(frozen=True)
class DisplacementField:
    """A smooth displacement field (mm): affine part plus Gaussian radial basis functions.

    Attributes
    ----------
    centres : (k, 3) float
        Control points, mm.
    W : (k, 3) float
        Weights of the radial basis functions, mm.
    A : (3, 3) float
        Affine part on ``(x - origin) / length``, mm.
    b : (3,) float
        Translation, mm.
    origin : (3,) float
        Centre of the unloaded points, mm.
    length : float
        RMS radius of the unloaded points, mm.
    beta : float
        Kernel width, mm.
    rms : float
        Final RMS point-to-plane residual of the kept pairs, mm.
    pairs : int
        Pairs kept in the last iteration.
    iterations : int
        ICP iterations done.
    """

    centres: np.ndarray
    W: np.ndarray
    A: np.ndarray
    b: np.ndarray
    origin: np.ndarray
    length: float
    beta: float
    rms: float
    pairs: int
    iterations: int

    def basis(self, points: np.ndarray) -> np.ndarray:
        """The basis (n, k + 4) at points (n, 3): kernels, scaled coordinates, 1."""
        return _basis(np.asarray(points, float), self.centres, self.beta, self.origin, self.length)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Displacement (n, 3) mm at points (n, 3) mm."""
        out = np.zeros((len(points), 3))
        theta = np.vstack([self.W, self.A, self.b[None]])
        for s in range(0, len(points), 4000):
            out[s : s + 4000] = self.basis(points[s : s + 4000]) @ theta
        return out


def _basis(p, centres, beta, origin, length):
    d2 = ((p[:, None, :] - centres[None]) ** 2).sum(-1)
    return np.hstack([np.exp(-d2 / (2 * beta**2)), (p - origin) / length, np.ones((len(p), 1))])


def _sub(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    if len(points) <= n:
        return points
    idx = np.random.default_rng(seed).choice(len(points), n, replace=False)
    return points[np.sort(idx)]


def farthest_points(points: np.ndarray, spacing: float) -> np.ndarray:
    """Farthest-point sampling: points (k, 3) no closer than ``spacing`` mm, covering all
    of ``points`` (n, 3) within ``spacing``; deterministic (starts at the first point)."""
    chosen = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    while True:
        j = int(np.argmax(d))
        if d[j] < spacing:
            break
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(points - points[j], axis=1))
    return points[chosen]


def nonrigid_field(
    unloaded: np.ndarray,
    loaded: np.ndarray,
    *,
    beta: float = BETA_MM,
    lam: float = LAMBDA,
    seed: int = 0,
) -> DisplacementField:
    """Smooth field (mm) moving the unloaded scan points onto the loaded scan's surface.

    Parameters
    ----------
    unloaded : (n, 3) float
        Unloaded scan points, mm (in the frame the field is wanted in).
    loaded : (m, 3) float
        Loaded scan points, mm, same frame.
    beta : float
        Kernel width, mm.
    lam : float
        Final regularisation weight (see :data:`LAMBDA`).
    seed : int
        Seed of the random sub-samples.

    Returns
    -------
    DisplacementField
    """
    from scipy.spatial import cKDTree

    Y = _sub(np.asarray(unloaded, float), SOURCE_POINTS, seed + 1)
    X = _sub(np.asarray(loaded, float), TARGET_POINTS, seed + 2)
    if len(Y) < 50 or len(X) < 50:
        raise InputError(
            f"non-rigid registration needs at least 50 points per scan, got {len(Y)} unloaded "
            f"and {len(X)} loaded"
        )
    tree = cKDTree(X)
    origin = Y.mean(axis=0)
    length = float(np.sqrt(((Y - origin) ** 2).sum(1).mean()))
    centres = farthest_points(Y, CONTROL_SPACING * beta)
    k = len(centres)
    Psi = _basis(Y, centres, beta, origin, length)  # (n, k + 4)
    G = np.exp(-((centres[:, None] - centres[None]) ** 2).sum(-1) / (2 * beta**2))
    R = np.zeros((k + 4, k + 4))
    R[:k, :k] = G
    nb = k + 4
    theta = np.zeros((nb, 3))
    rms, kept, it = float("nan"), 0, 0
    for factor in SCHEDULE:
        for _ in range(ITERATIONS):
            it += 1
            moved = Y + Psi @ theta
            d, nbr = tree.query(moved, k=NORMAL_NEIGHBOURS)
            d = d[:, 0]
            lim = max(TRIM_FACTOR * float(np.median(d)), TRIM_MIN_MM)
            keep = d <= min(lim, float(np.quantile(d, TRIM_KEEP)))
            # the loaded surface near each moved point: the plane of its nearest neighbours
            q = X[nbr[keep]]
            foot = q.mean(axis=1)
            q = q - foot[:, None]
            n = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))[1][:, :, 0]
            P, r = Psi[keep], foot - Y[keep]
            kept = int(keep.sum())
            M = np.zeros((3 * nb, 3 * nb))
            rhs = np.zeros(3 * nb)
            rn = np.einsum("ij,ij->i", n, r)
            for a in range(3):
                rhs[a * nb : (a + 1) * nb] = P.T @ (n[:, a] * rn + POINT_WEIGHT * r[:, a])
                for b in range(a, 3):
                    blk = (P * (n[:, a] * n[:, b])[:, None]).T @ P
                    if a == b:
                        blk += POINT_WEIGHT * (P.T @ P) + lam * factor * kept / k * R
                    M[a * nb : (a + 1) * nb, b * nb : (b + 1) * nb] = blk
                    M[b * nb : (b + 1) * nb, a * nb : (a + 1) * nb] = blk.T
            M[np.diag_indices_from(M)] += 1e-9 * np.trace(M) / len(M)
            theta = np.linalg.solve(M, rhs).reshape(3, nb).T
            res = np.einsum("ij,ij->i", n, Y[keep] + P @ theta - foot)
            rms = float(np.sqrt(np.mean(res**2)))
    log.info(
        "non-rigid field: %d control points, %d of %d pairs, residual %.3f mm RMS",
        k,
        kept,
        len(Y),
        rms,
    )
    return DisplacementField(
        centres, theta[:k], theta[k : k + 3], theta[k + 3], origin, length, beta, rms, kept, it
    )

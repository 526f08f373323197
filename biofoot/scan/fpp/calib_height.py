"""Du & Wang (2007) rational phase-to-height calibration from reference planes.

``z = N / D`` with ``N = 1 + sum_{k=1..11} C_k a_k`` and ``D = sum_{k=0..11} D_k a_k`` over the
12 terms ``a = (1, p, i, p i, j, p j, i^2, p i^2, j^2, p j^2, i j, p i j)`` of the absolute
phase ``p`` and the pixel ``(i, j) = (u, v)``: 23 coefficients. For an ideal pinhole camera
and projector the terms up to first order in ``i, j`` are exact; the quadratic ones absorb
lens distortion. Inputs are normalised to about [-1, 1]; the fit starts from the linear
least-squares solution of ``z D - N = 0`` and is refined by Levenberg–Marquardt
(``scipy.optimize.least_squares(method="lm")``) on the height residual ``z - N/D``.
x, y come from the camera calibration: the camera ray of the pixel meets the plane at height z.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera

log = logging.getLogger(__name__)

N_TERMS = 12
LM_MAX_NFEV = 200  # LM converges in a few iterations from the linear start
MAX_FIT_POINTS = 40000  # per-fit sample: 23 unknowns are far over-determined by this


@dataclass(frozen=True)
class DuWang:
    """Fitted phase-to-height model.

    Attributes
    ----------
    c : (11,) float, numerator coefficients C1..C11 (C0 = 1)
    d : (12,) float, denominator coefficients D0..D11
    norm : (6,) float, ``(p0, ps, i0, is, j0, js)``: ``p_n = (p - p0) / ps`` etc.
    rms : float, height residual of the fit, mm
    """

    c: np.ndarray
    d: np.ndarray
    norm: np.ndarray
    rms: float = float("nan")

    def coefficients(self) -> np.ndarray:
        """All 23 coefficients ``(C1..C11, D0..D11)``."""
        return np.concatenate([self.c, self.d])

    def height(self, phase: np.ndarray, u: np.ndarray | None = None, v=None) -> np.ndarray:
        """Height in mm from absolute phase ``(rows, cols)`` (pixel grid implied) or
        ``(n,)`` with pixel coordinates ``u, v (n,)``."""
        phase = np.asarray(phase, np.float32)
        if u is None:
            rows, cols = phase.shape
            u = np.arange(cols, dtype=np.float32)[None, :]
            v = np.arange(rows, dtype=np.float32)[:, None]
        p, i, j = _normalise(phase, u, v, self.norm)
        num = _poly(np.concatenate([[1.0], self.c]), p, i, j)
        den = _poly(self.d, p, i, j)
        return num / den


def _normalise(p, u, v, norm):
    p0, ps, i0, is_, j0, js = (np.float32(x) for x in norm)
    return (
        (p - p0) / ps,
        (np.asarray(u, np.float32) - i0) / is_,
        (np.asarray(v, np.float32) - j0) / js,
    )


def _poly(k, p, i, j):
    """sum k_m a_m with a = (1, p, i, p i, j, p j, i^2, p i^2, j^2, p j^2, i j, p i j)."""
    k = np.asarray(k, np.float32)
    ii, jj, ij = i * i, j * j, i * j
    base = k[0] + k[2] * i + k[4] * j + k[6] * ii + k[8] * jj + k[10] * ij
    slope = k[1] + k[3] * i + k[5] * j + k[7] * ii + k[9] * jj + k[11] * ij
    return base + slope * p


def _terms(p, i, j) -> np.ndarray:
    return np.column_stack(
        [
            np.ones_like(p),
            p,
            i,
            p * i,
            j,
            p * j,
            i * i,
            p * i * i,
            j * j,
            p * j * j,
            i * j,
            p * i * j,
        ]
    ).astype(float)


def fit_du_wang(
    phases: list[np.ndarray],
    heights: list[float],
    masks: list[np.ndarray] | None = None,
    *,
    seed: int = 0,
) -> DuWang:
    """Fit the 23-coefficient model to reference-plane captures.

    Parameters
    ----------
    phases : list of (rows, cols) float
        Absolute phase of each reference plane (same camera pixel grid).
    heights : list of float
        Plane heights in mm (at least 3 distinct; one is usually 0).
    masks : list of (rows, cols) bool, optional
        Valid pixels of each capture.

    Returns
    -------
    DuWang
    """
    if len(phases) != len(heights):
        raise InputError(f"Du-Wang: {len(phases)} phase maps but {len(heights)} heights")
    if len(set(heights)) < 3:
        raise InputError(f"Du-Wang needs >= 3 distinct plane heights, got {list(heights)}")
    shape = np.shape(phases[0])
    rng = np.random.default_rng(seed)
    P, U, V, Z = [], [], [], []
    per_plane = max(MAX_FIT_POINTS // len(phases), 500)
    for k, (ph, h) in enumerate(zip(phases, heights, strict=True)):
        ph = np.asarray(ph)
        if ph.shape != shape:
            raise InputError(f"Du-Wang: phase map {k} has shape {ph.shape}, expected {shape}")
        m = np.isfinite(ph) if masks is None else np.asarray(masks[k], bool) & np.isfinite(ph)
        vv, uu = np.nonzero(m)
        if vv.size < 50:
            raise InputError(f"Du-Wang: plane {k} (z = {h} mm) has only {vv.size} valid pixels")
        pick = rng.choice(vv.size, min(per_plane, vv.size), replace=False)
        P.append(ph[vv[pick], uu[pick]])
        U.append(uu[pick])
        V.append(vv[pick])
        Z.append(np.full(pick.size, float(h)))
    p, u, v, z = (np.concatenate(a).astype(float) for a in (P, U, V, Z))
    norm = np.array(
        [
            p.mean(),
            p.std() or 1.0,
            (shape[1] - 1) / 2,
            shape[1] / 2,
            (shape[0] - 1) / 2,
            shape[0] / 2,
        ]
    )
    pn = (p - norm[0]) / norm[1]
    i = (u - norm[2]) / norm[3]
    j = (v - norm[4]) / norm[5]
    A = _terms(pn, i, j)
    # linear start: z*D - (1 + C.a[1:]) = 0  ->  [-a[1:], z*a] . [C; D] = 1
    M = np.hstack([-A[:, 1:], z[:, None] * A])
    x0, *_ = np.linalg.lstsq(M, np.ones_like(z), rcond=None)

    def resid(x):
        num = 1.0 + A[:, 1:] @ x[:11]
        den = A @ x[11:]
        return num / den - z

    def jac(x):
        num = 1.0 + A[:, 1:] @ x[:11]
        den = A @ x[11:]
        return np.hstack([A[:, 1:] / den[:, None], -(num / den**2)[:, None] * A])

    from scipy.optimize import least_squares

    sol = least_squares(resid, x0, jac=jac, method="lm", x_scale="jac", max_nfev=LM_MAX_NFEV)
    r = resid(sol.x)
    rms = float(np.sqrt(np.mean(r**2)))
    log.info("Du-Wang fit: %d points, %d planes, height RMS %.4f mm", z.size, len(phases), rms)
    return DuWang(c=sol.x[:11], d=sol.x[11:], norm=norm, rms=rms)


def xy_from_height(cam: Camera, z: np.ndarray) -> np.ndarray:
    """World points ``(rows, cols, 3)`` where each camera pixel's ray meets height ``z``.

    ``z`` is ``(rows, cols)`` mm in the reference-plane frame (the frame of ``cam.R, cam.t``,
    z along the plane normal).
    """
    z = np.asarray(z, float)
    o, d = cam.rays()
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (z.ravel() - o[2]) / d[:, 2]
    return (o + s[:, None] * d).reshape(*z.shape, 3)


#: FileStorage key names of a Du-Wang calibration (role -> key).
DU_WANG_KEYS = {
    "C": "du_wang_C",  # C1..C11
    "D": "du_wang_D",  # D0..D11
    "norm": "du_wang_norm",  # (p0, ps, i0, is, j0, js)
    "K": "cam_K",
    "dist": "cam_dist",
    "R": "cam_R",  # reference-plane frame -> camera
    "T": "cam_T",
}


def write_du_wang(path, model: DuWang, cam: Camera):
    """Write the model and the camera (pose in the reference-plane frame) as FileStorage."""
    from biofoot.scan.calibio import write_matrices

    k = DU_WANG_KEYS
    return write_matrices(
        path,
        {
            k["C"]: model.c,
            k["D"]: model.d,
            k["norm"]: model.norm,
            "du_wang_rms": model.rms,
            k["K"]: cam.K,
            k["dist"]: cam.dist,
            k["R"]: cam.R,
            k["T"]: cam.t,
        },
    )


def read_du_wang(path, keys: dict[str, str] | None = None, *, size) -> tuple[DuWang, Camera]:
    """Read :func:`write_du_wang` output (key names overridable). ``size = (width, height)``."""
    from biofoot.scan.calibio import check_shape, read_matrices

    keys = {**DU_WANG_KEYS, **(keys or {})}
    m = read_matrices(path, keys)
    w = str(path)
    model = DuWang(
        c=check_shape(m, "C", ((11,),), w),
        d=check_shape(m, "D", ((12,),), w),
        norm=check_shape(m, "norm", ((6,),), w),
    )
    cam = Camera(
        check_shape(m, "K", ((3, 3),), w),
        tuple(size),
        R=check_shape(m, "R", ((3, 3),), w),
        t=check_shape(m, "T", ((3,),), w),
        dist=m["dist"].ravel(),
    )
    return model, cam


class HeightMap:
    """A Du-Wang model evaluated fast on one pixel grid: per-pixel ``N = a + b p``,
    ``D = c + d p`` pre-computed, so each height map is two multiply-adds and a division;
    ray origins/directions pre-computed for x, y."""

    def __init__(self, model: DuWang, cam: Camera):
        w, h = cam.size
        u = np.arange(w, dtype=np.float32)[None, :]
        v = np.arange(h, dtype=np.float32)[:, None]
        p0, ps = np.float32(model.norm[0]), np.float32(model.norm[1])
        _, i, j = _normalise(np.float32(0), u, v, model.norm)
        i = np.broadcast_to(i, (h, w))
        j = np.broadcast_to(j, (h, w))
        cn = np.concatenate([[1.0], model.c])
        # N(p) = base_n + slope_n * (p - p0) / ps  ->  a + b * p
        self.bn = (_poly(cn, np.float32(1), i, j) - _poly(cn, np.float32(0), i, j)) / ps
        self.an = _poly(cn, np.float32(0), i, j) - self.bn * p0
        self.bd = (_poly(model.d, np.float32(1), i, j) - _poly(model.d, np.float32(0), i, j)) / ps
        self.ad = _poly(model.d, np.float32(0), i, j) - self.bd * p0
        o, d = cam.rays()
        self.origin = o.astype(np.float32)
        self.dx = (d[:, 0] / d[:, 2]).reshape(h, w).astype(np.float32)
        self.dy = (d[:, 1] / d[:, 2]).reshape(h, w).astype(np.float32)

    def height(self, phase: np.ndarray) -> np.ndarray:
        """Height map ``(rows, cols)`` mm from absolute phase."""
        num = self.bn * phase
        num += self.an
        den = self.bd * phase
        den += self.ad
        num /= den
        return num

    def points(self, z: np.ndarray) -> np.ndarray:
        """``(rows, cols, 3)`` float32 world points at heights ``z``."""
        s = z - self.origin[2]
        out = np.zeros((*z.shape, 3), np.float32)
        np.multiply(self.dx, s, out=out[..., 0])
        out[..., 0] += self.origin[0]
        np.multiply(self.dy, s, out=out[..., 1])
        out[..., 1] += self.origin[1]
        out[..., 2] = z
        return out

"""Closed periodic cubic B-spline curves on a common parametrisation.

Every section loop gets the same number ``n`` of control points on the same uniform periodic
knot vector ``0, 1, ..., n`` (curve parameter ``u`` in knot units, period ``n``), starts at the
same place (the ray from its centroid along ``e1``, then shifted to minimise the twist against
its neighbour) and runs counter-clockwise about the axis, so control point ``j`` of neighbouring
sections are corresponding points and a surface can interpolate them across sections.

Convention (the same as OpenCASCADE's periodic ``Geom_BSplineCurve`` with knots ``0..n``, unit
multiplicities): on the span ``[i, i + 1]``, with ``t = u - i``,
``C(u) = b0(t) P[i] + b1(t) P[i+1] + b2(t) P[i+2] + b3(t) P[i+3]`` (indices mod ``n``).
"""

from __future__ import annotations

import numpy as np

#: Samples per control point in the least-squares fits.
SAMPLES_PER_CONTROL = 4
#: Largest start-point correction against the neighbour, as a fraction of the loop.
MAX_SHIFT_FRACTION = 0.25


def basis_weights(t: np.ndarray) -> np.ndarray:
    """Uniform cubic B-spline weights (..., 4) at local span parameters ``t`` (...,) in [0, 1]."""
    t = np.asarray(t, float)
    t2, t3 = t * t, t * t * t
    return np.stack(
        [(1 - t) ** 3 / 6, (3 * t3 - 6 * t2 + 4) / 6, (-3 * t3 + 3 * t2 + 3 * t + 1) / 6, t3 / 6],
        axis=-1,
    )


def basis_derivative_weights(t: np.ndarray) -> np.ndarray:
    """Derivative of :func:`basis_weights` with respect to ``u`` (..., 4)."""
    t = np.asarray(t, float)
    t2 = t * t
    return np.stack(
        [-((1 - t) ** 2) / 2, (3 * t2 - 4 * t) / 2, (-3 * t2 + 2 * t + 1) / 2, t2 / 2], axis=-1
    )


def periodic_matrix(u: np.ndarray, n: int, derivative: bool = False):
    """Sparse collocation matrix (m, n) of the periodic basis at parameters ``u`` (m,)."""
    from scipy.sparse import csr_matrix

    u = np.mod(np.asarray(u, float), n)
    i = np.minimum(np.floor(u).astype(np.int64), n - 1)
    w = (basis_derivative_weights if derivative else basis_weights)(u - i)
    cols = (i[:, None] + np.arange(4)) % n
    rows = np.repeat(np.arange(len(u)), 4)
    return csr_matrix((w.ravel(), (rows, cols.ravel())), shape=(len(u), n))


def evaluate(ctrl: np.ndarray, u: np.ndarray, derivative: bool = False) -> np.ndarray:
    """Points (..., m, 3) of periodic curves with control points ``ctrl`` (..., n, 3) at ``u``.

    With ``derivative=True`` the first derivatives with respect to ``u`` instead.
    """
    ctrl = np.asarray(ctrl, float)
    n = ctrl.shape[-2]
    u = np.mod(np.asarray(u, float), n)
    i = np.minimum(np.floor(u).astype(np.int64), n - 1)
    w = (basis_derivative_weights if derivative else basis_weights)(u - i)  # (m, 4)
    idx = (i[:, None] + np.arange(4)) % n  # (m, 4)
    return np.einsum("mk,...mkd->...md", w, ctrl[..., idx, :])


def resample(points: np.ndarray, m: int, start: float = 0.0) -> np.ndarray:
    """``m`` points (m, 3) evenly spaced by arc length along a closed polygon (p, 3).

    ``start`` is the arc-length fraction (0..1) of the first sample.
    """
    return at_fractions(points, start + np.arange(m) / m)


def at_fractions(points: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points (m, 3) of a closed polygon (p, 3) at arc-length fractions (m,) (taken mod 1)."""
    p = np.asarray(points, float)
    closed = np.vstack([p, p[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    q = np.mod(np.asarray(fractions, float), 1.0) * total
    k = np.clip(np.searchsorted(s, q, side="right") - 1, 0, len(seg) - 1)
    w = (q - s[k]) / np.where(seg[k] > 0, seg[k], 1.0)
    return closed[k] + w[:, None] * (closed[k + 1] - closed[k])


def perimeter(points: np.ndarray) -> float:
    """Length (mm) of a closed polygon (p, 3)."""
    p = np.asarray(points, float)
    return float(np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1).sum())


def ray_start(points: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> float:
    """Arc-length fraction where the ray from the loop's centroid along ``e1`` leaves the loop.

    The outermost crossing of the ray is used (the loop is counter-clockwise about
    ``e1 x e2``).
    """
    p = np.asarray(points, float)
    c = p.mean(axis=0)
    x, y = (p - c) @ e1, (p - c) @ e2
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = (y < 0) & (y1 >= 0)
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if not cross.any():
        return 0.0
    k = np.flatnonzero(cross)
    w = -y[k] / (y1[k] - y[k])
    xc = x[k] + w * (x1[k] - x[k])
    best = int(np.argmax(xc))
    return float((s[k[best]] + w[best] * seg[k[best]]) / s[-1])


def follow(prev: np.ndarray, loop: np.ndarray, start: float, blend: float) -> np.ndarray:
    """Samples (m, 3) of ``loop`` corresponding to the samples ``prev`` (m, 3) of its neighbour.

    Sample ``i`` goes to the point of ``loop`` nearest to ``prev[i]`` (so correspondences run
    across the surface, not along it, where a section grows on one side only), blended with
    even arc-length spacing (weight ``blend``) so that parts of ``loop`` without a neighbour
    (a new ridge) keep samples; the arc-length steps are kept >= ``blend / (2 m)`` and sum to
    one loop.

    Parameters
    ----------
    prev : (m, 3) float
        The neighbour's samples.
    loop : (p, 3) float
        This section's counter-clockwise polygon.
    start : float
        Arc-length fraction of ``loop`` where the even spacing starts (after the twist shift).
    blend : float
        0..1, weight of the even arc-length spacing.
    """
    from scipy.spatial import cKDTree

    m = len(prev)
    fine = SAMPLES_PER_CONTROL * m
    dense = resample(loop, fine, start)
    _, j = cKDTree(dense).query(prev)
    even = np.arange(m) / m
    delta = np.mod(j / fine - even + 0.5, 1.0) - 0.5  # nearest-point offset, unwrapped
    kernel = np.ones(2 * SAMPLES_PER_CONTROL + 1) / (2 * SAMPLES_PER_CONTROL + 1)
    delta = np.convolve(
        np.concatenate([delta[-len(kernel) :], delta, delta[: len(kernel)]]), kernel, "same"
    )[len(kernel) : -len(kernel)]
    frac = even + (1.0 - blend) * delta
    step = np.diff(np.concatenate([frac, frac[:1] + 1.0]))
    step = np.maximum(step, blend / (2 * m))
    step /= step.sum()
    frac = frac[0] + np.concatenate([[0.0], np.cumsum(step[:-1])])
    return at_fractions(dense, frac)


def best_shift(a: np.ndarray, b: np.ndarray, max_shift: int) -> int:
    """Cyclic shift ``s`` minimising ``sum |b[i + s] - cb - (a[i] - ca)|^2`` (FFT correlation).

    Parameters
    ----------
    a, b : (m, 3) float
        Evenly resampled loops (same ``m``); ``ca``, ``cb`` are their centroids.
    max_shift : int
        Only shifts within ``[-max_shift, max_shift]`` are considered.
    """
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    corr = np.zeros(len(a))
    for d in range(a.shape[1]):
        corr += np.fft.ifft(np.fft.fft(b[:, d]) * np.conj(np.fft.fft(a[:, d]))).real
    shifts = np.arange(len(a))
    shifts = np.where(shifts > len(a) // 2, shifts - len(a), shifts)
    corr[np.abs(shifts) > max_shift] = -np.inf
    return int(shifts[int(np.argmax(corr))])


def fit_periodic(samples: np.ndarray, n: int, smoothing: float = 0.0) -> np.ndarray:
    """Least-squares periodic control points (..., n, 3) for evenly spaced samples (..., m, 3).

    Sample ``i`` gets parameter ``u = n i / m``; ``m`` must be a multiple of ``n`` so the normal
    matrix is circulant and is solved by FFT. ``smoothing`` weights a second-difference penalty
    on the control points (0: plain least squares).
    """
    samples = np.asarray(samples, float)
    m = samples.shape[-2]
    if m % n:
        raise ValueError(f"samples ({m}) must be a multiple of the control points ({n})")
    a = periodic_matrix(np.arange(m) * n / m, n)
    ata = (a.T @ a).toarray()[:, 0]  # first column of the circulant normal matrix
    if smoothing:
        d2 = np.zeros(n)
        d2[[0, 1, -1]] = [6.0, -4.0, -4.0]
        d2[[2, -2]] = 1.0
        ata = ata + smoothing * d2
    flat = np.moveaxis(samples, -2, 0).reshape(m, -1)
    rhs = a.T @ flat  # (n, k)
    sol = np.fft.ifft(np.fft.fft(rhs, axis=0) / np.fft.fft(ata)[:, None], axis=0).real
    return np.moveaxis(sol.reshape((n, *samples.shape[:-2], 3)), 0, -2)

"""The measured surface displacement: coherent point drift (CPD, Myronenko & Song 2010,
IEEE TPAMI 32:2262) of the unloaded scan onto the loaded scan, through ``pycpd``.

CPD moves the source points ``Y`` by a smooth field ``v(x) = sum_m G(x, y_m) W_m`` with a
Gaussian kernel ``G`` of width ``beta`` (mm) and regularisation ``alpha``; the field is
evaluated anywhere from ``W``, here at the model's skin vertices covered by the scan.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

#: Kernel width (mm): the foot's surface deforms smoothly over a few centimetres.
BETA_MM = 20.0
#: CPD regularisation weight (dimensionless; Myronenko & Song use 2).
ALPHA = 2.0
#: Uniform outlier share of the mixture (points of one scan with no partner in the other).
OUTLIER_W = 0.1
#: Source / target points used (CPD is O(M N) per iteration in memory and time).
CPD_SOURCE, CPD_TARGET = 1200, 2400
#: EM iterations and sigma^2 tolerance (mm^2).
CPD_ITERATIONS, CPD_TOL = 80, 1e-4


@dataclass(frozen=True)
class DisplacementField:
    """A smooth displacement field from CPD: ``Y`` (m, 3) source points, ``W`` (m, 3)
    weights, ``beta`` mm, the final ``sigma2`` (mm^2) and EM ``iterations``."""

    Y: np.ndarray
    W: np.ndarray
    beta: float
    sigma2: float
    iterations: int

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Displacement (n, 3) mm at points (n, 3)."""
        out = np.zeros((len(points), 3))
        for s in range(0, len(points), 2000):
            p = points[s : s + 2000]
            d2 = ((p[:, None, :] - self.Y[None]) ** 2).sum(-1)
            out[s : s + 2000] = np.exp(-d2 / (2 * self.beta**2)) @ self.W
        return out


def _sub(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    if len(points) <= n:
        return points
    idx = np.random.default_rng(seed).choice(len(points), n, replace=False)
    return points[np.sort(idx)]


def cpd_field(
    unloaded: np.ndarray,
    loaded: np.ndarray,
    *,
    beta: float = BETA_MM,
    alpha: float = ALPHA,
    w: float = OUTLIER_W,
) -> DisplacementField:
    """Non-rigid CPD of unloaded scan points (n, 3) onto loaded scan points (k, 3), mm."""
    from pycpd import DeformableRegistration

    Y = _sub(np.asarray(unloaded, float), CPD_SOURCE, 1)
    X = _sub(np.asarray(loaded, float), CPD_TARGET, 2)
    reg = DeformableRegistration(
        X=X,
        Y=Y,
        alpha=alpha,
        beta=beta,
        w=w,
        max_iterations=CPD_ITERATIONS,
        tolerance=CPD_TOL,
    )
    reg.register()
    log.info("CPD: %d iterations, sigma^2 %.3g mm^2", reg.iteration, reg.sigma2)
    return DisplacementField(Y, np.asarray(reg.W), beta, float(reg.sigma2), int(reg.iteration))

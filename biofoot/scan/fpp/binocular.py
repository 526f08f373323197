"""Two-camera stereo with a projector as texture: rectify, match absolute phase, triangulate.

The projector's absolute phase is a code shared by both cameras: after rectification
(epipolar lines = image rows) each left pixel is matched to the sub-pixel position in the
same right row where the right camera sees the same phase (linear interpolation between
the two right pixels that bracket it); ``Q`` turns (x, y, disparity) into 3-D.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.scan import calibio

MAX_PHASE_STEP = 2.0  # rad: larger jumps between neighbouring right pixels are edges


@dataclass(frozen=True)
class StereoCalibration:
    """Rectified stereo pair (OpenCV ``stereoRectify`` outputs, mm)."""

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R1: np.ndarray
    P1: np.ndarray
    R2: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    size: tuple[int, int]

    @property
    def baseline(self) -> float:
        """Baseline in mm (from ``P2[0, 3] = -f * B``)."""
        return float(abs(self.P2[0, 3] / self.P2[0, 0]))


def read_stereo(path, size: tuple[int, int], keys: dict[str, str] | None = None):
    """Read a stereo calibration (default keys: :data:`calibio.STEREO_KEYS`)."""
    keys = {**calibio.STEREO_KEYS, **(keys or {})}
    m = calibio.read_matrices(path, keys)
    g = {
        r: calibio.check_shape(m, r, s, str(path))
        for r, s in (
            ("K1", ((3, 3),)),
            ("K2", ((3, 3),)),
            ("R1", ((3, 3),)),
            ("R2", ((3, 3),)),
            ("P1", ((3, 4),)),
            ("P2", ((3, 4),)),
            ("Q", ((4, 4),)),
            ("D1", ((m["D1"].size,),)),
            ("D2", ((m["D2"].size,),)),
        )
    }
    return StereoCalibration(size=(int(size[0]), int(size[1])), **g)


def rectify(cal: StereoCalibration, left: np.ndarray, right: np.ndarray, masks=None):
    """Rectify phase maps (linear) and masks (nearest). Returns ``(pl, pr, ml, mr)``."""
    import cv2

    w, h = cal.size
    if left.shape != (h, w) or right.shape != (h, w):
        raise InputError(f"stereo: phase maps {left.shape}, {right.shape} != calibration {h, w}")
    out = []
    for K, D, R, P, ph, m in (
        (cal.K1, cal.D1, cal.R1, cal.P1, left, None if masks is None else masks[0]),
        (cal.K2, cal.D2, cal.R2, cal.P2, right, None if masks is None else masks[1]),
    ):
        mx, my = cv2.initUndistortRectifyMap(K, D, R, P, (w, h), cv2.CV_32FC1)
        valid = np.ones((h, w), np.uint8) if m is None else m.astype(np.uint8)
        # a pixel is valid only if all four bilinear neighbours are (erode by the map)
        vm = cv2.remap(valid * 255, mx, my, cv2.INTER_LINEAR, borderValue=0) == 255
        p = cv2.remap(np.where(valid > 0, ph, 0).astype(np.float32), mx, my, cv2.INTER_LINEAR)
        out.append((p, vm))
    (pl, ml), (pr, mr) = out
    return pl, pr, ml, mr


def match_rows(pl: np.ndarray, pr: np.ndarray, ml: np.ndarray, mr: np.ndarray) -> np.ndarray:
    """Sub-pixel disparity ``x_left - x_right`` (NaN where unmatched), ``(rows, cols)``."""
    rows, cols = pl.shape
    disp = np.full((rows, cols), np.nan, np.float32)
    xl_all = np.arange(cols, dtype=np.float32)
    for r in range(rows):
        a, b = pr[r, :-1], pr[r, 1:]
        step = b - a
        good = mr[r, :-1] & mr[r, 1:] & (step > 0) & (step < MAX_PHASE_STEP)
        xs = np.nonzero(good)[0]
        if xs.size == 0:
            continue
        order = np.argsort(a[xs], kind="stable")
        xs, p0 = xs[order], a[xs][order]
        p1 = b[xs]
        sel = np.nonzero(ml[r])[0]
        q = pl[r, sel]
        k = np.searchsorted(p0, q, side="right") - 1
        ok = (k >= 0) & (q <= p1[np.clip(k, 0, None)])
        k = k[ok]
        xr = xs[k] + (q[ok] - p0[k]) / (p1[k] - p0[k])
        disp[r, sel[ok]] = xl_all[sel[ok]] - xr
    return disp


def triangulate(cal: StereoCalibration, disp: np.ndarray) -> np.ndarray:
    """3-D points ``(rows, cols, 3)`` mm in the rectified left frame (NaN where no disparity)."""
    import cv2

    d = np.where(np.isfinite(disp), disp, 0).astype(np.float32)
    pts = cv2.reprojectImageTo3D(d, cal.Q.astype(np.float64), handleMissingValues=False)
    pts = np.where(np.isfinite(disp)[..., None], pts, np.nan)
    return pts.astype(np.float64)


def local_plane_rms(points: np.ndarray, size: int = 11, min_fraction: float = 0.9) -> np.ndarray:
    """RMS distance (mm) of each ``size x size`` pixel window's points to their best plane.

    Non-overlapping windows with at least ``min_fraction`` valid points; returns ``(n,)``.
    """
    rows, cols = points.shape[:2]
    nr, nc = rows // size, cols // size
    blocks = points[: nr * size, : nc * size].reshape(nr, size, nc, size, 3)
    blocks = blocks.transpose(0, 2, 1, 3, 4).reshape(nr * nc, size * size, 3)
    valid = np.isfinite(blocks).all(axis=2)
    keep = valid.mean(axis=1) >= min_fraction
    blocks, valid = blocks[keep], valid[keep]
    out = np.zeros(len(blocks))
    for k, (b, v) in enumerate(zip(blocks, valid, strict=True)):
        p = b[v] - b[v].mean(axis=0)
        s = np.linalg.svd(p, compute_uv=False)
        out[k] = s[-1] / np.sqrt(len(p))
    return out

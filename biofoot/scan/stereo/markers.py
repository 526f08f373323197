"""Marker detection: dark (or bright) dots on skin, sub-pixel centres by intensity-weighted
centroids of connected components."""

from __future__ import annotations

import numpy as np

from biofoot.errors import InputError


def detect(
    image: np.ndarray,
    *,
    polarity: str = "dark",
    threshold: float | None = None,
    min_area_px: int = 4,
    max_area_px: int = 400,
    where: str = "image",
) -> np.ndarray:
    """Marker centres ``(n, 2)`` as (u, v) px, sorted by v then u.

    Parameters
    ----------
    image : (rows, cols) or (rows, cols, 3) uint8 / uint16
    polarity : ``"dark"`` (dark dots on bright skin) or ``"bright"``
    threshold : grey level (0..1 of full scale) separating dots from skin; None: Otsu over
        the non-black pixels (the background of a scanner is black)
    min_area_px, max_area_px : accepted dot areas, px
    """
    import cv2

    img = np.asarray(image)
    full = 255.0 if img.dtype == np.uint8 else 65535.0 if img.dtype == np.uint16 else 1.0
    g = (img.mean(axis=2) if img.ndim == 3 else img).astype(np.float32) / full
    if polarity not in ("dark", "bright"):
        raise InputError(f"{where}: polarity must be 'dark' or 'bright', got {polarity!r}")
    skin = g > 0.1  # not the black background
    if threshold is None:
        vals = np.clip(g[skin] * 255, 0, 255).astype(np.uint8)
        if vals.size < 10:
            raise InputError(f"{where}: the image is black (no skin, no markers)")
        t, _ = cv2.threshold(vals.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        threshold = t / 255.0
    dots = (g < threshold) & skin if polarity == "dark" else g > threshold
    if polarity == "dark":  # a dot must be surrounded by skin, not touch the background
        dots &= cv2.dilate((~skin).astype(np.uint8), np.ones((3, 3), np.uint8)) == 0
    n, lab, stats, _ = cv2.connectedComponentsWithStats(dots.astype(np.uint8), connectivity=8)
    area = stats[1:, cv2.CC_STAT_AREA]
    keep = np.nonzero((area >= min_area_px) & (area <= max_area_px))[0] + 1
    if not keep.size:
        return np.zeros((0, 2))
    w = (threshold - g) if polarity == "dark" else (g - threshold)
    w = np.where(np.isin(lab, keep), np.clip(w, 0, None), 0.0)
    v, u = np.mgrid[0 : g.shape[0], 0 : g.shape[1]]
    idx = lab.ravel()
    s = np.bincount(idx, w.ravel(), n)
    su = np.bincount(idx, (w * u).ravel(), n)
    sv = np.bincount(idx, (w * v).ravel(), n)
    c = np.column_stack([su[keep] / s[keep], sv[keep] / s[keep]])
    return c[np.lexsort((c[:, 0], c[:, 1]))]

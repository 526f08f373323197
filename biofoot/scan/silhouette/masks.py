"""Silhouettes of an object on a dark background: threshold (fixed or Otsu), then the
Middlebury recipe of a dilation followed by a smaller erosion (closes dark shadows on the
object, stays conservative)."""

from __future__ import annotations

import numpy as np

from biofoot.errors import InputError

MIN_SILHOUETTE_PX = 20  # fewer foreground pixels than this: "no silhouette"


def _disk(r: int) -> np.ndarray:
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def silhouette(
    image: np.ndarray,
    *,
    threshold: float | None = None,
    dilate_px: int = 0,
    erode_px: int = 0,
    where: str = "image",
) -> np.ndarray:
    """Foreground mask ``(rows, cols) bool`` of a bright object on a dark background.

    Parameters
    ----------
    image : (rows, cols) or (rows, cols, 3) uint8 / uint16 / float in 0..1
    threshold : fraction of full scale (0..1) of the brightest channel; None: Otsu
    dilate_px, erode_px : disk radii of the dilation then erosion, px
    where : the file name for error messages

    Raises
    ------
    InputError
        When the mask has fewer than :data:`MIN_SILHOUETTE_PX` pixels or fills the image.
    """
    import cv2

    img = np.asarray(image)
    full = 255.0 if img.dtype == np.uint8 else 65535.0 if img.dtype == np.uint16 else 1.0
    g = (img.max(axis=2) if img.ndim == 3 else img).astype(np.float32) / full
    if threshold is None:
        g8 = np.clip(g * 255, 0, 255).astype(np.uint8)
        t, _ = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        threshold = t / 255.0
    m = (g > threshold).astype(np.uint8)
    if dilate_px:
        m = cv2.dilate(m, _disk(dilate_px))
    if erode_px:
        m = cv2.erode(m, _disk(erode_px))
    n = int(m.sum())
    if n < MIN_SILHOUETTE_PX:
        raise InputError(
            f"{where}: no silhouette (only {n} pixels above threshold {threshold:.3g}); "
            "expected a bright object on a dark background"
        )
    if n == m.size:
        raise InputError(f"{where}: the silhouette fills the whole image (threshold too low?)")
    return m.astype(bool)

"""Laser stripe centres: one sub-pixel row per image column, with saturation and
double-peak rejection."""

from __future__ import annotations

import numpy as np

from biofoot.errors import InputError

REASONS = ("no_peak", "saturated", "double_peak")


def centres(
    image: np.ndarray,
    *,
    min_peak: float = 40.0,
    saturation: float = 255.0,
    max_saturated_px: int = 2,
    half_window: int = 4,
    gap_px: int = 6,
    double_peak_ratio: float = 0.5,
    method: str = "gaussian",
) -> tuple[np.ndarray, dict]:
    """Stripe centre row ``v`` of every column (NaN where rejected).

    Parameters
    ----------
    image : (rows, cols) grey (a colour image: its brightest channel)
    min_peak : weakest accepted peak, grey levels (dimmer columns: no stripe)
    saturation, max_saturated_px : a column with more pixels at ``saturation`` is rejected
        (a clipped peak has no centre)
    half_window : half width of the centre-of-mass window, px
    gap_px, double_peak_ratio : a second peak further than ``gap_px`` from the first and
        brighter than ``double_peak_ratio`` times it rejects the column (a reflection)
    method : ``"gaussian"`` (three-point log-parabola) or ``"com"`` (centre of mass above
        half the peak in the window)

    Returns
    -------
    v : (cols,) float, px
    rejected : dict reason -> number of columns
    """
    g = np.asarray(image, float)
    if g.ndim == 3:
        g = g.max(axis=2)
    if method not in ("gaussian", "com"):
        raise InputError(f"stripe method must be 'gaussian' or 'com', got {method!r}")
    rows, cols = g.shape
    c = np.arange(cols)
    k = np.argmax(g, axis=0)
    peak = g[k, c]
    no_peak = peak < min_peak
    sat = (g >= saturation).sum(axis=0) > max_saturated_px
    r = np.arange(rows)[:, None]
    far = np.abs(r - k[None]) > gap_px
    second = np.where(far, g, -np.inf).max(axis=0)
    double = ~no_peak & ~sat & (second > double_peak_ratio * peak)
    if method == "gaussian":
        km, kp = np.clip(k - 1, 0, rows - 1), np.clip(k + 1, 0, rows - 1)
        lm, l0, lp = (np.log(np.maximum(g[i, c], 1.0)) for i in (km, k, kp))
        den = lm - 2 * l0 + lp
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(den < 0, 0.5 * (lm - lp) / den, 0.0)
        v = k + np.clip(off, -1, 1)
    else:
        win = np.abs(r - k[None]) <= half_window
        w = np.where(win, np.clip(g - 0.5 * peak[None], 0, None), 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            v = (w * r).sum(axis=0) / w.sum(axis=0)
    bad = no_peak | sat | double
    v = np.where(bad, np.nan, v)
    rejected = {
        "no_peak": int(no_peak.sum()),
        "saturated": int((sat & ~no_peak).sum()),
        "double_peak": int(double.sum()),
    }
    return v, rejected

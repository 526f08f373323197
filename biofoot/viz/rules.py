"""The rules every biofoot picture follows, and the checks that prove it.

- **Colour range from the data.** :func:`colour_range` takes the range of the values shown; it
  clips only when a few outliers would wash out the picture, and then the clipped side is drawn
  as an extend arrow on the colour bar and the bar's label says ``clipped`` and gives the
  percentile and the true extreme (``colours 0–1.50 = 99.5th pct; max 2.39 clipped``).
- **Units in every label**: a quantity is always written ``name (unit)``.
- **Everything inside the canvas**: figures use matplotlib's constrained layout and
  :func:`save` refuses (logs an error for) a figure whose text leaves the canvas
  (:func:`texts_outside`).
- 3-D views carry an orientation triad (:mod:`biofoot.viz.render3d`), slices carry anatomical
  letters and patient-mm axes (:mod:`biofoot.viz.orient`), labels carry a legend.

:func:`colour_bar_problems` and :func:`texts_outside` check a finished figure object; the tests
run them on every kind of picture.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: Upper percentile of a robust colour range (and 100 - it for the lower end).
ROBUST_PCT = 99.5
#: The full data range is kept when it extends the robust range by no more than this share of
#: the robust span (a few moderately high values need no clipping).
CLIP_SLACK = 0.25
#: Colour of "no data" (background, invalid pixels): a light neutral grey that no sequential
#: colour map used here reaches.
NO_DATA_COLOUR = "#d0d0d0"
#: Default resolution of saved pictures (dots per inch).
DPI = 100


@dataclass(frozen=True)
class ColourRange:
    """A colour scale and the data it shows.

    Attributes
    ----------
    vmin, vmax : float
        Colour scale limits (data units).
    data_min, data_max : float
        Extremes of the finite data.
    basis : str
        How the limits were chosen, for the colour-bar label (``"data range"``,
        ``"99.5th pct"``, ``"± 99.5th pct of |value|"``).
    """

    vmin: float
    vmax: float
    data_min: float
    data_max: float
    basis: str = "data range"

    @property
    def clipped_low(self) -> bool:
        return self.data_min < self.vmin - 1e-9 * max(abs(self.vmin), 1.0)

    @property
    def clipped_high(self) -> bool:
        return self.data_max > self.vmax + 1e-9 * max(abs(self.vmax), 1.0)

    @property
    def extend(self) -> str:
        """matplotlib's colour-bar ``extend``: arrows on the clipped side(s)."""
        lo, hi = self.clipped_low, self.clipped_high
        return {(False, False): "neither", (True, False): "min", (False, True): "max"}.get(
            (lo, hi), "both"
        )

    def label(self, quantity: str, unit: str) -> str:
        """Colour-bar label: ``quantity (unit)`` and, when clipped, what was clipped."""
        head = f"{quantity} ({unit})" if unit else quantity
        if not (self.clipped_low or self.clipped_high):
            return head
        parts = []
        if self.clipped_low:
            parts.append(f"min {_fmt(self.data_min)}")
        if self.clipped_high:
            parts.append(f"max {_fmt(self.data_max)}")
        return (
            f"{head}\ncolours {_fmt(self.vmin)} to {_fmt(self.vmax)} ({self.basis}); "
            f"{', '.join(parts)} clipped"
        )


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def colour_range(
    values: np.ndarray,
    *,
    symmetric: bool = False,
    floor: float | None = None,
    pct: float = ROBUST_PCT,
) -> ColourRange:
    """The colour range of ``values``: the data range, or a robust percentile range when a few
    outliers reach beyond it by more than :data:`CLIP_SLACK` of its span.

    Parameters
    ----------
    values : (n,) float
        The values shown (non-finite ones are ignored).
    symmetric : bool
        Centre the range on zero (signed quantities: displacement components, deviations).
    floor : float, optional
        Fixed lower limit (e.g. 0 for von Mises stress or pressure), never clipped.
    pct : float
        Upper percentile of the robust range.
    """
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return ColourRange(0.0, 1.0, 0.0, 0.0, "no data")
    dmin, dmax = float(v.min()), float(v.max())
    if symmetric:
        a_max = max(abs(dmin), abs(dmax))
        a = float(np.percentile(np.abs(v), pct))
        if a_max <= a * (1 + CLIP_SLACK):
            a, basis = a_max, "data range"
        else:
            basis = f"±{pct:g}th pct of |value|"
        a = a if a > 0 else 1.0
        return ColourRange(-a, a, dmin, dmax, basis)
    lo = float(floor) if floor is not None else float(np.percentile(v, 100 - pct))
    hi = float(np.percentile(v, pct))
    span = max(hi - lo, 0.0)
    basis = f"{100 - pct:g}–{pct:g}th pct" if floor is None else f"{pct:g}th pct"
    if dmax <= hi + CLIP_SLACK * span:
        hi = dmax
    if floor is None and dmin >= lo - CLIP_SLACK * span:
        lo = dmin
    if floor is not None:
        lo = min(lo, dmin)  # a fixed floor is never clipped
    if hi <= lo:
        hi = lo + (abs(lo) * 1e-3 or 1.0)
    if not (dmax > hi or dmin < lo):
        basis = "data range"
    return ColourRange(lo, hi, dmin, dmax, basis)


def scalar_mappable(values: np.ndarray, rng: ColourRange, cmap: str):
    """A matplotlib ScalarMappable holding ``values`` (for colour bars of rendered 3-D views,
    so :func:`colour_bar_problems` can check the bar against the data)."""
    import matplotlib.cm as mcm
    from matplotlib.colors import Normalize

    sm = mcm.ScalarMappable(Normalize(rng.vmin, rng.vmax), cmap)
    sm.set_array(np.asarray(values, float).ravel())
    return sm


def colour_bar(fig, mappable, ax, rng: ColourRange, quantity: str, unit: str, **kw):
    """Add a colour bar for ``mappable`` that follows the rules (label with unit, clipped
    sides as extend arrows and named in the label)."""
    cb = fig.colorbar(mappable, ax=ax, extend=rng.extend, **kw)
    cb.set_label(rng.label(quantity, unit))
    return cb


def new_figure(width_in: float, height_in: float, *, dpi: int = DPI, **subplots_kw):
    """``plt.subplots`` with the Agg backend and constrained layout (titles, bars, legends
    kept inside the canvas), at the resolution it will be saved with."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(width_in, height_in), layout="constrained", dpi=dpi, **subplots_kw)


def texts_outside(fig, tol_px: float = 1.0, *, draw: bool = True) -> list[str]:
    """Texts (titles, labels, tick labels, legends, annotations) that leave the canvas.

    ``draw=False`` when the figure was just drawn with its final layout.

    Returns
    -------
    list of str
        ``"text" [x0, y0, x1, y1] px`` per offending visible text; empty when all fit.
    """
    from matplotlib.text import Text

    if draw:
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    w, h = fig.bbox.width, fig.bbox.height
    hidden = _undrawn_tick_labels(fig)
    out = []
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip() or id(t) in hidden:
            continue
        bb = t.get_window_extent(renderer)
        if bb.x0 < -tol_px or bb.y0 < -tol_px or bb.x1 > w + tol_px or bb.y1 > h + tol_px:
            out.append(f"{t.get_text()!r} [{bb.x0:.0f}, {bb.y0:.0f}, {bb.x1:.0f}, {bb.y1:.0f}] px")
    return out


def _undrawn_tick_labels(fig) -> set[int]:
    """ids of tick labels that are not drawn: of a hidden axis, or of ticks outside the view
    interval (the axis keeps such tick objects, with stale positions, for re-use)."""
    out = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
            off = not (ax.axison and axis.get_visible())
            for tick in list(axis.majorTicks) + list(axis.minorTicks):
                loc = tick.get_loc()
                if off or loc is None or not (lo - tol <= loc <= hi + tol):
                    out.update((id(tick.label1), id(tick.label2)))
    return out


def colour_bar_problems(fig) -> list[str]:
    """Colour bars of ``fig`` whose scale misses part of their data without saying so.

    Every colour bar must have a unit in its label (``(unit)``); where the data reach beyond
    the scale, the bar must extend on that side and its label must say ``clipped``.
    """
    out = []
    for ax in fig.axes:
        cb = getattr(ax, "_colorbar", None)
        if cb is None:
            continue
        label = cb.ax.get_ylabel() if cb.orientation == "vertical" else cb.ax.get_xlabel()
        data = cb.mappable.get_array()
        if "(" not in label or ")" not in label:
            out.append(f"colour bar {label!r}: no unit in the label")
        if data is None:
            out.append(f"colour bar {label!r}: no data attached")
            continue
        d = np.ma.masked_invalid(np.ma.asarray(data, float)).compressed()
        if d.size == 0:
            continue
        vmin, vmax = cb.mappable.norm.vmin, cb.mappable.norm.vmax
        tol = 1e-9 * max(abs(vmin), abs(vmax), 1.0)
        low, high = d.min() < vmin - tol, d.max() > vmax + tol
        if low and cb.extend not in ("min", "both"):
            out.append(f"colour bar {label!r}: data down to {d.min():.4g} below {vmin:.4g}")
        if high and cb.extend not in ("max", "both"):
            out.append(f"colour bar {label!r}: data up to {d.max():.4g} above {vmax:.4g}")
        if (low or high) and "clipped" not in label:
            out.append(f"colour bar {label!r}: clipped but the label does not say so")
    return out


def save(fig, path: str | os.PathLike[str], dpi: int = DPI) -> Path:
    """Draw ``fig`` once at ``dpi``, check the rules (violations are logged as errors; the
    tests fail on them), write the pixels as a PNG atomically and close the figure.

    The PNG carries no time stamp or version, so the same figure gives the same bytes.
    """
    import matplotlib.pyplot as plt
    from PIL import Image

    from biofoot.io.atomic import atomic_path

    path = Path(path)
    fig.set_dpi(dpi)
    fig.canvas.draw()
    problems = texts_outside(fig, draw=False) + colour_bar_problems(fig)
    for p in problems:
        log.error("%s: picture rule broken: %s", path.name, p)
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    plt.close(fig)
    with atomic_path(path) as tmp:
        Image.fromarray(np.ascontiguousarray(rgb)).save(tmp, format="PNG")
    return path

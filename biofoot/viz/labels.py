"""Label maps on slices: one fixed colour per label, tint + outline, names that do not overlap,
and a legend.

Colours come from matplotlib's qualitative ``tab20`` then ``tab20b`` maps by label id, so the
same bone has the same colour in every picture of a case.
"""

from __future__ import annotations

import numpy as np

#: Tint of the label interiors over the CT (0 = outlines only).
TINT_ALPHA = 0.3
#: Font size of the names written on a slice (points).
NAME_FONTSIZE = 9
#: Smallest share of a slice panel's area a label must cover there to be named on it.
MIN_NAMED_SHARE = 0.002


def label_colours(ids) -> dict[int, tuple[float, float, float]]:
    """RGB colour (0..1) of each label id (> 0)."""
    import matplotlib

    table = list(matplotlib.colormaps["tab20"].colors) + list(matplotlib.colormaps["tab20b"].colors)
    return {int(k): tuple(table[(int(k) - 1) % len(table)]) for k in ids if int(k) > 0}


def draw_labels(ax, lab: np.ndarray, extent, colours: dict, *, alpha: float = TINT_ALPHA) -> None:
    """Draw a (vertical, horizontal) label slice as a light tint plus opaque outlines.

    ``lab`` and ``extent`` are as for ``imshow(..., origin="lower", extent=extent)``.
    """
    from skimage.segmentation import find_boundaries

    if not np.any(lab):
        return
    n = max(colours) + 1 if colours else int(lab.max()) + 1
    rgba = np.zeros((max(n, int(lab.max()) + 1), 4))
    for k, c in colours.items():
        rgba[k, :3] = c
        rgba[k, 3] = 1.0
    tint = rgba[lab].copy()
    tint[..., 3] *= alpha
    edge = find_boundaries(lab, mode="inner") & (lab > 0)
    tint[edge, 3] = 1.0
    lim = ax.get_xlim(), ax.get_ylim()
    ax.imshow(tint, origin="lower", extent=extent, interpolation="nearest")
    ax.set_xlim(lim[0])  # imshow resets the limits (an inverted axis would flip back)
    ax.set_ylim(lim[1])


def name_labels(ax, lab: np.ndarray, extent, names: dict, colours: dict, renderer=None) -> list:
    """Write each label's name at its largest piece in the slice, biggest labels first,
    skipping names that would overlap one already written or leave the panel; returns the
    text artists. ``renderer``: that of a figure already drawn once with its final layout
    (drawn here when not given); the names take no part in the layout."""
    from scipy import ndimage

    ids, counts = np.unique(lab[lab > 0], return_counts=True)
    if ids.size == 0:
        return []
    x0, x1, y0, y1 = extent
    ny, nx = lab.shape
    if renderer is None:
        ax.figure.canvas.draw()  # positions need the layout
        renderer = ax.figure.canvas.get_renderer()
    inside = ax.get_window_extent(renderer)
    placed = []
    boxes = [t.get_window_extent(renderer) for t in ax.texts if t.get_visible()]
    for k in ids[np.argsort(-counts)]:
        mask = lab == k
        if mask.sum() < MIN_NAMED_SHARE * lab.size:
            continue
        pieces, n = ndimage.label(mask)
        big = 1 + int(np.argmax(np.bincount(pieces.ravel())[1:])) if n > 1 else 1
        r, c = np.argwhere(pieces == big).mean(axis=0)
        x = x0 + (c + 0.5) / nx * (x1 - x0)
        y = y0 + (r + 0.5) / ny * (y1 - y0)
        t = ax.text(
            x,
            y,
            names.get(int(k), str(int(k))).replace("_", " "),
            fontsize=NAME_FONTSIZE,
            ha="center",
            va="center",
            color="black",
            bbox={"boxstyle": "round,pad=0.15", "fc": colours.get(int(k), "w"), "alpha": 0.85},
            clip_on=True,
        )
        t.set_in_layout(False)
        bb = t.get_window_extent(renderer)
        if any(bb.overlaps(b) for b in boxes) or not (
            inside.x0 <= bb.x0 and bb.x1 <= inside.x1 and inside.y0 <= bb.y0 and bb.y1 <= inside.y1
        ):
            t.remove()
            continue
        boxes.append(bb)
        placed.append(t)
    return placed


def legend(fig, names: dict, colours: dict, *, ncols: int | None = None, title: str = "labels"):
    """A legend (colour patch + name per label) below the panels of ``fig``."""
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor=colours[k], edgecolor="black", label=names.get(k, str(k)).replace("_", " "))
        for k in sorted(colours)
    ]
    if not handles:
        return None
    ncols = ncols or min(len(handles), 7)
    return fig.legend(
        handles=handles, loc="outside lower center", ncols=ncols, title=title, fontsize=9
    )

"""Three orthogonal CT slices in one PNG: patient-mm axes, orientation letters, HU colour bar,
optional label overlay with names and a legend (the rules of :mod:`biofoot.viz.rules`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.imaging.volume import Volume
from biofoot.viz import labels as vl
from biofoot.viz import rules
from biofoot.viz.orient import AXES, VIEWS, show_slice, to_patient_axes

#: HU above which a voxel counts as bone when choosing where to cut the slices.
BONE_HU = 300
#: Default HU display window (bone and soft tissue).
WINDOW_HU = (-400.0, 1400.0)
#: HU above which a voxel is inside the body (air -1000, fat -100), for the picture's crop.
BODY_HU = -400
#: Margin (mm) around the body in the slice pictures.
BODY_MARGIN_MM = 10.0
#: Resolution of the slice pictures (dots per inch).
DPI = 90


def orthogonal_slices_figure(
    vol: Volume,
    center: tuple[int, int, int] | None = None,
    window: tuple[float, float] = WINDOW_HU,
    overlay: np.ndarray | None = None,
    names: dict | None = None,
    title: str | None = None,
):
    """The matplotlib figure of :func:`save_orthogonal_slices` (not saved)."""
    hu = vol.hu
    if center is None:
        dense = np.argwhere(hu[::2, ::2, ::2] > BONE_HU)  # through the bones if there are any
        center = np.median(dense, axis=0) * 2 if len(dense) else np.array(hu.shape) // 2
    c = np.clip(np.asarray(center, float), 0, np.array(hu.shape) - 1)
    grid = to_patient_axes(hu, vol.affine)
    at = grid.index(vol.index_to_patient(c)[0])
    lab_grid = None if overlay is None else to_patient_axes(overlay, vol.affine)
    colours = {} if overlay is None else vl.label_colours(np.unique(overlay))
    names = names or {}
    fig, axes = rules.new_figure(16, 6.4 if overlay is None else 7.6, ncols=3, dpi=DPI)
    rng = rules.ColourRange(window[0], window[1], float(hu.min()), float(hu.max()), "window")
    panels = []
    lo_mm, hi_mm = _body_box(grid)
    for ax, view in zip(axes, ("axial", "coronal", "sagittal"), strict=True):
        cut, h, v, inv = VIEWS[view]
        show_slice(ax, grid, view, int(at[cut]), cmap="gray", vmin=window[0], vmax=window[1])
        ax.set_xlim(lo_mm[h], hi_mm[h])  # the body, not the empty field of view
        ax.set_ylim((hi_mm[v], lo_mm[v]) if inv else (lo_mm[v], hi_mm[v]))
        ax.set_title(f"{view}, {AXES[cut]} = {grid.coord(cut, int(at[cut])):.1f} mm")
        if lab_grid is not None:
            lab = lab_grid.slice(view, int(at[cut]))
            ext = grid.extent(VIEWS[view][1], VIEWS[view][2])
            vl.draw_labels(ax, lab, ext, colours)
            panels.append((ax, lab, ext))
    sample = np.asarray(hu).ravel()[:: max(hu.size // 200_000, 1)]
    sm = rules.scalar_mappable(np.append(sample, [rng.data_min, rng.data_max]), rng, "gray")
    rules.colour_bar(fig, sm, list(axes), rng, "CT", "HU", shrink=0.8)
    head = title or vol.meta.get("series_description", "") or "CT"
    if grid.oblique_deg > 1.0:
        head += f" (oblique {grid.oblique_deg:.1f}°: shown on the nearest patient axes)"
    fig.suptitle(head)
    if panels:
        vl.legend(fig, {k: names.get(k, str(k)) for k in colours}, colours)
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        for ax, lab, ext in panels:
            vl.name_labels(ax, lab, ext, names, colours, renderer=r)
    return fig


def _body_box(grid, margin_mm: float = BODY_MARGIN_MM):
    """Patient-mm box (lo, hi) of the voxels above :data:`BODY_HU` plus ``margin_mm`` (the
    whole grid when there are none)."""
    step = max(1, round(2.0 / float(min(grid.spacing))))  # a 2 mm sample is enough
    sub = np.asarray(grid.data[::step, ::step, ::step])
    idx = np.argwhere(sub > BODY_HU) * step
    n = np.array(grid.data.shape) - 1
    i0, i1 = (idx.min(axis=0), idx.max(axis=0)) if len(idx) else (np.zeros(3, int), n)
    lo = grid.origin + i0 * grid.spacing - margin_mm
    hi = grid.origin + np.minimum(i1 + step, n) * grid.spacing + margin_mm
    edge_lo = grid.origin - grid.spacing / 2
    edge_hi = grid.origin + (n + 0.5) * grid.spacing
    return np.maximum(lo, edge_lo), np.minimum(hi, edge_hi)


def save_orthogonal_slices(
    vol: Volume,
    path: str | os.PathLike[str],
    center: tuple[int, int, int] | None = None,
    window: tuple[float, float] = WINDOW_HU,
    overlay: np.ndarray | None = None,
    names: dict | None = None,
) -> Path:
    """Save axial, coronal and sagittal slices through ``center`` (voxel index) as a PNG.

    Parameters
    ----------
    vol : Volume
    path : path-like
        Output PNG (written atomically).
    center : (3,) int, optional
        Voxel index (plane, row, col) the slices pass through; default the median position
        of voxels above :data:`BONE_HU` (the volume centre if there are none).
    window : (2,) float
        HU display window (the colour bar says what it clips).
    overlay : (planes, rows, cols) int, optional
        Label map drawn in colour over the slices (0 = transparent), with a legend.
    names : dict, optional
        Label id -> name for the legend and the names on the slices.
    """
    fig = orthogonal_slices_figure(vol, center, window, overlay, names)
    return rules.save(fig, path, dpi=DPI)

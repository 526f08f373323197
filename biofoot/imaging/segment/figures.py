"""Pictures of a segmentation: label-overlay slice montages and a 3-D render of the bones.

Both follow :mod:`biofoot.viz.rules`: slices in patient orientation with mm axes and
anatomical letters, one fixed colour per label with the names written where they fit and a
legend of all labels; the 3-D view carries an orientation triad.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.imaging.volume import Volume
from biofoot.viz import labels as vl
from biofoot.viz import rules
from biofoot.viz.orient import AXES, VIEWS, show_slice, to_patient_axes

#: Number of slices in a montage.
N_SLICES = 6
#: Resolution of the montages (dots per inch).
DPI = 80
#: Views of a montage by the old ``axis`` argument (array axis of an axial series).
_AXIS_VIEW = {0: "axial", 1: "coronal", 2: "sagittal"}


def overlay_montage_figure(
    volume: Volume,
    labels: np.ndarray,
    names: dict,
    *,
    view: str = "sagittal",
    window: tuple[float, float] = (-200.0, 1000.0),
    n_slices: int = N_SLICES,
):
    """The figure of :func:`overlay_montage` (not saved)."""
    grid = to_patient_axes(volume.hu, volume.affine)
    lab_grid = to_patient_axes(labels, volume.affine)
    cut, h, v, _ = VIEWS[view]
    occupied = np.flatnonzero(
        np.any(lab_grid.data > 0, axis=tuple(a for a in range(3) if a != cut))
    )
    if occupied.size == 0:
        occupied = np.arange(grid.data.shape[cut])
    pos = np.linspace(occupied[0], occupied[-1], n_slices + 2)[1:-1].astype(int)
    # crop every panel to the labelled box (+ 8 voxels)
    box = np.argwhere(lab_grid.data > 0)
    lo = np.maximum(box.min(axis=0) - 8, 0) if box.size else np.zeros(3, int)
    hi = np.minimum(box.max(axis=0) + 9, grid.data.shape) if box.size else np.array(grid.data.shape)
    colours = vl.label_colours(np.unique(labels))
    ncol = 3
    nrow = int(np.ceil(n_slices / ncol))
    ext = grid.extent(h, v)
    aspect = (hi[v] - lo[v]) * grid.spacing[v] / max((hi[h] - lo[h]) * grid.spacing[h], 1e-9)
    fig, axes = rules.new_figure(
        16, float(np.clip(16 / ncol * aspect * nrow + 2.2, 5, 20)), nrows=nrow, ncols=ncol, dpi=DPI
    )
    panels = []
    for ax, p in zip(np.ravel(axes), pos, strict=False):
        show_slice(ax, grid, view, int(p), cmap="gray", vmin=window[0], vmax=window[1])
        lab = lab_grid.slice(view, int(p))
        vl.draw_labels(ax, lab, ext, colours)
        ax.set_xlim(grid.coord(h, lo[h]), grid.coord(h, hi[h] - 1))
        ylim = (grid.coord(v, lo[v]), grid.coord(v, hi[v] - 1))
        ax.set_ylim(ylim[::-1] if VIEWS[view][3] else ylim)
        ax.set_title(f"{view}, {AXES[cut]} = {grid.coord(cut, int(p)):.1f} mm")
        panels.append((ax, lab))
    for ax in np.ravel(axes)[len(pos) :]:
        ax.set_axis_off()
    rng = rules.ColourRange(
        window[0], window[1], float(volume.hu.min()), float(volume.hu.max()), "window"
    )
    sample = np.asarray(volume.hu).ravel()[:: max(volume.hu.size // 200_000, 1)]
    sm = rules.scalar_mappable(np.append(sample, [rng.data_min, rng.data_max]), rng, "gray")
    rules.colour_bar(fig, sm, list(np.ravel(axes)), rng, "CT", "HU", shrink=0.6)
    fig.suptitle(f"segmentation: {len(colours)} labels, {view} slices (outline = label boundary)")
    vl.legend(fig, {k: names.get(k, str(k)) for k in colours}, colours)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for ax, lab in panels:
        vl.name_labels(ax, lab, ext, names, colours, renderer=r)
    return fig


def overlay_montage(
    volume: Volume,
    labels: np.ndarray,
    names: dict,
    path: str | os.PathLike[str],
    *,
    axis: int = 2,
    window: tuple[float, float] = (-200.0, 1000.0),
) -> Path:
    """Save :data:`N_SLICES` slices through the labelled bones, labels drawn in colour with
    their names and a legend, as one PNG.

    Each label is a light tint plus its outline (the label's own boundary voxels, opaque), so
    the grey CT stays visible and one can see whether two neighbouring outlines meet at the
    dark joint space between their cortices.

    Parameters
    ----------
    axis : int
        0 axial, 1 coronal, 2 sagittal (patient planes, whatever the series orientation).
    """
    fig = overlay_montage_figure(volume, labels, names, view=_AXIS_VIEW[axis], window=window)
    return rules.save(fig, path, dpi=DPI)


def render_bones(folder: Path, bones: list[dict], path: str | os.PathLike[str]) -> Path:
    """Off-screen render of the bone STLs listed in ``bones`` (in ``folder``), coloured as in
    the slice pictures, with a legend and an orientation triad."""
    import pyvista as pv

    from biofoot.viz import render3d

    colours = vl.label_colours([b["label"] for b in bones if b.get("label")])
    meshes = []
    names = {}
    for b in bones:
        if b.get("stl") and b.get("label"):
            meshes.append(
                {"mesh": pv.read(str(Path(folder) / b["stl"])), "color": colours[b["label"]]}
            )
            names[b["label"]] = b["name"]
    img, cam = render3d.render(meshes, view_vector=(1.0, -1.0, 0.6))
    fig, _ = render3d.views_figure([(img, cam, "")], f"{len(meshes)} bone surfaces")
    vl.legend(fig, names, {k: colours[k] for k in names}, ncols=5, title="bones")
    return rules.save(fig, path)


def calibration_figure(grey: np.ndarray, levels, path: str | os.PathLike[str]) -> Path:
    """Histogram of the CT's values with the levels found and the bone threshold.

    Parameters
    ----------
    grey : (planes, rows, cols)
        The CT's values.
    levels : biofoot.imaging.segment.calibrate.Levels
    path : path of the PNG
    """
    from biofoot.imaging.segment.calibrate import samples
    from biofoot.imaging.segment.masks import BONE_HU

    v = samples(grey)
    lo, hi = np.percentile(v, [0.05, 99.95])
    fig, ax = rules.new_figure(7.0, 3.6)
    ax.hist(v, bins=400, range=(lo, hi), color="0.45", log=True)
    marks = {
        "air": levels.air,
        "fat": levels.fat,
        "soft tissue": levels.soft,
        "bone (median)": levels.cancellous,
        "cortex (p90)": levels.cortical,
        f"bone threshold ({BONE_HU:g} HU)": levels.to_grey(BONE_HU),
    }
    colours = ("tab:blue", "gold", "tab:red", "tab:green", "tab:purple", "k")
    for (name, x), c in zip(marks.items(), colours, strict=True):
        if x is not None:
            ax.axvline(x, color=c, ls="--" if "threshold" in name else "-", lw=1.2, label=name)
    scale = (
        "calibrated HU"
        if levels.calibrated
        else (f"HU = (grey - {levels.offset:.0f}) / {levels.scale:.3f}")
    )
    ax.set_title(f"CT values and levels found: {scale}", fontsize=9)
    ax.set_xlabel("CT value (grey)")
    ax.set_ylabel("voxels (sampled)")
    ax.legend(fontsize=7, loc="upper right")
    return rules.save(fig, path)

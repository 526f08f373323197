"""Pictures of a segmentation: label-overlay slice montages and a 3-D render of the bones."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.imaging.volume import Volume
from biofoot.io.atomic import atomic_path

#: Number of slices in a montage.
N_SLICES = 8
#: Resolution of the montages (dots per inch of a 6-inch panel): ~2 px per 1 mm voxel.
DPI = 90
#: Tint of the label interiors (0 = outlines only).
TINT_ALPHA = 0.25


def overlay_montage(
    volume: Volume,
    labels: np.ndarray,
    names: dict,
    path: str | os.PathLike[str],
    *,
    axis: int = 2,
    window: tuple[float, float] = (-200.0, 1000.0),
) -> Path:
    """Save :data:`N_SLICES` slices along ``axis`` through the labelled bones, labels drawn in
    colour with their names, as one PNG.

    Each label is a light tint plus its outline (the label's own boundary voxels, opaque), so
    the grey CT stays visible and one can see whether two neighbouring outlines meet at the
    dark joint space between their cortices (:data:`DPI` for the detail).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from skimage.segmentation import find_boundaries

    idx = np.argwhere(labels > 0)
    lo, hi = idx.min(axis=0), idx.max(axis=0) + 1
    box = tuple(slice(max(a - 5, 0), b + 5) for a, b in zip(lo, hi, strict=True))
    hu = np.asarray(volume.hu[box])
    lab = labels[box]
    pos = np.linspace(0, hu.shape[axis] - 1, N_SLICES + 2)[1:-1].astype(int)
    rng = np.random.default_rng(3)
    colours = rng.uniform(0.25, 1.0, (int(labels.max()) + 1, 3))
    cmap = ListedColormap(colours)
    ncol = 4
    fig, axes = plt.subplots(2, ncol, figsize=(6 * ncol, 12))
    for ax, p in zip(axes.flat, pos, strict=False):
        img = np.take(hu, p, axis=axis)
        lb = np.take(lab, p, axis=axis)
        origin = "upper" if axis == 0 else "lower"
        ax.imshow(img, cmap="gray", vmin=window[0], vmax=window[1], origin=origin)
        edge = find_boundaries(lb, mode="inner") & (lb > 0)
        for data, alpha in ((lb, TINT_ALPHA), (np.where(edge, lb, 0), 1.0)):
            ax.imshow(
                np.ma.masked_equal(data, 0),
                cmap=cmap,
                vmin=0,
                vmax=labels.max(),
                alpha=alpha,
                origin=origin,
                interpolation="nearest",
            )
        for k in np.unique(lb)[1:]:
            yx = np.argwhere(lb == k).mean(axis=0)
            ax.text(yx[1], yx[0], names.get(int(k), str(k)), color="w", fontsize=7)
        ax.set_title(f"{('axial', 'coronal', 'sagittal')[axis]} {p + box[axis].start}")
        ax.set_axis_off()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    plt.close(fig)
    return Path(path)


def render_bones(folder: Path, bones: list[dict], path: str | os.PathLike[str]) -> Path:
    """Off-screen pyvista render of the bone STLs listed in ``bones`` (in ``folder``)."""
    import pyvista as pv

    pl = pv.Plotter(off_screen=True, window_size=(900, 900))
    rng = np.random.default_rng(3)
    for b in bones:
        if b.get("stl"):
            pl.add_mesh(pv.read(str(Path(folder) / b["stl"])), color=rng.uniform(0.3, 1.0, 3))
    pl.view_isometric()
    with atomic_path(path) as tmp:
        pl.screenshot(str(tmp))
    pl.close()
    return Path(path)


def calibration_figure(grey: np.ndarray, levels, path: str | os.PathLike[str]) -> Path:
    """Histogram of the CT's values with the levels found and the bone threshold.

    Parameters
    ----------
    grey : (planes, rows, cols)
        The CT's values.
    levels : biofoot.imaging.segment.calibrate.Levels
    path : path of the PNG
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from biofoot.imaging.segment.calibrate import samples
    from biofoot.imaging.segment.masks import BONE_HU

    v = samples(grey)
    lo, hi = np.percentile(v, [0.05, 99.95])
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=DPI)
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
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path

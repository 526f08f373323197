"""Three orthogonal CT slices in one PNG, with patient-mm axes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.imaging.volume import Volume
from biofoot.io.atomic import atomic_path

#: HU above which a voxel counts as bone when choosing where to cut the slices.
BONE_HU = 300


def save_orthogonal_slices(
    vol: Volume,
    path: str | os.PathLike[str],
    center: tuple[int, int, int] | None = None,
    window: tuple[float, float] = (-400.0, 1400.0),
    overlay: np.ndarray | None = None,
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
        HU display window.
    overlay : (planes, rows, cols) int, optional
        Label map drawn in colour over the slices (0 = transparent).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hu = vol.hu
    if center is None:
        dense = np.argwhere(hu[::2, ::2, ::2] > BONE_HU)  # through the bones if there are any
        center = np.median(dense, axis=0) * 2 if len(dense) else np.array(hu.shape) // 2
    c = np.clip(np.asarray(center, int), 0, np.array(hu.shape) - 1)
    sp = vol.spacing
    views = [
        (
            f"axial (plane {c[0]})",
            hu[c[0]],
            (0, hu.shape[2] * sp[2], hu.shape[1] * sp[1], 0),
            None if overlay is None else overlay[c[0]],
        ),
        (
            f"coronal (row {c[1]})",
            hu[:, c[1], :],
            (0, hu.shape[2] * sp[2], 0, hu.shape[0] * sp[0]),
            None if overlay is None else overlay[:, c[1], :],
        ),
        (
            f"sagittal (col {c[2]})",
            hu[:, :, c[2]],
            (0, hu.shape[1] * sp[1], 0, hu.shape[0] * sp[0]),
            None if overlay is None else overlay[:, :, c[2]],
        ),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.5))
    for ax, (title, img, extent, lab) in zip(axes, views, strict=True):
        origin = "upper" if title.startswith("axial") else "lower"
        ax.imshow(img, cmap="gray", vmin=window[0], vmax=window[1], extent=extent, origin=origin)
        if lab is not None and np.any(lab):
            masked = np.ma.masked_equal(lab, 0)
            ax.imshow(
                masked,
                cmap="tab20",
                alpha=0.45,
                extent=extent,
                origin=origin,
                interpolation="nearest",
                vmin=1,
                vmax=20,
            )
        ax.set_title(title)
        ax.set_xlabel("mm")
        ax.set_ylabel("mm")
    fig.suptitle(
        f"{vol.meta.get('series_description', '')} — HU window {window[0]:g}..{window[1]:g}"
    )
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return Path(path)

"""Objects lying on the skin: the VHF right heel's tube, before and after ``detach_objects``.

Run: .venv/bin/python benchmarks/skin_objects.py [--ct ../shared/data/ct/vhf-feet] [--png F]

Segments the right foot of the CT twice with its seeds (``cases/vhf_right_seeds.toml``): with
the skin as the threshold gives it (the opening turned off) and with the default opening
(``masks.SKIN_OPEN_MM``). Prints the skin volume each time and what the opening removed (cm^3,
largest removed piece), and draws the CT on six planes across the largest removed piece (normal
to its long axis, -12..+12 mm along it) with both skin outlines: the tube that the
threshold joined to the skin and that made the lowest skin point of the FE model.
Figure: docs/img/skin_tube.png (docs/foot_model.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]


def segment(vol, seeds, radius_mm: float):
    import biofoot.imaging.segment.pipeline as pl
    from biofoot.imaging.segment import masks, segment_ct

    keep = pl.detach_objects
    pl.detach_objects = lambda skin, spacing: masks.detach_objects(skin, spacing, radius_mm)
    try:
        return segment_ct(vol, side="right", seeds=seeds)
    finally:
        pl.detach_objects = keep


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from biofoot.imaging import read_ct
    from biofoot.imaging.segment import masks, read_seeds

    ap = argparse.ArgumentParser()
    ap.add_argument("--ct", default=str(ROOT.parent / "shared/data/ct/vhf-feet"))
    ap.add_argument("--png", default="skin_tube.png")
    args = ap.parse_args()
    vol = read_ct(args.ct)
    seeds, _ = read_seeds(ROOT / "cases" / "vhf_right_seeds.toml")
    raw = segment(vol, seeds, 0.0).skin
    seg = segment(vol, seeds, masks.SKIN_OPEN_MM)
    opened = seg.skin
    v = float(np.prod(vol.spacing)) / 1000.0
    gone = raw & ~opened
    lab, n = ndimage.label(gone, np.ones((3, 3, 3), bool))
    sizes = np.bincount(lab.ravel())[1:] if n else np.zeros(1)
    print(f"skin volume: threshold {raw.sum() * v:.1f} cm^3, opened {opened.sum() * v:.1f} cm^3")
    print(
        f"removed {gone.sum() * v:.2f} cm^3 in {n} pieces, largest {sizes.max() * v:.3f} cm^3"
        f" (opening radius {masks.SKIN_OPEN_MM} mm)"
    )
    # planes across the largest removed piece (the tube under the heel), along its axis
    big = lab == int(np.argmax(sizes)) + 1
    world = np.argwhere(big) @ vol.affine[:3, :3].T + vol.affine[:3, 3]
    c = world.mean(axis=0)
    _, _, vt = np.linalg.svd(world - c, full_matrices=False)
    axis, e1 = vt[0], vt[1]
    e2 = np.cross(axis, e1)
    print(
        f"largest removed piece: centre {np.round(c, 1)} mm, "
        f"length {np.ptp((world - c) @ axis):.1f} mm"
    )
    A_inv = np.linalg.inv(vol.affine)
    hu = np.asarray(vol.hu, float)
    fig, axs = plt.subplots(2, 3, figsize=(12, 6.5))
    s = np.arange(-15.0, 15.0, 0.2)
    S, T = np.meshgrid(s, s)
    for ax, d in zip(axs.ravel(), (-12, -6, -2, 2, 6, 12), strict=True):
        P = c + d * axis + S[..., None] * e1 + T[..., None] * e2
        q = (np.c_[P.reshape(-1, 3), np.ones(S.size)] @ A_inv.T)[:, :3]
        img = ndimage.map_coordinates(hu, q.T, order=1, cval=-1000).reshape(S.shape)
        ax.imshow(
            img, origin="lower", extent=(s[0], s[-1], s[0], s[-1]), cmap="gray", vmin=-300, vmax=400
        )
        for m, col, name in ((raw, "r", "threshold"), (opened, "c", "opened")):
            mm = ndimage.map_coordinates(m.astype(float), q.T, order=1).reshape(S.shape)
            ax.contour(S, T, mm, [0.5], colors=col, linewidths=0.9)
            ax.plot([], [], col, label=name)
        ax.set_title(f"{d:+d} mm along the piece", fontsize=9)
        ax.tick_params(labelsize=7)
    axs[0, 0].legend(fontsize=7, loc="upper left")
    fig.suptitle(
        "VHF right foot, planes across the largest piece the opening removed (mm):\n"
        "skin by threshold (red) and opened (cyan)"
    )
    fig.tight_layout()
    fig.savefig(args.png, dpi=70)
    print(f"figure: {args.png}")


if __name__ == "__main__":
    main()

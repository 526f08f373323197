"""Synthetic FPP datasets from the virtual scanner: captures, calibration and manifest on
disk, so the whole ``biofoot scan fpp`` path can be run (and tested) without hardware."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.io.atomic import write_text
from biofoot.scan import calibio
from biofoot.scan.camera import Camera
from biofoot.scan.fpp import patterns
from biofoot.scan.virtual import fringe as virtual

THESIS_COUNTS = (1.0, 3.0, 9.0, 36.0, 72.0)  # fringes across the projector (thesis)


def capture(
    scene,
    cam: Camera,
    proj: Camera,
    *,
    counts=THESIS_COUNTS,
    steps: int = 4,
    light: virtual.Lighting | None = None,
    seed: int = 0,
    gamma: float | None = None,
):
    """Render gamma-pre-corrected N-step captures of ``scene``.

    Returns
    -------
    images : (len(counts) * steps, rows, cols) uint8
    truth : virtual.Truth
    """
    light = light or virtual.Lighting()
    g = light.gamma if gamma is None else gamma
    pats = patterns.fringe_patterns(*proj.size, counts, steps, gamma=g)
    return virtual.render(scene, cam, proj, pats, light=light, seed=seed)


def procam_calibration_values(cam: Camera, proj: Camera) -> dict[str, object]:
    """Camera + projector as procam-calibration FileStorage values (camera frame = world)."""
    R = proj.R @ cam.R.T
    T = proj.t - R @ cam.t
    return {
        "cam_int": cam.K,
        "cam_dist": np.zeros(5),
        "proj_int": proj.K,
        "proj_dist": np.zeros(5),
        "roration": R,
        "translation": T,
    }


def write_dataset(
    folder: str | os.PathLike[str],
    images: np.ndarray,
    cam: Camera,
    proj: Camera,
    *,
    counts=THESIS_COUNTS,
    steps: int = 4,
    min_modulation: float = 5.0,
) -> Path:
    """Write captures as PNGs, a procam calibration (YAML) and a ``manifest.toml``.

    Returns the manifest path; the camera frame is the reconstruction frame.
    """
    folder = Path(folder)
    patterns.write_png_sequence(images, folder / "images", "cap_")
    calibio.write_matrices(folder / "calibration.yml", procam_calibration_values(cam, proj))
    counts_s = ", ".join(f"{float(k):g}" for k in counts)
    text = f"""# virtual scanner capture written by biofoot.scan.virtual.synth
name = "virtual"
method = "procam"

[pattern]
projector_size = [{proj.size[0]}, {proj.size[1]}]
kind = "phase-shift"
steps = {steps}
counts = [{counts_s}]
direction = "vertical"
unwrap = "hierarchical"

[images]
camera = "images/cap_*.png"

[calibration]
file = "calibration.yml"

[mask]
min_modulation = {min_modulation}
"""
    write_text(folder / "manifest.toml", text)
    return folder / "manifest.toml"

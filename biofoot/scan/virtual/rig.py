"""Standard virtual rigs: the thesis scanner geometry (camera ~1 m above a 300 x 300 mm field,
projector off-axis) at any camera resolution."""

from __future__ import annotations

import numpy as np

from biofoot.scan.camera import Camera, intrinsics, look_at

STANDOFF_MM = 1000.0  # thesis: camera about 1 m from the field
FIELD_MM = 300.0  # thesis: 300 x 300 mm measurement field
BASELINE_MM = 450.0  # projector offset along x: ~24 deg triangulation angle
PROJECTOR_SIZE = (1280, 800)  # DLP-class projector, px


def thesis_rig(cam_size=(640, 480), proj_size=PROJECTOR_SIZE, target=(0.0, 0.0, 0.0)):
    """Camera and projector looking at the field centre ``target`` (world z up, mm).

    The camera sits ``STANDOFF_MM`` above the target and sees ``FIELD_MM`` across its width
    (plus 10 % margin); the projector is ``BASELINE_MM`` to the side and covers the field.

    Returns
    -------
    cam, proj : Camera
    """
    tgt = np.asarray(target, float)
    eye_c = tgt + np.array([0.0, 0.0, STANDOFF_MM])
    eye_p = tgt + np.array([BASELINE_MM, 0.0, STANDOFF_MM * 0.95])
    fov_c = 2 * np.degrees(np.arctan(0.55 * FIELD_MM / STANDOFF_MM))
    dist_p = np.linalg.norm(eye_p - tgt)
    fov_p = 2 * np.degrees(np.arctan(0.75 * FIELD_MM / dist_p))
    rc, tc = look_at(eye_c, tgt, up=(0, 1, 0))
    rp, tp = look_at(eye_p, tgt, up=(0, 1, 0))
    cam = Camera(intrinsics(*cam_size, fov_c), cam_size, rc, tc)
    proj = Camera(intrinsics(*proj_size, fov_p), proj_size, rp, tp)
    return cam, proj

"""Scans of a model's skin through biofoot's virtual fringe-projection scanner, for the
closed-loop check of ``biofoot validate`` (exact truth: the rendered surface is known).

Each view is a camera + projector pair (24-degree triangulation) around the foot; the skin
is rendered with the thesis fringe set (1, 3, 9, 36, 72 fringes, 4 steps, gamma 2.4, 1 grey
level camera noise, 8 bits), decoded (N-step phase, hierarchical unwrapping) and triangulated
from the projector column: a real FPP reconstruction with its real errors, not noise added to
the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Views as (azimuth, elevation) degrees in the foot frame (azimuth 0 = forward, 90 =
#: medial; elevation 90 = from above). "top" sees the dorsum and the sides only.
VIEWS = {
    "top": ((0, 90), (0, 35), (90, 35), (180, 35), (270, 35), (45, 55), (225, 55)),
    "full": (
        (0, 90),
        (0, 35),
        (90, 35),
        (180, 35),
        (270, 35),
        (45, 55),
        (225, 55),
        (60, -50),
        (240, -50),
    ),
}
STANDOFF_MM = 800.0
BASELINE_MM = 340.0  # ~24 deg triangulation angle at the standoff
FIELD_MM = 340.0
CAMERA_SIZE = (400, 300)
PROJECTOR_SIZE = (1024, 768)


@dataclass(frozen=True)
class VirtualScan:
    """Points (n, 3) mm reconstructed by the virtual scanner, their true positions (n, 3) mm,
    the number of views and the view (n,) int that saw each point (its index in the list of
    :data:`VIEWS`; the first seven of ``"full"`` are ``"top"``, with the same noise seeds)."""

    points: np.ndarray
    truth: np.ndarray
    views: int
    view: np.ndarray

    def subset(self, n_views: int) -> VirtualScan:
        """The scan made of the first ``n_views`` views only."""
        m = self.view < n_views
        return VirtualScan(self.points[m], self.truth[m], n_views, self.view[m])

    @property
    def error_rms(self) -> float:
        """RMS of |reconstructed - true| (mm): the scanner's noise on this surface."""
        return float(np.sqrt(np.mean(np.sum((self.points - self.truth) ** 2, axis=1))))


def _rig(centre, d, up, forward):
    from biofoot.scan.camera import Camera, intrinsics, look_at

    eye = centre + STANDOFF_MM * d
    img_up = up if abs(d @ up) < 0.95 else forward
    side = np.cross(d, img_up)
    side /= np.linalg.norm(side)
    eye_p = eye + BASELINE_MM * side
    fov_c = 2 * np.degrees(np.arctan(0.5 * FIELD_MM / STANDOFF_MM))
    fov_p = 2 * np.degrees(np.arctan(0.7 * FIELD_MM / np.linalg.norm(eye_p - centre)))
    rc, tc = look_at(eye, centre, up=img_up)
    rp, tp = look_at(eye_p, centre, up=img_up)
    cam = Camera(intrinsics(*CAMERA_SIZE, fov_c), CAMERA_SIZE, rc, tc)
    proj = Camera(intrinsics(*PROJECTOR_SIZE, fov_p), PROJECTOR_SIZE, rp, tp)
    return cam, proj


def scan_skin(
    vertices: np.ndarray,
    faces: np.ndarray,
    up,
    forward,
    medial,
    *,
    views: str = "full",
    noise: float = 1.0,
    seed: int = 0,
) -> VirtualScan:
    """Scan a surface (mm) with the virtual FPP scanner from the views :data:`VIEWS[views]`.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    up, forward, medial : (3,) float
        Foot frame (view directions are given in it).
    noise : float
        Camera read noise, grey levels (8-bit).
    """
    import trimesh

    from biofoot.scan import virtual
    from biofoot.scan.camera import triangulate_column
    from biofoot.scan.fpp.decode import decode
    from biofoot.scan.fpp.manifest import Pattern
    from biofoot.scan.virtual import synth

    up, fwd, med = (np.asarray(a, float) for a in (up, forward, medial))
    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)
    centre = np.asarray(mesh.bounds).mean(axis=0)
    light = virtual.Lighting(noise=noise)
    pts, tru, ids = [], [], []
    for i, (az, el) in enumerate(VIEWS[views]):
        a, e = np.radians(az), np.radians(el)
        d = np.cos(e) * (np.cos(a) * fwd + np.sin(a) * med) + np.sin(e) * up
        cam, proj = _rig(centre, d / np.linalg.norm(d), up, fwd)
        imgs, truth = synth.capture([virtual.Mesh(mesh)], cam, proj, light=light, seed=seed + i)
        pat = Pattern(proj.size, steps=4, counts=synth.THESIS_COUNTS)
        dec = decode(imgs, pat, min_modulation=10.0)
        p = triangulate_column(cam, proj, cam.pixel_grid(), dec.projector_coord(pat).ravel())
        m = (dec.mask & truth.lit).ravel() & np.isfinite(p).all(axis=1)
        pts.append(p[m])
        tru.append(truth.points.reshape(-1, 3)[m])
        ids.append(np.full(int(m.sum()), i))
    return VirtualScan(np.vstack(pts), np.vstack(tru), len(VIEWS[views]), np.concatenate(ids))

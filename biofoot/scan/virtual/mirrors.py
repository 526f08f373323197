"""A virtual two-mirror rig (Forbes, Nicolls, de Jager, Voigt 2006): one camera sees an
object and four reflections of it in two planar mirrors that meet at a vertical hinge.

World frame: the mirrors' common line (the hinge) is the world z axis; mirror ``i`` is the
half-plane ``{r m_i + h z : r >= 0}`` with ``m_1`` at ``bisector - opening/2`` and ``m_2`` at
``bisector + opening/2`` (degrees about z). The object stands inside the wedge, the camera
too. The five silhouettes are the images of ``O``, ``R1 O``, ``R2 O``, ``R1 R2 O`` (light off
mirror 2, then mirror 1, then to the camera) and ``R2 R1 O``, where ``R_i`` is the reflection
in mirror ``i``'s plane. A reflected point is drawn only where the camera ray really meets the
mirror half-planes in that order (first-surface mirrors, no mirror edges other than the
hinge); occlusion between the copies follows the unfolded ray length (z-buffer). The object
does not shadow the paths between the mirrors (the rig keeps the copies apart).

Images: grey ``uint8``, the object Lambert-lit from the camera (60 + 160 cos) on a dark
background (8), each mirror bounce keeping ``reflectance`` of the light, area-weighted
(``supersample**2`` rays per pixel), Gaussian read noise of ``noise`` grey levels.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.io.atomic import atomic_path, write_text
from biofoot.scan.camera import Camera, intrinsics, look_at
from biofoot.scan.virtual.raster import rasterize

#: the five views in image order of the manifest's roles: the object, its single reflections
#: in mirror 1 and 2, and the double reflections R1 R2 O and R2 R1 O (mirror sequence, camera
#: side first)
VIEWS = ("object", "mirror1", "mirror2", "mirror12", "mirror21")
_PATHS = {"object": (), "mirror1": (0,), "mirror2": (1,), "mirror12": (0, 1), "mirror21": (1, 0)}


@dataclass(frozen=True)
class MirrorRig:
    """Camera and mirror wedge of the virtual rig.

    Attributes
    ----------
    camera : Camera
        The real camera (world mm); its principal point is the image centre.
    opening_deg : float
        Dihedral angle between the mirrors, degrees (the wedge holding the object).
    bisector_deg : float
        Direction of the wedge's bisector about the world z axis, degrees.
    """

    camera: Camera
    opening_deg: float = 70.0
    bisector_deg: float = 0.0

    def directions(self) -> np.ndarray:
        """``(2, 3)`` unit in-plane directions ``m_1, m_2`` of the mirror half-planes."""
        h = np.radians(self.opening_deg) / 2
        b = np.radians(self.bisector_deg)
        return np.array([[np.cos(a), np.sin(a), 0.0] for a in (b - h, b + h)])

    def normals(self) -> np.ndarray:
        """``(2, 3)`` unit mirror normals pointing into the wedge (towards the object)."""
        m1, m2 = self.directions()
        z = np.array([0.0, 0.0, 1.0])
        return np.array([np.cross(z, m1), np.cross(m2, z)])

    def transforms(self) -> dict[str, np.ndarray]:
        """World ``4 x 4`` map of each view: the real object -> the copy the camera sees."""
        refl = []
        for n in self.normals():
            T = np.eye(4)
            T[:3, :3] -= 2 * np.outer(n, n)
            refl.append(T)
        out = {}
        for name, path in _PATHS.items():
            T = np.eye(4)
            for i in path:  # camera side first: X_seen = R_first R_second X
                T = T @ refl[i]
            out[name] = T
        return out

    def axis_distance(self) -> float:
        """Distance of the camera centre from the hinge (mm): the manifest's known length."""
        return float(np.hypot(*self.camera.center[:2]))


def standard_rig(
    size=(640, 480), *, opening_deg=70.0, distance=1000.0, height=1000.0, offset_deg=4.0
) -> MirrorRig:
    """The rig of the tests and example: a 70 degree wedge (not 360/5: a closed kaleidoscope
    lets a symmetric object fit a wrong labelling), its bisector along +x, the camera
    ``distance`` mm out from the hinge (``offset_deg`` off the bisector: a generic pose),
    ``height`` mm up, looking at a point 60 mm out on the bisector, 40 mm up; focal length
    1.1 image widths; centred principal point."""
    a = np.radians(offset_deg)
    eye = np.array([distance * np.cos(a), distance * np.sin(a), height])
    R, t = look_at(eye, (60.0, 0.0, 40.0), up=(0.0, 0.0, 1.0))
    fov = 2 * np.degrees(np.arctan(0.5 / 1.1))
    return MirrorRig(Camera(intrinsics(*size, fov), size, R, t), opening_deg, 0.0)


def place_object(mesh, *, radius: float = 260.0, bisector_deg: float = 0.0):
    """``mesh`` (trimesh, length along x) moved so that its centre lies ``radius`` mm out on the
    wedge's bisector, its length radial (a star of five copies that stay apart)."""
    m = mesh.copy()
    lo, hi = m.bounds
    c = (lo + hi) / 2
    T = np.eye(4)
    b = np.radians(bisector_deg)
    T[:3, :3] = [[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]]
    T[:3, 3] = np.array([radius * np.cos(b), radius * np.sin(b), 0.0]) - T[:3, :3] @ c
    m.apply_transform(T)
    return m


def _valid(rig: MirrorRig, path, hit: np.ndarray) -> np.ndarray:
    """Pixels whose camera ray to the virtual point ``hit (n, 3)`` meets the mirror
    half-planes of ``path`` in order."""
    if not path:
        return np.ones(len(hit), bool)
    ns, ms = rig.normals(), rig.directions()
    start = np.broadcast_to(rig.camera.center, hit.shape).copy()
    end = hit.copy()
    ok = np.ones(len(hit), bool)
    for i in path:
        n, m = ns[i], ms[i]
        seg = end - start
        den = seg @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -(start @ n) / den
        p = start + s[:, None] * seg
        ok &= (s > 0) & (s < 1) & (p @ m >= 0)
        end = end - 2 * np.outer(end @ n, n)  # unfold: the point behind the next mirror
        start = p
    return ok


def render(mesh, rig: MirrorRig, *, noise=1.0, reflectance=0.9, supersample=2, seed=0):
    """The camera's image of ``mesh`` and its four reflections.

    Returns
    -------
    image : (rows, cols) uint8
    labels : (rows, cols) int8, the view index (:data:`VIEWS`) at each pixel centre, -1 none
    """
    import cv2

    cam = rig.camera
    w, h = cam.size
    ss = int(supersample)
    big = Camera(
        cam.K * [[ss], [ss], [1]] + [[0, 0, (ss - 1) / 2], [0, 0, (ss - 1) / 2], [0, 0, 0]],
        (w * ss, h * ss),
        cam.R,
        cam.t,
    )
    c, d = big.rays()
    zdir = cam.R[2]
    depth = np.full(h * w * ss * ss, np.inf)
    label = np.full(depth.shape, -1, np.int8)
    light = np.zeros(depth.shape)
    for k, (name, T) in enumerate(rig.transforms().items()):
        v = mesh.vertices @ T[:3, :3].T + T[:3, 3]
        z, face = rasterize(v, mesh.faces, big)
        z, face = z.ravel(), face.ravel()
        hit = face >= 0
        idx = np.nonzero(hit)[0]
        pts = c + d[idx] * (z[idx] / (d[idx] @ zdir))[:, None]
        ok = _valid(rig, _PATHS[name], pts)
        idx = idx[ok]
        closer = z[idx] < depth[idx]
        idx = idx[closer]
        depth[idx] = z[idx]
        label[idx] = k
        nrm = mesh.face_normals[face[idx]] @ T[:3, :3].T
        cos = np.abs(np.einsum("ij,ij->i", nrm, d[idx]))
        light[idx] = (60 + 160 * cos) * reflectance ** len(_PATHS[name])
    img = np.where(label >= 0, light, 8.0).reshape(h * ss, w * ss)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    lab = label.reshape(h * ss, w * ss)[ss // 2 :: ss, ss // 2 :: ss]
    return np.clip(np.round(img), 0, 255).astype(np.uint8), lab


MANIFEST_TEXT = """# Two mirrors, one camera (Forbes et al. 2006): the virtual rig's snapshots.
# Written by biofoot.scan.virtual.mirrors.write_mirror_dataset; make the images and run it with
#   python examples/scan_mirrors.py
# (or: biofoot scan mirrors examples/scans/virtual_mirrors.toml --root DATA --out DIR)
# {opening:g} degree mirror wedge\n# {cams}
name = "virtual-mirrors"

[images]
files = "{files}"

[silhouette]
threshold = {threshold}
min_area_px = 200

[scale]                # the known length: the first camera's centre to the mirrors' hinge
axis_distance_mm = {dist:.3f}

[hull]
voxel_mm = {voxel}
levels = 3
"""


def write_mirror_dataset(
    folder: str | os.PathLike[str], mesh, rigs, *, voxel=3.0, noise=1.0, seed=0
) -> Path:
    """Render one snapshot per rig (the same mirrors, the camera moved) into
    ``folder/snapshot_<k>.png`` and write ``folder/manifest.toml`` (the known length: the
    first camera's distance from the hinge). Returns the manifest path."""
    import cv2

    folder = Path(folder)
    rigs = [rigs] if isinstance(rigs, MirrorRig) else list(rigs)
    for k, rig in enumerate(rigs):
        img, _ = render(mesh, rig, noise=noise, seed=seed + k)
        with atomic_path(folder / f"snapshot_{k}.png") as tmp:
            cv2.imwrite(str(tmp), img)
    cams = "\n# ".join(
        f"camera {k}: {r.axis_distance():.1f} mm from the hinge, {r.camera.center[2]:.1f} mm up, "
        f"f = {r.camera.K[0, 0]:.3f} px"
        for k, r in enumerate(rigs)
    )
    text = MANIFEST_TEXT.format(
        opening=rigs[0].opening_deg,
        cams=cams,
        files="snapshot_0.png" if len(rigs) == 1 else "snapshot_*.png",
        dist=rigs[0].axis_distance(),
        threshold=0.12,
        voxel=voxel,
    )
    return write_text(folder / "manifest.toml", text)

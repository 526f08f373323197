"""A virtual fringe-projection scanner with exact ground truth.

Camera rays are cast onto a scene (analytic planes and spheres, or triangle meshes through
trimesh); each hit is lit by the projector pattern it sees (bilinear lookup), shaded
Lambertian with ambient light, passed through the projector gamma, then camera noise, 8-bit
quantisation and saturation. Points the projector cannot see (projector shadow, back faces)
get ambient light only and are flagged in the truth mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera

EPS_MM = 1e-6  # self-intersection offset for shadow rays, mm


@dataclass(frozen=True)
class Plane:
    """Infinite plane through ``point`` with unit ``normal`` (mm)."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def intersect(self, o: np.ndarray, d: np.ndarray):
        n = np.asarray(self.normal, float)
        n = n / np.linalg.norm(n)
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((np.asarray(self.point, float) - o) @ n) / denom
        t = np.where((np.abs(denom) > 1e-12) & (t > 0), t, np.inf)
        return t, np.broadcast_to(n, d.shape)


@dataclass(frozen=True)
class Sphere:
    """Sphere of ``radius`` mm at ``center`` mm."""

    center: tuple[float, float, float]
    radius: float

    def intersect(self, o: np.ndarray, d: np.ndarray):
        oc = np.asarray(o, float) - np.asarray(self.center, float)
        b = d @ oc if oc.ndim == 1 else np.einsum("ij,ij->i", d, oc)
        c = np.sum(oc * oc, axis=-1) - self.radius**2
        disc = b * b - c
        sq = np.sqrt(np.maximum(disc, 0))
        t1, t2 = -b - sq, -b + sq
        t = np.where(t1 > EPS_MM, t1, t2)
        t = np.where((disc >= 0) & (t > EPS_MM), t, np.inf)
        p = o + t[:, None] * d
        nrm = (p - np.asarray(self.center)) / self.radius
        return t, np.where(np.isfinite(t)[:, None], nrm, 0.0)


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh (trimesh.Trimesh, mm) intersected with trimesh's ray engine."""

    mesh: object

    def intersect(self, o: np.ndarray, d: np.ndarray):
        n = len(d)
        origins = np.broadcast_to(np.asarray(o, float), (n, 3))
        t = np.full(n, np.inf)
        nrm = np.zeros((n, 3))
        loc, ray, tri = self.mesh.ray.intersects_location(origins, d, multiple_hits=False)
        if len(ray):
            tt = np.einsum("ij,ij->i", loc - origins[ray], d[ray])
            t[ray] = np.where(tt > EPS_MM, tt, np.inf)
            nrm[ray] = self.mesh.face_normals[tri]
        return t, nrm


SHADOW_MAP_SCALE = 0.5  # projector shadow-map resolution relative to the projector
SHADOW_TOLERANCE_MM = 2.0  # a point is lit if within this of the projector's nearest surface


def cast_grid(scene, dev: Camera):
    """Nearest hit for every pixel ray of ``dev``: ray lengths ``(n,)`` mm, normals ``(n, 3)``.

    Meshes are rasterised (:mod:`biofoot.scan.virtual.raster`), analytic surfaces intersected.
    """
    o, d = dev.rays()
    t = np.full(len(d), np.inf)
    nrm = np.zeros((len(d), 3))
    for surf in scene:
        if isinstance(surf, Mesh):
            from biofoot.scan.virtual.raster import rasterize

            zc, fi = rasterize(surf.mesh.vertices, surf.mesh.faces, dev)
            dcam = d @ dev.R.T  # directions in the device frame
            ts = zc.ravel() / dcam[:, 2]
            ns = np.where((fi.ravel() >= 0)[:, None], surf.mesh.face_normals[fi.ravel()], 0.0)
        else:
            ts, ns = surf.intersect(o, d)
        closer = ts < t
        t = np.where(closer, ts, t)
        nrm = np.where(closer[:, None], ns, nrm)
    return o, d, t, nrm


def cast(scene, o, d):
    """Nearest hit of rays over all scene surfaces: ``t (n,)`` mm, normals ``(n, 3)``."""
    t = np.full(len(d), np.inf)
    nrm = np.zeros((len(d), 3))
    for surf in scene:
        ts, ns = surf.intersect(o, d)
        closer = ts < t
        t = np.where(closer, ts, t)
        nrm = np.where(closer[:, None], ns, nrm)
    return t, nrm


@dataclass(frozen=True)
class Lighting:
    """Photometric model of the virtual scanner.

    Attributes
    ----------
    albedo : float
        Surface reflectance (0..1).
    ambient : float
        Ambient light as a fraction of full projector white.
    gain : float
        Camera grey levels for albedo 1 under full white at normal incidence.
    gamma : float
        Projector gamma: emitted light = (pattern / 255) ** gamma.
    noise : float
        Camera read-noise standard deviation, grey levels.
    bits : int
        Camera bit depth (saturates at 2**bits - 1).
    """

    albedo: float = 0.8
    ambient: float = 0.08
    gain: float = 250.0
    gamma: float = 2.4
    noise: float = 1.0
    bits: int = 8


@dataclass(frozen=True)
class Truth:
    """Exact geometry behind a virtual capture (camera pixel grid, row-major).

    Attributes
    ----------
    points : (rows, cols, 3) float, world mm (NaN where the ray hits nothing)
    depth : (rows, cols) float, camera z in mm (NaN where no hit)
    lit : (rows, cols) bool, hit and seen by the projector (not in shadow)
    proj_uv : (rows, cols, 2) float, projector pixel of each hit
    """

    points: np.ndarray
    depth: np.ndarray
    lit: np.ndarray
    proj_uv: np.ndarray


def geometry(scene, cam: Camera, proj: Camera) -> tuple[Truth, np.ndarray]:
    """Cast the camera rays and the shadow rays; returns the truth and the shading factor."""
    if not scene:
        raise InputError("virtual scanner: the scene is empty")
    w, h = cam.size
    o, d, t, nrm = cast_grid(scene, cam)
    hit = np.isfinite(t)
    pts = np.where(hit[:, None], o + np.where(hit, t, 0)[:, None] * d, np.nan)
    to_p = proj.center - np.where(hit[:, None], pts, 0)
    dist = np.linalg.norm(to_p, axis=1)
    ldir = to_p / np.maximum(dist, EPS_MM)[:, None]
    nrm = np.where((np.einsum("ij,ij->i", nrm, d) > 0)[:, None], -nrm, nrm)  # face camera
    cos_l = np.einsum("ij,ij->i", nrm, ldir)
    uvp, zp = proj.project(np.where(hit[:, None], pts, 0))
    pw, ph = proj.size
    inside = (zp > 0) & (uvp[:, 0] >= 0) & (uvp[:, 0] <= pw - 1)
    inside &= (uvp[:, 1] >= 0) & (uvp[:, 1] <= ph - 1)
    lit = hit & inside & (cos_l > 0)
    idx = np.nonzero(lit)[0]
    if idx.size and any(isinstance(s, Mesh) for s in scene):
        lit[idx[~_shadow_map_lit(scene, proj, pts[idx], uvp[idx], zp[idx])]] = False
    elif idx.size:
        start = pts[idx] + ldir[idx] * 1e-3
        ts, _ = cast(scene, start, ldir[idx])
        lit[idx[ts < dist[idx] - 2e-3]] = False
    _, zc = cam.project(np.where(hit[:, None], pts, 0))
    depth = np.where(hit, zc, np.nan)
    truth = Truth(
        points=pts.reshape(h, w, 3),
        depth=depth.reshape(h, w),
        lit=lit.reshape(h, w),
        proj_uv=uvp.reshape(h, w, 2),
    )
    shade = np.where(lit, cos_l, 0.0).reshape(h, w)
    return truth, shade


def _shadow_map_lit(scene, proj: Camera, pts, uvp, zp) -> np.ndarray:
    """Shadow mapping: lit where the point is the projector's nearest surface (within
    ``SHADOW_TOLERANCE_MM``), using a depth map rendered from the projector."""
    pw, ph = proj.size
    sw, sh = max(int(pw * SHADOW_MAP_SCALE), 2), max(int(ph * SHADOW_MAP_SCALE), 2)
    K = proj.K.copy()
    K[0, :] *= sw / pw
    K[1, :] *= sh / ph
    small = Camera(K, (sw, sh), proj.R, proj.t)
    _, d, t, _ = cast_grid(scene, small)
    dcam = d @ small.R.T
    zbuf = (t * dcam[:, 2]).reshape(sh, sw)
    su = np.clip(np.rint(uvp[:, 0] * sw / pw), 0, sw - 1).astype(int)
    sv = np.clip(np.rint(uvp[:, 1] * sh / ph), 0, sh - 1).astype(int)
    return zp <= zbuf[sv, su] + SHADOW_TOLERANCE_MM


def render(
    scene,
    cam: Camera,
    proj: Camera,
    patterns: np.ndarray,
    *,
    light: Lighting | None = None,
    seed: int = 0,
    geom: tuple[Truth, np.ndarray] | None = None,
) -> tuple[np.ndarray, Truth]:
    """Capture each projector pattern with the virtual camera.

    Parameters
    ----------
    scene : sequence of Plane | Sphere | Mesh
    cam, proj : Camera
        Camera and projector (``proj.size`` must match the patterns).
    patterns : (n, proj_rows, proj_cols) uint8
    geom : optional output of :func:`geometry` to reuse for several pattern sets.

    Returns
    -------
    images : (n, rows, cols) uint8 (or uint16 for bits > 8)
    truth : Truth
    """
    import cv2

    light = light or Lighting()
    pats = np.asarray(patterns)
    if pats.ndim != 3 or pats.shape[1:] != (proj.size[1], proj.size[0]):
        raise InputError(
            f"patterns must be (n, {proj.size[1]}, {proj.size[0]}) for the projector, "
            f"got {pats.shape}"
        )
    truth, shade = geom if geom is not None else geometry(scene, cam, proj)
    hit = np.isfinite(truth.depth)
    mapx = np.where(truth.lit, truth.proj_uv[..., 0], -1).astype(np.float32)
    mapy = np.where(truth.lit, truth.proj_uv[..., 1], -1).astype(np.float32)
    rng = np.random.default_rng(seed)
    top = 2**light.bits - 1
    out = []
    for pat in pats:
        emitted = (pat.astype(np.float32) / 255.0) ** light.gamma
        seen = cv2.remap(emitted, mapx, mapy, cv2.INTER_LINEAR, borderValue=0.0)
        radiance = light.albedo * (light.ambient + seen * shade) * hit
        img = light.gain * radiance + rng.normal(0.0, light.noise, radiance.shape)
        out.append(np.clip(np.rint(img), 0, top))
    dtype = np.uint8 if light.bits <= 8 else np.uint16
    return np.stack(out).astype(dtype), truth

"""Scans against the model skin: reading, units from extent, trimmed rigid ICP, mirror check.

A scan is a point cloud or a mesh (PLY/STL/OBJ through trimesh; a mesh's vertices are its
points). Registration is point-to-plane ICP on a dense sampling of the skin (a k-d tree of
surface samples with their face normals), trimmed: each iteration keeps the ``trim`` share of
scan points closest to the skin, so parts of the scan the model lacks (the floor, the leg above
the model's cut) and parts of the skin the scan lacks (the sole) do not pull the fit. Several
starts (as given, and principal axes with every proper sign choice) are tried and the lowest
trimmed RMS wins.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Units a scan may come in: name -> mm per unit.
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
#: A scan's extent must match the skin's within this factor, in the detected unit.
UNIT_TOLERANCE = 2.0
#: Skin samples per mm^2 for the ICP target (about 0.7 mm apart).
SAMPLES_PER_MM2 = 2.0
#: Scan points used by ICP (a deterministic subsample; the transform applies to all): a coarse
#: pass from every start, then the best start refined.
COARSE_POINTS, COARSE_ITERATIONS, ICP_POINTS = 400, 10, 8000
#: A scan point within this of the registered skin (mm) counts as overlapping.
OVERLAP_MM = 2.0
#: Fewest overlapping scan points (share) for a registration to count.
MIN_OVERLAP = 0.5
#: A mirrored scan is taken when its trimmed RMS is below this share of the unmirrored one.
MIRROR_RATIO = 0.7


@dataclass(frozen=True)
class Scan:
    """Scan points in mm (after unit detection): ``points`` (n, 3), ``unit`` found, ``path``."""

    points: np.ndarray
    unit: str
    path: str


@dataclass(frozen=True)
class Registration:
    """A rigid fit scan -> skin: ``x_skin = R @ x_scan + t``.

    Attributes
    ----------
    R : (3, 3) float
        Rotation (or a reflection times a rotation when ``mirrored``).
    t : (3,) float, mm
    rms : float
        Trimmed point-to-surface RMS (mm).
    overlap : float
        Share of scan points within :data:`OVERLAP_MM` of the skin.
    mirrored : bool
        The scan was mirrored (a scan of the other foot).
    iterations : int
    """

    R: np.ndarray
    t: np.ndarray
    rms: float
    overlap: float
    mirrored: bool
    iterations: int

    def apply(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, float) @ self.R.T + self.t


def read_points(path: str | Path) -> np.ndarray:
    """Points (n, 3) of a PLY/STL/OBJ file (cloud or mesh vertices), in the file's units."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: scan file not found")
    if path.suffix.lower() not in (".ply", ".stl", ".obj"):
        raise InputError(f"{path}: scans must be .ply, .stl or .obj, got {path.suffix!r}")
    try:
        obj = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types for broken files
        raise InputError(f"{path}: cannot read the scan: {exc}") from exc
    if isinstance(obj, trimesh.Scene):
        geoms = list(obj.geometry.values())
        pts = np.vstack([np.asarray(g.vertices) for g in geoms]) if geoms else np.zeros((0, 3))
    else:
        pts = np.asarray(obj.vertices, float)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 100:
        raise InputError(f"{path}: {len(pts)} points; a scan needs at least 100")
    return pts


def _extent(points: np.ndarray) -> float:
    """Robust size (mm or scan units): the 1-99 % range along the main axis."""
    c = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 20000)], full_matrices=False)
    a = c @ vt[0]
    lo, hi = np.percentile(a, [1, 99])
    return float(hi - lo)


def detect_units(points: np.ndarray, skin_vertices: np.ndarray, where: str) -> tuple[str, float]:
    """The unit of a scan from its extent against the skin's: (unit, mm per unit).

    A partial scan spans less than the whole skin, so the unit whose scale brings the extent
    ratio closest to 1 (on a log scale) is taken, if within :data:`UNIT_TOLERANCE`.
    """
    ratio = _extent(points) / _extent(skin_vertices)
    best = min(UNITS, key=lambda u: abs(np.log(ratio * UNITS[u])))
    r = ratio * UNITS[best]
    if not 1 / UNIT_TOLERANCE <= r <= UNIT_TOLERANCE:
        raise InputError(
            f"{where}: scan extent {_extent(points):.4g} (file units) matches the model skin "
            f"({_extent(skin_vertices):.4g} mm) in no unit of {', '.join(UNITS)}"
        )
    return best, UNITS[best]


def read_scan(path: str | Path, skin_vertices: np.ndarray) -> Scan:
    """Read a scan and bring it to mm (unit detected from extent, logged when not mm)."""
    pts = read_points(path)
    unit, scale = detect_units(pts, skin_vertices, str(path))
    if unit != "mm":
        log.warning("%s: scan taken to be in %s (extent), scaled x %g to mm", path, unit, scale)
    return Scan(pts * scale, unit, str(path))


@dataclass(frozen=True)
class Target:
    """A skin sampled densely for ICP: points (k, 3), their face normals (k, 3), a k-d tree."""

    points: np.ndarray
    normals: np.ndarray
    tree: object


def target(vertices: np.ndarray, faces: np.ndarray, seed: int = 0) -> Target:
    """Dense samples of a triangle surface (plus its vertices) with face normals."""
    import trimesh
    from scipy.spatial import cKDTree

    m = trimesh.Trimesh(vertices, faces, process=False)
    n = int(SAMPLES_PER_MM2 * m.area)
    pts, fi = trimesh.sample.sample_surface(m, n, seed=seed)
    fn = np.asarray(m.face_normals)
    return Target(np.asarray(pts), fn[fi], cKDTree(pts))


def _subsample(points: np.ndarray, n: int) -> np.ndarray:
    if len(points) <= n:
        return points
    idx = np.random.default_rng(0).choice(len(points), n, replace=False)
    return points[np.sort(idx)]


def _kabsch_point_plane(src, dst, nrm):
    """Small-angle point-to-plane step: (R, t) minimising sum((R src + t - dst) . n)^2."""
    A = np.hstack([np.cross(src, nrm), nrm])
    b = np.einsum("ij,ij->i", dst - src, nrm)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    w, t = x[:3], x[3:]
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3), t
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    return R, t


def icp(
    points: np.ndarray,
    tgt: Target,
    R0: np.ndarray,
    t0: np.ndarray,
    *,
    trim: float = 0.85,
    iterations: int = 60,
    tol_mm: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Trimmed point-to-plane ICP from (R0, t0); returns (R, t, trimmed RMS mm, iterations)."""
    R, t = np.asarray(R0, float), np.asarray(t0, float)
    rms, it = np.inf, 0
    for it in range(1, iterations + 1):  # noqa: B007 (reported)
        x = points @ R.T + t
        _, j = tgt.tree.query(x)
        d = np.einsum("ij,ij->i", x - tgt.points[j], tgt.normals[j])
        keep = np.argsort(np.abs(d))[: max(6, int(trim * len(d)))]
        dR, dt = _kabsch_point_plane(x[keep], tgt.points[j[keep]], tgt.normals[j[keep]])
        R, t = dR @ R, dR @ t + dt
        new = float(np.sqrt(np.mean(d[keep] ** 2)))
        step = float(np.linalg.norm(dt)) + float(np.linalg.norm(dR - np.eye(3))) * 100.0
        if step < tol_mm and abs(rms - new) < tol_mm:
            rms = new
            break
        rms = new
    return R, t, rms, it


def _starts(points: np.ndarray, skin: np.ndarray):
    """Initial transforms: as given, then principal axes matched with every proper sign."""
    yield np.eye(3), np.zeros(3)
    cs, ck = points.mean(axis=0), skin.mean(axis=0)
    _, _, vs = np.linalg.svd(points - cs, full_matrices=False)
    _, _, vk = np.linalg.svd(skin - ck, full_matrices=False)
    for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        S = np.diag([sx, sy, sx * sy])
        R = vk.T @ S @ vs
        if np.linalg.det(R) < 0:
            R = vk.T @ np.diag([sx, sy, -sx * sy]) @ vs
        yield R, ck - R @ cs


def distances(points: np.ndarray, tgt: Target) -> np.ndarray:
    """Point-to-plane distance (n,) mm of points to the nearest skin sample (signed, + out)."""
    _, j = tgt.tree.query(points)
    return np.einsum("ij,ij->i", points - tgt.points[j], tgt.normals[j])


def register(
    scan: Scan, tgt: Target, skin_vertices: np.ndarray, *, trim: float = 0.85
) -> Registration:
    """Rigidly register a scan to the skin; checks overlap and tries the mirror image.

    Raises
    ------
    InputError
        When, after registration, fewer than :data:`MIN_OVERLAP` of the scan points lie within
        :data:`OVERLAP_MM` of the skin (the message names the overlap found).
    """
    pts = _subsample(scan.points, ICP_POINTS)
    few = _subsample(pts, COARSE_POINTS)
    c = pts.mean(axis=0)
    best = {}
    for mirrored in (False, True):
        M = np.diag([-1.0, 1.0, 1.0]) if mirrored else np.eye(3)
        src = (pts - c) @ M.T + c  # mirror about the scan's own centre
        src_few = (few - c) @ M.T + c
        coarse = [
            icp(src_few, tgt, R0, t0, trim=trim, iterations=COARSE_ITERATIONS)
            for R0, t0 in _starts(src, skin_vertices)
        ]
        Rc, tc, _, _ = min(coarse, key=lambda r: r[2])
        R, t, rms, it = icp(src, tgt, Rc, tc, trim=trim)
        # x_skin = R (M (x - c) + c) + t
        best[mirrored] = (rms, R @ M, t + R @ (c - M @ c), it)
    unmirrored = best[False]
    mirrored = bool(best[True][0] < MIRROR_RATIO * unmirrored[0])
    rms, R, t, it = best[mirrored]
    x = scan.points @ R.T + t
    d = distances(x, tgt)
    overlap = float(np.mean(np.abs(d) < OVERLAP_MM))
    if overlap < MIN_OVERLAP:
        raise InputError(
            f"{scan.path}: too little overlap to register: {overlap:.0%} of the scan's "
            f"{len(x)} points lie within {OVERLAP_MM} mm of the model skin after the best rigid "
            f"fit (trimmed RMS {rms:.2f} mm); at least {MIN_OVERLAP:.0%} is needed"
        )
    if mirrored:
        log.warning(
            "%s: the mirrored scan fits the skin better (RMS %.2f vs %.2f mm): a scan of the "
            "other foot? It was mirrored",
            scan.path,
            rms,
            unmirrored[0],
        )
    return Registration(R, t, rms, overlap, mirrored, it)

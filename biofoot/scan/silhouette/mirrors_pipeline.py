"""``biofoot scan mirrors MANIFEST.toml``: one snapshot of an object between two mirrors ->
five silhouettes -> epipoles, focal length, mirror angle and the five views
(:mod:`.mirrors`) -> octree visual hull -> points.ply, mesh.ply/stl, mirrors.png,
summary.json.

Manifest (TOML, unknown keys are errors, paths relative to the manifest or ``root``)::

    [images]       files = "snapshot_0.png"  (one snapshot)
    [silhouette]   threshold = 0.12 (fraction of full scale) or "otsu", min_area_px
    [scale]        axis_distance_mm = 1000.0  (camera centre to the mirrors' hinge)
    [hull]         voxel_mm, levels, min_views, bounds (mm, mirror frame; default: from the
                   silhouettes)

The mirror frame: origin on the hinge at the camera's height, z along the hinge (up in the
image), x towards the camera.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import ConfigError, InputError
from biofoot.scan import surface
from biofoot.scan.camera import Camera
from biofoot.scan.silhouette import mirrors as mr
from biofoot.scan.silhouette.hull import carve
from biofoot.scan.views import ManifestReader, bounds_value, read_image, threshold_value

log = logging.getLogger(__name__)

#: outline colours (BGR) of the five views in mirrors.png
COLOURS = ((0, 255, 0), (255, 160, 0), (0, 160, 255), (255, 0, 255), (0, 255, 255))


@dataclass(frozen=True)
class MirrorsManifest:
    path: Path
    images: list[Path]
    threshold: float | None
    min_area_px: int
    axis_distance_mm: float
    voxel: float
    levels: int
    min_views: int
    bounds: np.ndarray | None


def load(path: str | Path, root: str | Path | None = None) -> MirrorsManifest:
    """Parse and check a two-mirror manifest."""
    rd = ManifestReader(path, root)
    path = rd.path
    images, _ = rd.images()
    if len(images) != 1:
        raise ConfigError(
            f"{path} [images] files: expected one snapshot, got {len(images)} "
            "(merging snapshots into ten views is not implemented)"
        )
    st = rd.section("silhouette", optional=True)
    thr = threshold_value(st)
    min_area = st.number("min_area_px", 200, integer=True, check=lambda v: v > 0, expect="> 0")
    st.done()
    sc = rd.section("scale")
    dist = sc.number("axis_distance_mm", check=lambda v: v > 0, expect="> 0 mm")
    sc.done()
    ht = rd.section("hull", optional=True)
    voxel = ht.number("voxel_mm", 2.0, check=lambda v: v > 0, expect="> 0 mm")
    levels = ht.number("levels", 3, integer=True, check=lambda v: 0 <= v <= 8, expect="0..8")
    mv = ht.number("min_views", 5, integer=True, check=lambda v: 1 <= v <= 5, expect="1..5")
    bounds = None
    if ht.has("bounds"):
        bounds = bounds_value(ht)
    ht.done()
    rd.done()
    return MirrorsManifest(path, images, thr, min_area, dist, voxel, levels, mv, bounds)


def _otsu(img: np.ndarray) -> float:
    import cv2

    full = 255.0 if img.dtype == np.uint8 else 65535.0
    g = img.max(axis=2) if img.ndim == 3 else img
    g8 = np.clip(g.astype(np.float64) / full * 255, 0, 255).astype(np.uint8)
    t, _ = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return float(t) / 255.0


def auto_bounds(cams: list[Camera], outl: list[mr.Outline], s: float) -> np.ndarray:
    """A search box (mm) around the object: the silhouette centroids triangulated (linear,
    all five views), padded by the largest silhouette radius at its depth, times 1.3."""
    rows = []
    for cam, o in zip(cams, outl, strict=True):
        u, v = o.centroid * s + [(cam.size[0] - 1) / 2, (cam.size[1] - 1) / 2]
        P = cam.K @ np.column_stack([cam.R, cam.t])
        rows += [u * P[2] - P[0], v * P[2] - P[1]]
    X = np.linalg.svd(np.asarray(rows))[2][-1]
    X = X[:3] / X[3]
    r = 0.0
    for cam, o in zip(cams, outl, strict=True):
        _, z = cam.project(X[None])
        rad = np.linalg.norm(o.hull - o.centroid, axis=1).max() * s
        r = max(r, rad * float(z[0]) / cam.K[0, 0])
    return np.vstack([X - 1.3 * r, X + 1.3 * r])


def reconstruct(m: MirrorsManifest):
    """Calibration, masks and hull of a manifest's snapshot."""
    times = {}
    t0 = time.perf_counter()
    f = m.images[0]
    img = read_image(f, str(m.path))
    h, w = img.shape[:2]
    thr = m.threshold if m.threshold is not None else _otsu(img)
    outl, labels, contours = mr.outlines(img, thr, min_area_px=m.min_area_px, where=str(f))
    times["silhouettes"] = round(time.perf_counter() - t0, 3)
    t0 = time.perf_counter()
    try:
        cal, order = mr.calibrate(outl, (w, h))
    except InputError as exc:
        raise InputError(f"{f}: {exc}") from exc
    times["calibration"] = round(time.perf_counter() - t0, 3)
    s = float(max(w, h))
    cams = cal.cameras(m.axis_distance_mm)
    masks = [labels == i for i in order]
    ordered = [outl[i] for i in order]
    bounds = m.bounds if m.bounds is not None else auto_bounds(cams, ordered, s)
    t0 = time.perf_counter()
    hull = carve(
        list(zip(cams, masks, strict=True)), bounds, m.voxel, levels=m.levels, min_views=m.min_views
    )
    times["carve"] = round(time.perf_counter() - t0, 3)
    mesh = surface.marching_cubes(hull.field, hull.origin, hull.voxel)
    return {
        "image": img,
        "threshold": thr,
        "calibration": cal,
        "order": order,
        "outlines": ordered,
        "contours": [contours[i] for i in order],
        "cameras": cams,
        "masks": masks,
        "bounds": bounds,
        "hull": hull,
        "mesh": mesh,
        "timing_s": times,
    }


def run(manifest, out_dir, *, root=None) -> dict:
    """Self-calibrate and carve a two-mirror snapshot; writes the outputs, returns the
    summary."""
    m = manifest if isinstance(manifest, MirrorsManifest) else load(manifest, root)
    out = Path(out_dir)
    r = reconstruct(m)
    cal, mesh = r["calibration"], r["mesh"]
    _mirrors_png(out / "mirrors.png", r)
    eps = {k: [round(float(x), 4) for x in v] for k, v in cal.epipoles_px.items()}  # homogeneous px
    summary = {
        "scanner": "mirrors",
        "image": str(m.images[0].name),
        "image_size_px": list(r["image"].shape[1::-1][-2:]),
        "threshold": round(float(r["threshold"]), 4),
        "views": list(mr.VIEWS),
        "silhouette_pixels": [int(k.sum()) for k in r["masks"]],
        "focal_px": round(cal.focal_px, 4),
        "mirror_angle_deg": round(cal.opening_deg, 4),
        "closed_form": {k: round(float(v), 4) for k, v in cal.initial.items()},
        "epipoles_px": eps,
        "tangency_rms_px": round(cal.rms_px, 5),
        "axis_distance_mm": m.axis_distance_mm,
        "camera_center_mm": np.round(r["cameras"][0].center, 4).tolist(),
        "bounds_mm": np.round(r["bounds"], 3).tolist(),
        "voxel_mm": r["hull"].voxel,
        "volume_mm3": float(mesh.volume),
        "area_mm2": float(mesh.area),
        "watertight": bool(mesh.is_watertight),
        "bbox_mm": mesh.bounds.tolist(),
        "timing_s": r["timing_s"],
    }
    return surface.write_outputs(out, mesh.vertices, mesh, summary, m.path)


def _mirrors_png(path: Path, r: dict, width: int = 1200) -> None:
    """The snapshot with the five outlines (one colour per view), the outer bitangents of
    the mirror pairs and the epipoles they meet at, on a canvas wide enough to show them."""
    import cv2

    from biofoot.io.atomic import atomic_path

    img = r["image"]
    img = (img / (257.0 if img.dtype == np.uint16 else 1.0)).astype(np.uint8)
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    h, w = img.shape[:2]
    eps = r["calibration"].epipoles_px
    pts = [np.array([0, 0]), np.array([w, h])]
    for e in eps.values():
        if abs(e[2]) > 0 and np.all(np.abs(e[:2]) < 6 * max(w, h)):
            pts.append(e[:2])
    lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
    sc = min((width - 120) / (hi[0] - lo[0]), 1.0)
    lo, hi = lo - 60 / sc, hi + 60 / sc
    cw, ch = int((hi[0] - lo[0]) * sc) + 1, int((hi[1] - lo[1]) * sc) + 1
    canvas = np.full((ch, cw, 3), 40, np.uint8)
    small = cv2.resize(img, (max(1, round(w * sc)), max(1, round(h * sc))))
    ox, oy = round(-lo[0] * sc), round(-lo[1] * sc)
    canvas[oy : oy + small.shape[0], ox : ox + small.shape[1]] = small

    def to(p):
        return (round((p[0] - lo[0]) * sc), round((p[1] - lo[1]) * sc))

    for k, c in enumerate(r["contours"]):
        poly = np.array([to(p) for p in c[:: max(1, len(c) // 400)]], np.int32)
        cv2.polylines(canvas, [poly], True, COLOURS[k], 1)
        cen = c.mean(axis=0)
        cv2.putText(canvas, mr.VIEWS[k], to(cen), cv2.FONT_HERSHEY_SIMPLEX, 0.4, COLOURS[k], 1)
    s = float(max(w, h))
    for name, pairs in mr.MIRROR_PAIRS.items():
        e = eps[name]
        for a, b in pairs:
            for line in mr.outer_bitangents(r["outlines"][a], r["outlines"][b]):
                # the line in px: a (u - cx)/s + b (v - cy)/s + c = 0 -> two far points
                n = line[:2]
                p0 = -line[2] * n * s + [(w - 1) / 2, (h - 1) / 2]
                d = np.array([-n[1], n[0]]) * 8 * max(w, h)
                cv2.line(canvas, to(p0 - d), to(p0 + d), (0, 0, 200), 1, cv2.LINE_AA)
        if abs(e[2]) > 0 and np.all(np.abs(e[:2]) < 6 * max(w, h)):
            cv2.circle(canvas, to(e[:2]), 6, (0, 0, 255), 2)
            cv2.putText(
                canvas, name, to(e[:2] + 10 / sc), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1
            )
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), canvas)

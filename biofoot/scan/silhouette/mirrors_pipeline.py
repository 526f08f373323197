"""``biofoot scan mirrors MANIFEST.toml``: one or two snapshots of an object between two
mirrors -> five silhouettes each -> epipoles, focal length, mirror angle and the five views
(:mod:`.mirrors`) -> (two snapshots: ten views in one frame) -> octree visual hull ->
points.ply, mesh.ply/stl, mirrors.png (mirrors_1.png), summary.json.

Manifest (TOML, unknown keys are errors, paths relative to the manifest or ``root``)::

    [images]       files = "snapshot_*.png"  (one or two snapshots, the camera moved),
                   masks = "mask_*.png" (optional: silhouettes drawn by hand, > 0 inside)
    [camera]       principal_point_px = [cx, cy] (optional; default the image centre)
    [silhouette]   threshold = 0.12 (fraction of full scale) or "otsu", min_area_px
    [scale]        axis_distance_mm = 1000.0  (first snapshot's camera centre to the hinge)
    [hull]         voxel_mm, levels, min_views, bounds (mm, wedge frame; default: from the
                   silhouettes)

The wedge frame: origin on the hinge at the (first) camera's height, z along the hinge (up
in the image), x along the bisector of the mirror wedge.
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
    masks: list[Path] | None
    principal: tuple[float, float] | None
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
    images, more = rd.images(("masks",))
    masks = more["masks"]
    if masks is not None and len(masks) != len(images):
        raise ConfigError(f"{path} [images] masks: {len(masks)} masks for {len(images)} images")
    if len(images) not in (1, 2):
        raise ConfigError(
            f"{path} [images] files: expected one or two snapshots, got {len(images)}"
        )
    ct = rd.section("camera", optional=True)
    principal = ct.vector("principal_point_px", 2, None)
    ct.done()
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
    mv = ht.number("min_views", 5, integer=True, check=lambda v: 1 <= v <= 10, expect="1..10")
    bounds = None
    if ht.has("bounds"):
        bounds = bounds_value(ht)
    ht.done()
    rd.done()
    return MirrorsManifest(
        path, images, masks, principal, thr, min_area, dist, voxel, levels, mv, bounds
    )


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


def _snapshot(m: MirrorsManifest, k: int) -> dict:
    """Silhouettes and self-calibration of snapshot ``k``."""
    t0 = time.perf_counter()
    f = m.images[k]
    img = read_image(f, str(m.path))
    h, w = img.shape[:2]
    src, thr = img, m.threshold if m.threshold is not None else _otsu(img)
    if m.masks is not None:  # the silhouettes as drawn: > 0 inside
        f = m.masks[k]
        mask = read_image(f, str(m.path))
        mask = mask.max(axis=2) if mask.ndim == 3 else mask
        if mask.shape != (h, w):
            raise InputError(f"{f}: mask is {mask.shape[1]} x {mask.shape[0]} px, image {w} x {h}")
        src, thr = (mask > 0).astype(np.uint8) * 255, 0.5
    if m.principal is not None and not (0 <= m.principal[0] < w and 0 <= m.principal[1] < h):
        raise InputError(
            f"{m.path} [camera] principal_point_px: {list(m.principal)} lies outside the "
            f"{w} x {h} px image {m.images[k].name}"
        )
    outl, labels, contours = mr.outlines(
        src, thr, min_area_px=m.min_area_px, where=str(f), principal=m.principal
    )
    t1 = time.perf_counter()
    try:
        cal, order = mr.calibrate(outl, (w, h), principal=m.principal)
    except InputError as exc:
        raise InputError(f"{f}: {exc}") from exc
    return {
        "file": m.images[k],
        "image": img,
        "threshold": thr,
        "calibration": cal,
        "outlines": [outl[i] for i in order],
        "contours": [contours[i] for i in order],
        "masks": [labels == i for i in order],
        "timing_s": {
            "silhouettes": round(t1 - t0, 3),
            "calibration": round(time.perf_counter() - t1, 3),
        },
    }


def reconstruct(m: MirrorsManifest):
    """Calibration, masks and hull of a manifest's snapshot(s)."""
    snaps = [_snapshot(m, k) for k in range(len(m.images))]
    times = {}
    for k, sn in enumerate(snaps):
        times.update({f"{name}_{k}": v for name, v in sn["timing_s"].items()})
    cal0 = snaps[0]["calibration"]
    merged = None
    if len(snaps) == 1:
        R, t = mr.wedge_frame(cal0)
        rt = mr._snapshot_cameras(cal0, R, t, m.axis_distance_mm, 0.0)
        cams = [Camera(cal0.K, cal0.size, R, t) for R, t in rt]
    else:
        t0 = time.perf_counter()
        cams, merged = mr.merge(
            [sn["calibration"] for sn in snaps],
            [sn["outlines"] for sn in snaps],
            m.axis_distance_mm,
        )
        times["merge"] = round(time.perf_counter() - t0, 3)
    masks = [mk for sn in snaps for mk in sn["masks"]]
    s = float(max(cal0.size))
    bounds = m.bounds if m.bounds is not None else auto_bounds(cams[:5], snaps[0]["outlines"], s)
    t0 = time.perf_counter()
    hull = carve(
        list(zip(cams, masks, strict=True)), bounds, m.voxel, levels=m.levels, min_views=m.min_views
    )
    times["carve"] = round(time.perf_counter() - t0, 3)
    mesh = surface.marching_cubes(hull.field, hull.origin, hull.voxel)
    return {
        "snapshots": snaps,
        "cameras": cams,
        "merge": merged,
        "bounds": bounds,
        "hull": hull,
        "mesh": mesh,
        "timing_s": times,
    }


def _snapshot_summary(sn: dict) -> dict:
    cal = sn["calibration"]
    return {
        "image": str(Path(sn["file"]).name),
        "image_size_px": list(sn["image"].shape[1::-1][-2:]),
        "threshold": round(float(sn["threshold"]), 4),
        "silhouette_pixels": [int(k.sum()) for k in sn["masks"]],
        "focal_px": round(cal.focal_px, 4),
        "mirror_angle_deg": round(cal.opening_deg, 4),
        "closed_form": {k: round(float(v), 4) for k, v in cal.initial.items()},
        "epipoles_px": {k: [round(float(x), 4) for x in v] for k, v in cal.epipoles_px.items()},
        "tangency_rms_px": round(cal.rms_px, 5),
    }


def run(manifest, out_dir, *, root=None) -> dict:
    """Self-calibrate and carve a two-mirror capture; writes the outputs, returns the
    summary."""
    m = manifest if isinstance(manifest, MirrorsManifest) else load(manifest, root)
    out = Path(out_dir)
    r = reconstruct(m)
    mesh = r["mesh"]
    snaps = [_snapshot_summary(sn) for sn in r["snapshots"]]
    for k, sn in enumerate(r["snapshots"]):
        _mirrors_png(out / ("mirrors.png" if k == 0 else f"mirrors_{k}.png"), sn)
    summary = {
        "scanner": "mirrors",
        "views": len(r["cameras"]),
        "view_names": list(mr.VIEWS),
        **{k: snaps[0][k] for k in ("focal_px", "mirror_angle_deg", "tangency_rms_px")},
        "snapshots": snaps,
        "axis_distance_mm": m.axis_distance_mm,
        "camera_centers_mm": [np.round(c.center, 4).tolist() for c in r["cameras"][::5]],
        "bounds_mm": np.round(r["bounds"], 3).tolist(),
        "voxel_mm": r["hull"].voxel,
        "volume_mm3": float(mesh.volume),
        "area_mm2": float(mesh.area),
        "watertight": bool(mesh.is_watertight),
        "bbox_mm": mesh.bounds.tolist(),
        "timing_s": r["timing_s"],
    }
    if r["merge"] is not None:
        summary["merge"] = {
            k: (round(v, 5) if isinstance(v, float) else v) for k, v in r["merge"].items()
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

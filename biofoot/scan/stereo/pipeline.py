"""``biofoot scan stereo MANIFEST.toml``: calibrated views of skin markers -> sub-pixel
marker centres -> epipolar tracks -> DLT + nonlinear refinement -> three-stage outlier
filter -> Delaunay surface (or a watertight hull) -> points.ply, mesh.ply/stl,
markers.png, summary.json.

Manifest tables: ``[images] files``; ``[calibration]`` (as silhouette: middlebury/opencv);
``[markers] polarity, threshold, min_area_px, max_area_px``; ``[match] epipolar_px,
support_px, min_support``; ``[filter] max_rms_px, min_views, neighbours, std_ratio``;
``[surface] max_edge_mm, watertight``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from biofoot.errors import ConfigError, InputError
from biofoot.scan import surface
from biofoot.scan.stereo import markers as mk
from biofoot.scan.stereo import triangulate as tr
from biofoot.scan.views import ManifestReader, read_image, threshold_value


def load(path: str | Path, root=None) -> dict:
    """Parse and check a stereo manifest into a plain dict of checked values."""
    rd = ManifestReader(path, root)
    path = rd.path
    images, _ = rd.images()
    if len(images) < 2:
        raise ConfigError(
            f"{path} [images] files: stereo needs at least two views, got {len(images)}"
        )
    views = rd.views(images)
    pos = {"check": lambda v: v > 0, "expect": "> 0"}
    mt = rd.section("markers", optional=True)
    thr = threshold_value(mt, otsu=False)
    marker = {
        "polarity": mt.string("polarity", "dark", choices=("dark", "bright")),
        "threshold": thr,
        "min_area_px": mt.number("min_area_px", 4, integer=True, **pos),
        "max_area_px": mt.number("max_area_px", 400, integer=True, **pos),
    }
    mt.done()
    at = rd.section("match", optional=True)
    match = {
        "epipolar_px": at.number("epipolar_px", 1.5, **pos),
        "support_px": at.number("support_px", 1.5, **pos),
        "min_support": at.number(
            "min_support", 3, integer=True, check=lambda v: v >= 2, expect=">= 2 views"
        ),
    }
    at.done()
    ft = rd.section("filter", optional=True)
    filt = {
        "max_rms_px": ft.number("max_rms_px", 1.0, **pos),
        "min_views": ft.number("min_views", 2, integer=True, check=lambda v: v >= 2, expect=">= 2"),
        "neighbours": ft.number("neighbours", 6, integer=True, **pos),
        "std_ratio": ft.number("std_ratio", 3.0, **pos),
    }
    ft.done()
    st = rd.section("surface", optional=True)
    surf = {
        "max_edge_mm": st.number("max_edge_mm", 40.0, **pos),
        "watertight": st.boolean("watertight", False),
    }
    st.done()
    rd.done()
    return {
        "path": path,
        "views": views,
        "markers": marker,
        "match": match,
        "filter": filt,
        "surface": surf,
    }


def run(manifest, out_dir, *, root=None) -> dict:
    """Reconstruct the markers of a manifest; writes the outputs, returns the summary."""
    m = manifest if isinstance(manifest, dict) else load(manifest, root)
    out = Path(out_dir)
    times = {}
    t0 = time.perf_counter()
    cams = [v.camera for v in m["views"]]
    uv, imgs = [], []
    for v in m["views"]:
        img = read_image(v.path, str(m["path"]))
        if img.shape[:2][::-1] != v.camera.size:
            raise InputError(
                f"{v.path}: image is {img.shape[1]} x {img.shape[0]} px, "
                f"calibration {v.camera.size}"
            )
        imgs.append(img)
        uv.append(tr.undistorted(v.camera, mk.detect(img, where=str(v.path), **m["markers"])))
    times["detect"] = round(time.perf_counter() - t0, 4)
    t0 = time.perf_counter()
    index = tr.match(cams, uv, **m["match"])
    tr.check_tracks(index, [v.path.name for v in m["views"]], m["match"]["min_support"])
    times["match"] = round(time.perf_counter() - t0, 4)
    t0 = time.perf_counter()
    tracks = tr.refine(cams, uv, index)
    times["triangulate"] = round(time.perf_counter() - t0, 4)
    keep, rejected = tr.outlier_filter(tracks, **m["filter"])
    pts = tracks.points[keep]
    if len(pts) < 4:
        raise InputError(f"{m['path']}: only {len(pts)} markers survive the outlier filter")
    t0 = time.perf_counter()
    import trimesh

    if m["surface"]["watertight"]:
        mesh = trimesh.convex.convex_hull(pts)
    else:
        faces = surface.delaunay_surface(pts, max_edge=m["surface"]["max_edge_mm"])
        mesh = trimesh.Trimesh(pts, faces, process=False)
    times["surface"] = round(time.perf_counter() - t0, 4)
    _markers_png(out / "markers.png", imgs, uv, cams, tracks, keep)
    summary = {
        "scanner": "stereo",
        "views": len(cams),
        "markers_detected": [len(u) for u in uv],
        "tracks": len(index),
        "points": int(keep.sum()),
        "rejected": rejected,
        "views_per_point_mean": float(tracks.views_per_point[keep].mean()),
        "reprojection_rms_px": float(np.sqrt(np.mean(tracks.rms_px[keep] ** 2))),
        "faces": len(mesh.faces),
        "timing_s": times,
    }
    return surface.write_outputs(out, pts, mesh, summary, m["path"])


def _markers_png(path: Path, imgs, uv, cams, tracks, keep, cols: int = 4, width: int = 320):
    """Montage: detected markers (green) and reprojected kept points (red crosses)."""
    import cv2

    from biofoot.io.atomic import atomic_path

    tiles = []
    for img, u, cam in zip(imgs, uv, cams, strict=True):
        im = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
        im = (im / (257.0 if im.dtype == np.uint16 else 1.0)).astype(np.uint8)
        s = width / im.shape[1]
        im = cv2.resize(im, (width, round(im.shape[0] * s)), interpolation=cv2.INTER_AREA)
        for p in u:
            cv2.circle(im, (round(p[0] * s), round(p[1] * s)), 4, (0, 255, 0), 1)
        q, _ = cam.project(tracks.points[keep])
        for p in q[np.isfinite(q).all(axis=1)]:
            cv2.drawMarker(im, (round(p[0] * s), round(p[1] * s)), (0, 0, 255), cv2.MARKER_CROSS, 5)
        tiles.append(im)
    th = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)]
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), np.vstack(rows))

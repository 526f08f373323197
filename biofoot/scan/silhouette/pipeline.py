"""``biofoot scan silhouette MANIFEST.toml``: calibrated views -> silhouettes -> octree
visual hull -> marching cubes -> points.ply, mesh.ply/stl, masks/*.png, views.png,
summary.json.

Manifest (TOML, unknown keys are errors, paths relative to the manifest or ``root``)::

    [images]       files = "dinoSR*.png"  (glob or list), masks = "masks/*.png" (optional)
    [calibration]  format = "middlebury" | "opencv", file / files, mm_per_unit, keys
    [silhouette]   threshold = 0.19 (fraction of full scale) or "otsu", dilate_px, erode_px
    [hull]         bounds = [[x, y, z], [x, y, z]] mm, voxel_mm, levels, min_views,
                   exact_voxel_mm (optional: the containment-exact route, octree cells down
                   to this size, voxel_mm / exact_voxel_mm a power of two; see
                   :mod:`biofoot.scan.silhouette.exact`)
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import ConfigError, InputError
from biofoot.scan import surface
from biofoot.scan.silhouette.hull import carve
from biofoot.scan.silhouette.masks import silhouette
from biofoot.scan.views import ManifestReader, View, bounds_value, read_image, threshold_value

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SilhouetteManifest:
    path: Path
    views: list[View]
    masks: list[Path] | None
    threshold: float | None
    dilate_px: int
    erode_px: int
    bounds: np.ndarray
    voxel: float
    levels: int
    min_views: int
    exact_voxel: float | None = None


def load(path: str | Path, root: str | Path | None = None) -> SilhouetteManifest:
    """Parse and check a silhouette manifest."""
    rd = ManifestReader(path, root)
    path = rd.path
    images, more = rd.images(("masks",))
    masks = more["masks"]
    if masks is not None and len(masks) != len(images):
        raise ConfigError(f"{path} [images] masks: {len(masks)} masks for {len(images)} images")
    views = rd.views(images)
    st = rd.section("silhouette", optional=True)
    thr = threshold_value(st)
    nonneg = {"integer": True, "check": lambda v: v >= 0, "expect": ">= 0 px"}
    dil = st.number("dilate_px", 0, **nonneg)
    ero = st.number("erode_px", 0, **nonneg)
    st.done()
    ht = rd.section("hull")
    bounds = bounds_value(ht)
    voxel = ht.number("voxel_mm", 1.0, check=lambda v: v > 0, expect="> 0 mm")
    levels = ht.number("levels", 3, integer=True, check=lambda v: 0 <= v <= 8, expect="0..8")
    mv = ht.number("min_views", 2, integer=True, check=lambda v: v >= 1, expect=">= 1")
    exact = ht.number(
        "exact_voxel_mm",
        None,
        check=lambda v: v > 0 and _power_of_two(voxel / v),
        expect=f"> 0 mm with voxel_mm ({voxel}) / exact_voxel_mm a power of two 1..256",
    )
    ht.done()
    rd.done()
    return SilhouetteManifest(
        path,
        views,
        masks,
        thr,
        dil,
        ero,
        bounds,
        voxel,
        levels,
        mv,
        exact,
    )


def _power_of_two(ratio: float) -> bool:
    k = round(float(np.log2(ratio))) if ratio >= 1 else -1
    return 0 <= k <= 8 and abs(2**k - ratio) <= 1e-9 * ratio


def view_masks(m: SilhouetteManifest) -> list[np.ndarray]:
    """One silhouette per view (read from the mask PNGs, or thresholded)."""
    out = []
    for k, v in enumerate(m.views):
        if m.masks is not None:
            mask = read_image(m.masks[k], str(m.path))
            mask = (mask.max(axis=2) if mask.ndim == 3 else mask) > 0
            if mask.shape[::-1] != v.camera.size:
                raise InputError(f"{m.masks[k]}: mask is {mask.shape[::-1]}, image {v.camera.size}")
            if mask.sum() == 0:
                raise InputError(f"{m.masks[k]}: no silhouette (the mask is empty)")
        else:
            img = read_image(v.path, str(m.path))
            mask = silhouette(
                img,
                threshold=m.threshold,
                dilate_px=m.dilate_px,
                erode_px=m.erode_px,
                where=str(v.path),
            )
        out.append(mask)
    return out


def reconstruct(m: SilhouetteManifest, voxel: float | None = None, exact: float | None = None):
    """Silhouettes, hull and mesh of a manifest: ``(masks, Hull, trimesh, timing_s)``.

    ``voxel`` and ``exact`` (mm) override the manifest's ``voxel_mm`` and
    ``exact_voxel_mm``; with an exact voxel the hull is the raised field of
    :func:`~biofoot.scan.silhouette.exact.exact_hull` and the mesh holds every point inside
    all silhouettes.
    """
    times = {}
    t0 = time.perf_counter()
    masks = view_masks(m)
    times["silhouettes"] = round(time.perf_counter() - t0, 3)
    vox = float(voxel) if voxel is not None else m.voxel
    fine = exact if exact is not None else (m.exact_voxel if voxel is None else None)
    pairs = [(v.camera, mk) for v, mk in zip(m.views, masks, strict=True)]
    t0 = time.perf_counter()
    if fine is not None:
        from biofoot.scan.silhouette.exact import exact_hull

        hull, mesh, _ = exact_hull(
            pairs, m.bounds, vox, float(fine), levels=m.levels, min_views=m.min_views
        )
        times["exact_hull"] = round(time.perf_counter() - t0, 3)
        return masks, hull, mesh, times
    hull = carve(pairs, m.bounds, vox, levels=m.levels, min_views=m.min_views)
    times["carve"] = round(time.perf_counter() - t0, 3)
    t0 = time.perf_counter()
    mesh = surface.marching_cubes(hull.field, hull.origin, hull.voxel)
    times["marching_cubes"] = round(time.perf_counter() - t0, 3)
    return masks, hull, mesh, times


def run(manifest: str | Path | SilhouetteManifest, out_dir: str | Path, *, root=None, voxel=None):
    """Carve the hull of a manifest's views; writes the outputs, returns the summary.

    ``voxel`` (mm) overrides the manifest's ``voxel_mm`` (a quick look: the plain field
    route, without ``exact_voxel_mm``).
    """
    import cv2

    m = manifest if isinstance(manifest, SilhouetteManifest) else load(manifest, root)
    out = Path(out_dir)
    masks, hull, mesh, times = reconstruct(m, voxel)
    vox = hull.voxel
    from biofoot.io.atomic import atomic_path

    for v, mk in zip(m.views, masks, strict=True):
        with atomic_path(out / "masks" / f"{v.path.stem}.png") as tmp:
            cv2.imwrite(str(tmp), mk.astype(np.uint8) * 255)
    _views_png(out / "views.png", m.views, masks, mesh)
    summary = {
        "scanner": "silhouette",
        "views": len(m.views),
        "voxel_mm": vox,
        "exact_voxel_mm": m.exact_voxel if voxel is None else None,
        "grid": list(hull.field.shape),
        "samples_evaluated": hull.evaluated,
        "volume_mm3": float(mesh.volume),
        "area_mm2": float(mesh.area),
        "watertight": bool(mesh.is_watertight),
        "bbox_mm": mesh.bounds.tolist(),
        "mask_pixels": [int(mk.sum()) for mk in masks],
        "timing_s": times,
    }
    return surface.write_outputs(out, mesh.vertices, mesh, summary, m.path)


def _views_png(path: Path, views, masks, mesh, cols: int = 4, width: int = 320) -> None:
    """Montage: each image with its silhouette outline (green) and the hull's vertices
    projected back (red)."""
    import cv2

    from biofoot.io.atomic import atomic_path

    tiles = []
    for v, mk in zip(views, masks, strict=True):
        img = read_image(v.path, "views.png")
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
        img = (img / (257.0 if img.dtype == np.uint16 else 1.0)).astype(np.uint8)
        uv, _ = v.camera.project(mesh.vertices)
        h, w = mk.shape
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        ui = np.round(uv[ok]).astype(int)
        img[ui[:, 1].clip(0, h - 1), ui[:, 0].clip(0, w - 1)] = (0, 0, 255)
        cnt, _ = cv2.findContours(mk.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, cnt, -1, (0, 255, 0), 1)
        s = width / w
        tiles.append(cv2.resize(img, (width, round(h * s)), interpolation=cv2.INTER_AREA))
    th = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)]
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), np.vstack(rows))

"""Run a scan manifest end to end: decode, reconstruct, write points.ply, depth.png,
summary.json (valid pixels, rejected pixels by reason, timing per stage)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.io.atomic import write_json, write_text
from biofoot.scan import calibio, cloud
from biofoot.scan.fpp.decode import decode, read_images
from biofoot.scan.fpp.manifest import Manifest, load_manifest
from biofoot.viz import rules

log = logging.getLogger(__name__)

BACKGROUND_TOLERANCE = 3  # grey levels: object and reference captures agree (noise)
BACKGROUND_MARGIN_PX = 4  # erosion of that region, away from object edges and shadows


class _Clock:
    """Stage timings; also collects each role's :class:`Decoded` (for ``--save-phase``)."""

    def __init__(self):
        self.times: dict[str, float] = {}
        self.decoded: dict = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = round(self.times.get(name, 0.0) + now - self._t, 4)
        self._t = now


def _decode_role(m: Manifest, role: str, clock: _Clock):
    imgs = read_images(m.images[role], f"{m.path} [images] {role}")
    clock.lap("read")
    d = decode(
        imgs,
        m.pattern,
        min_modulation=m.min_modulation,
        saturation=m.saturation,
        gray_min_contrast=m.gray_min_contrast,
        min_intensity=m.min_intensity,
        what=f"{m.path} [images] {role}",
    )
    clock.lap("phase+unwrap")
    clock.decoded[role] = d
    return imgs, d


def run(
    manifest: Manifest | str | Path,
    out_dir: str | Path,
    *,
    root: str | Path | None = None,
    save_phase: bool = False,
):
    """Process one manifest; returns (and writes) the summary dictionary.

    ``root`` overrides the manifest's data folder (see :func:`load_manifest`);
    ``save_phase`` also writes each decoded role's absolute phase, fringe order, modulation
    and mask (:func:`write_phase`; always on for ``method = "decode"``).
    """
    m = manifest if isinstance(manifest, Manifest) else load_manifest(manifest, root)
    out = Path(out_dir)
    clock = _Clock()
    from biofoot import __version__

    summary: dict = {"manifest": str(m.path), "method": m.method, "biofoot_version": __version__}
    if m.method == "procam-calibration":
        summary.update(_procam_calibration(m, out, clock))
    elif m.method == "decode":
        _, d = _decode_role(m, "camera", clock)
        summary.update(pixels=int(d.mask.size), valid_pixels=int(d.mask.sum()), rejected=d.rejected)
    else:
        grid, mask, depth, rejected, extra = _METHODS[m.method](m, clock)
        if m.depth_range is not None:
            lo, hi = m.depth_range
            outside = ~((depth >= lo) & (depth <= hi))
            rejected["depth_range"] = int((mask & outside).sum())
            mask = mask & ~outside
        pc = cloud.from_grid(grid, mask)
        cloud.write_ply(out / "points.ply", pc)
        frame = extra.get("frame", "camera")
        what = "height above the reference plane" if "reference" in frame else f"depth z ({frame})"
        cloud.write_depth_png(
            out / "depth.png",
            depth,
            mask,
            title=f"{Path(m.path).stem}: {m.method}, {int(mask.sum())} of {mask.size} px measured",
            quantity=what.replace(" (", ", ").replace(")", ""),
        )
        rng = rules.colour_range(depth[np.asarray(mask, bool) & np.isfinite(depth)])
        extra["depth_range"] = [rng.vmin, rng.vmax]  # colour range of depth.png, mm
        extra.update(_plane_rms(grid, mask))
        if m.bilateral is not None:
            fgrid = bilateral_depth(grid, mask, depth, *m.bilateral, frame=frame)
            cloud.write_ply(out / "points_filtered.ply", cloud.from_grid(fgrid, mask))
            extra["filter"] = {
                "bilateral": {"sigma_px": m.bilateral[0], "sigma_mm": m.bilateral[1]},
                "points": "points_filtered.ply (points.ply is the raw cloud)",
                **_plane_rms(fgrid, mask),
            }
            clock.lap("filter")
        clock.lap("write")
        summary.update(
            pixels=int(mask.size),
            valid_pixels=int(mask.sum()),
            rejected=rejected,
            points=len(pc.points),
            **extra,
        )
    if save_phase or m.method == "decode":
        summary["phase_files"] = write_phase(out / "phase", clock.decoded, m.pattern)
        clock.lap("write")
    summary["timing_s"] = clock.times
    write_text(out / "manifest.toml", Path(m.path).read_text())  # what made these outputs
    write_json(out / "summary.json", summary)
    log.info("scan %s: %s", m.method, {k: v for k, v in summary.items() if k != "timing_s"})
    return summary


LOCAL_PLANE_PX = 11  # window of the local-plane RMS (non-overlapping, px)


def _plane_rms(grid: np.ndarray, mask: np.ndarray) -> dict:
    """Median RMS (mm) of 11 x 11 px plane fits over the valid points (a noise figure)."""
    from biofoot.scan.fpp.binocular import local_plane_rms

    pts = np.where(mask[..., None], grid, np.nan)
    rms = local_plane_rms(pts, LOCAL_PLANE_PX)
    return {
        "local_plane_rms_median_mm": float(np.median(rms)) if rms.size else None,
        "local_plane_windows": int(rms.size),
    }


def bilateral_depth(
    grid: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    sigma_px: float,
    sigma_mm: float,
    *,
    frame: str = "camera",
) -> np.ndarray:
    """Edge-preserving smoothing of a range grid: OpenCV's bilateral filter on the depth
    (spatial sigma ``sigma_px``, range sigma ``sigma_mm``); invalid pixels take no part.

    Points move along their camera ray (camera frames: scaled by new / old depth) or along
    z (height frames). Returns a new ``(rows, cols, 3)`` grid; the input is not modified.
    """
    import cv2

    ok = mask & np.isfinite(depth)
    if not ok.any():
        return grid.copy()
    far = float(np.nanmax(np.abs(depth[ok]))) + 1e3 * sigma_mm  # outside every range kernel
    d = np.where(ok, depth, far).astype(np.float32)
    r = int(np.ceil(2 * sigma_px))
    f = cv2.bilateralFilter(d, 2 * r + 1, float(sigma_mm), float(sigma_px))
    f = np.where(ok, f, depth)
    out = grid.copy()
    if "reference" in frame:
        out[..., 2] = np.where(ok, f, grid[..., 2])
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(ok, f / depth, 1.0)
        out *= s[..., None]
    return out


def write_phase(folder: Path, decoded: dict, pattern) -> dict:
    """Per decoded role: ``<role>_phase.npy`` (absolute phase of the finest pattern, rad,
    float32), ``<role>_fringe_order.npy`` (int32, -1 invalid), ``<role>_modulation.npy``
    (grey levels), ``<role>_mask.npy`` (bool), and a PNG of each (phase as 16 bit over
    0..2 pi times the finest count, order as 16 bit order + 1, modulation 8 bit clipped,
    mask 0/255). Returns role -> file names."""
    import cv2

    from biofoot.io.atomic import atomic_path

    files = {}
    full = 2 * np.pi * float(pattern.counts[-1]) if pattern is not None else 2 * np.pi
    for role, d in decoded.items():
        order = d.fringe_order
        arrays = {
            "phase": np.asarray(d.phase, np.float32),
            "fringe_order": order,
            "modulation": np.asarray(d.modulation, np.float32),
            "mask": np.asarray(d.mask, bool),
        }
        pngs = {
            "phase": np.clip(np.nan_to_num(d.phase) / full * 65535, 0, 65535).astype(np.uint16),
            "fringe_order": np.clip(order + 1, 0, 65535).astype(np.uint16),
            "modulation": np.clip(np.nan_to_num(d.modulation), 0, 255).astype(np.uint8),
            "mask": d.mask.astype(np.uint8) * 255,
        }
        names = []
        for k, a in arrays.items():
            with atomic_path(folder / f"{role}_{k}.npy") as tmp, open(tmp, "wb") as fh:
                np.save(fh, a)
            with atomic_path(folder / f"{role}_{k}.png") as tmp:
                cv2.imwrite(str(tmp), pngs[k])
            names += [f"{role}_{k}.npy", f"{role}_{k}.png"]
        files[role] = names
    return files


def _stereo(m: Manifest, clock: _Clock):
    from biofoot.scan.fpp import binocular as stereo

    li, dl = _decode_role(m, "left", clock)
    _, dr = _decode_role(m, "right", clock)
    if dl.phase.shape != dr.phase.shape:
        raise InputError(f"{m.path}: left and right captures differ in size")
    h, w = dl.phase.shape
    cal = stereo.read_stereo(m.calibration, (w, h), m.keys)
    clock.lap("calibration")
    pl, pr, ml, mr = stereo.rectify(cal, dl.phase, dr.phase, (dl.mask, dr.mask))
    disp = stereo.match_rows(pl, pr, ml, mr)
    pts = stereo.triangulate(cal, disp)
    clock.lap("match+triangulate")
    mask = np.isfinite(pts).all(axis=-1)
    rejected = {
        "left": dl.rejected,
        "right": dr.rejected,
        "unmatched_left": int((ml & ~mask).sum()),
    }
    extra = {
        "baseline_mm": cal.baseline,
        "frame": "rectified left camera",
    }
    del li
    return pts, mask, pts[..., 2], rejected, extra


def _procam(m: Manifest, clock: _Clock):
    from biofoot.scan.camera import Camera

    _, d = _decode_role(m, "camera", clock)
    h, w = d.phase.shape
    keys = {**calibio.PROCAM_KEYS, **m.keys}
    c = calibio.read_matrices(m.calibration, keys)
    where = str(m.calibration)
    cam = Camera(
        calibio.check_shape(c, "cam_K", ((3, 3),), where), (w, h), dist=c["cam_dist"].ravel()
    )
    proj = Camera(
        calibio.check_shape(c, "proj_K", ((3, 3),), where),
        m.pattern.projector_size,
        R=calibio.check_shape(c, "R", ((3, 3),), where),
        t=calibio.check_shape(c, "T", ((3,),), where),
        dist=c["proj_dist"].ravel(),
    )
    _check_principal(cam, (w, h), f"{where} key '{keys['cam_K']}'", "camera image")
    _check_principal(
        proj, proj.size, f"{where} key '{keys['proj_K']}'", f"{m.path} [pattern] projector_size"
    )
    _check_swapped(proj, f"{where} key '{keys['proj_K']}'", f"{m.path} [pattern] projector_size")
    clock.lap("calibration")
    coord = d.projector_coord(m.pattern)
    axis = "u" if m.pattern.direction == "vertical" else "v"
    valid = d.mask.ravel()  # triangulate the valid pixels only
    pts = np.full((h * w, 3), np.nan)
    pts[valid] = triangulate_distorted(
        cam, proj, cam.pixel_grid()[valid], coord.ravel()[valid], axis
    )
    pts = pts.reshape(h, w, 3)
    clock.lap("triangulate")
    mask = d.mask & np.isfinite(pts).all(axis=-1)
    return pts, mask, pts[..., 2], d.rejected, {"frame": "camera"}


PROJECTOR_DISTORTION_ITERATIONS = 4  # fixed-point steps; converged to << 0.01 px


def _check_principal(dev, size, where: str, what: str) -> None:
    """A calibration for another image size (or a swapped projector_size) puts the principal
    point outside the image: refuse it, naming the key."""
    cx, cy = dev.K[0, 2], dev.K[1, 2]
    if not (0 <= cx < size[0] and 0 <= cy < size[1]):
        raise InputError(
            f"{where}: principal point ({cx:g}, {cy:g}) px lies outside the {size[0]} x "
            f"{size[1]} px {what}: a calibration for another size, or a swapped width/height?"
        )


def _check_swapped(dev, where: str, what: str) -> None:
    """A principal point at the centre of the swapped size (height x width) but far from the
    centre of the given one: ``projector_size`` is swapped (it would run and give a cloud at
    the wrong distance)."""
    w, h = dev.size
    if w == h:
        return
    cx, cy = dev.K[0, 2], dev.K[1, 2]
    here = abs(cx - (w - 1) / 2) + abs(cy - (h - 1) / 2)
    swapped = abs(cx - (h - 1) / 2) + abs(cy - (w - 1) / 2)
    if here > 0.1 * min(w, h) and swapped < 0.25 * here:
        raise InputError(
            f"{what} = [{w}, {h}] but {where} has its principal point ({cx:g}, {cy:g}) px at "
            f"the centre of a {h} x {w} px image: projector_size swapped? expected [{h}, {w}]"
        )


def triangulate_distorted(cam, proj, uv, coord, axis: str) -> np.ndarray:
    """Camera rays meet projector columns (rows) under projector lens distortion.

    A decoded projector coordinate is distorted, and a distorted column is not a plane:
    triangulate with the plane of the undistorted coordinate, project the point into the
    projector to get the other coordinate, undistort the pair, repeat. Without distortion
    this is :func:`~biofoot.scan.camera.triangulate_column`.
    """
    import cv2

    from biofoot.scan.camera import triangulate_column

    pts = triangulate_column(cam, proj, uv, coord, axis=axis)
    if not np.any(proj.dist) or not len(uv):
        return pts
    k = 0 if axis == "u" else 1
    for _ in range(PROJECTOR_DISTORTION_ITERATIONS):
        q, _ = proj.project(np.nan_to_num(pts))
        q[:, k] = coord
        und = cv2.undistortPoints(q.reshape(-1, 1, 2), proj.K, proj.dist, P=proj.K)
        pts = triangulate_column(cam, proj, uv, und.reshape(-1, 2)[:, k], axis=axis)
    return pts


def _du_wang(m: Manifest, clock: _Clock):
    from biofoot.scan.fpp.calib_height import read_du_wang, xy_from_height

    _, d = _decode_role(m, "camera", clock)
    dw, cam = read_du_wang(m.calibration, m.keys, size=d.phase.shape[::-1])
    clock.lap("calibration")
    z = dw.height(d.phase)
    pts = xy_from_height(cam, z)
    clock.lap("height")
    mask = d.mask & np.isfinite(z)
    return pts, mask, z, d.rejected, {"frame": "reference plane (z = height)"}


def _reference_plane(m: Manifest, clock: _Clock):
    """Phase difference to a reference plane, unwrapped coarse to fine on the differences
    (pattern origins cancel), times ``mm_per_rad``; background should be ~0."""
    from biofoot.scan.fpp.decode import check_count, wrapped_phases
    from biofoot.scan.fpp.phase import quality_mask
    from biofoot.scan.fpp.unwrap import hierarchical

    stacks = {}
    for role in ("object", "reference"):
        stacks[role] = read_images(m.images[role], f"{m.path} [images] {role}")
        check_count(stacks[role], m.pattern, f"{m.path} [images] {role}")
    if stacks["object"].shape != stacks["reference"].shape:
        raise InputError(f"{m.path}: object and reference captures differ in size")
    clock.lap("read")
    wo = wrapped_phases(stacks["object"], m.pattern)
    wr = wrapped_phases(stacks["reference"], m.pattern)
    diffs = [np.mod(a.phase - b.phase, 2 * np.pi) for a, b in zip(wo, wr, strict=True)]
    diffs[0] = np.angle(np.exp(1j * diffs[0]))  # coarsest: centred on 0
    if len(diffs) > 1:
        dphi = hierarchical(diffs, list(m.pattern.counts))
    else:
        dphi = diffs[0]
    mask, rejected = quality_mask(
        wo[-1], stacks["object"], min_modulation=m.min_modulation, saturation=m.saturation
    )
    if m.min_intensity > 0:
        dark = wo[-1].mean < m.min_intensity
        rejected["low_intensity"] = int((dark & mask).sum())
        mask &= ~dark
    from biofoot.scan.fpp.decode import Decoded

    clock.decoded["object-reference"] = Decoded(
        dphi.astype(np.float32), mask, wo[-1].modulation, rejected, diffs[-1], wo[-1].mean
    )
    clock.lap("phase+unwrap")
    height = dphi * m.mm_per_rad
    h, w = height.shape
    v, u = np.mgrid[0:h, 0:w]
    pts = np.dstack([u * m.pixel_mm, v * m.pixel_mm, height]).astype(float)
    # background: pixels (eroded by BACKGROUND_MARGIN_PX) where every object capture equals
    # the reference capture within BACKGROUND_TOLERANCE grey levels
    import cv2

    same = np.abs(stacks["object"].astype(np.int16) - stacks["reference"]) <= BACKGROUND_TOLERANCE
    same = same.all(axis=0).astype(np.uint8)
    k = 2 * BACKGROUND_MARGIN_PX + 1
    bg = cv2.erode(same, np.ones((k, k), np.uint8)).astype(bool) & mask
    resid = height[bg]
    extra = {
        "background_pixels": int(bg.sum()),
        "background_mean": float(resid.mean()) if resid.size else float("nan"),
        "background_rms": float(np.sqrt(np.mean(resid**2))) if resid.size else float("nan"),
        "height_max": float(np.percentile(height[mask], 99.5)) if mask.any() else float("nan"),
        "height_units": "mm" if m.mm_per_rad != 1.0 else "rad (set [scale] mm_per_rad)",
    }
    return pts, mask, height, rejected, extra


def _procam_calibration(m: Manifest, out: Path, clock: _Clock) -> dict:
    from biofoot.scan.fpp.calib_procam import calibrate_procam
    from biofoot.scan.fpp.decode import sorted_files

    caps = []
    for pose in m.poses:
        files = sorted_files(pose, "*.png")
        caps.append(read_images(files, f"{m.path} pose {pose}"))
    clock.lap("read")
    cal = calibrate_procam(caps, m.pattern.projector_size, m.board, m.square_mm)
    clock.lap("calibrate")
    calibio.write_matrices(out / "calibration.xml", cal.as_filestorage())
    return {
        "poses": len(caps),
        "corners_used": list(cal.corners_used),
        "camera_rms_px": cal.cam_rms,
        "projector_rms_px": cal.proj_rms,
        "stereo_rms_px": cal.stereo_rms,
        "calibration": "calibration.xml",
    }


_METHODS = {
    "stereo": _stereo,
    "procam": _procam,
    "du-wang": _du_wang,
    "reference-plane": _reference_plane,
}

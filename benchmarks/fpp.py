"""FPP speed benchmark: 7.2 MP (3072 x 2304), five frequencies (1, 3, 9, 36, 72 fringes),
FTP + temporal unwrapping + Du-Wang height -> point cloud (target <= 1.0 s on 2 cores;
thesis Matlab: ~12 s). Also times the N-step (4-step) path and checks the accuracy on a
plane with a spherical bump against the exact virtual geometry.

Run: ``.venv/bin/python benchmarks/fpp.py [--size 3072 2304] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from biofoot.scan import virtual
from biofoot.scan.fpp import calib_height, phase, unwrap
from biofoot.scan.fpp.ftpfast import FtpPlan
from biofoot.scan.virtual import rig

COUNTS = [1.0, 3.0, 9.0, 36.0, 72.0]  # thesis fringe counts
CAL_HEIGHTS = [-10.0, 10.0, 30.0, 50.0, 70.0]  # mm, reference planes for the Du-Wang fit


def projector_column(scene, cam, proj, chunk=1_000_000):
    """Exact projector column seen by every camera pixel, (rows, cols) float32 (NaN: miss)."""
    uv = cam.pixel_grid()
    out = np.full(len(uv), np.nan, np.float32)
    for s in range(0, len(uv), chunk):
        o, d = cam.rays(uv[s : s + chunk])
        t, _ = virtual.cast(scene, o, d)
        p = o + np.where(np.isfinite(t), t, 0)[:, None] * d
        up, _ = proj.project(p)
        out[s : s + chunk] = np.where(np.isfinite(t), up[:, 0], np.nan)
    return out.reshape(cam.size[1], cam.size[0])


def fringe_images(up, proj_width, counts, steps=1, noise=1.0, seed=0):
    """Captures ``A + B cos(2 pi k up / w + delta)`` (8-bit, camera noise), frequency-major."""
    rng = np.random.default_rng(seed)
    out = []
    for k in counts:
        for n in range(steps):
            arg = (2 * np.pi * k / proj_width) * up + 2 * np.pi * n / steps
            img = (
                110.0 + 90.0 * np.cos(arg) + noise * rng.standard_normal(up.shape, dtype=np.float32)
            )
            out.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return np.stack(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, nargs=2, default=(3072, 2304))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cam, proj = rig.thesis_rig(tuple(args.size))
    w, h = cam.size
    print(f"camera {w} x {h} = {w * h / 1e6:.1f} MP, projector {proj.size}, counts {COUNTS}")
    t0 = time.perf_counter()
    cal = [projector_column([virtual.Plane((0, 0, z))], cam, proj) for z in CAL_HEIGHTS]
    kmax = COUNTS[-1] / proj.size[0] * 2 * np.pi
    model = calib_height.fit_du_wang([c * kmax for c in cal], CAL_HEIGHTS)
    hm = calib_height.HeightMap(model, cam)
    # a 15 mm spherical cap (R 150 mm): FTP needs surfaces whose fringes stay in the band
    scene = [virtual.Plane((0, 0, 0)), virtual.Sphere((0, 0, -135.0), 150.0)]
    up = projector_column(scene, cam, proj)
    o, d = cam.rays()
    t_true, _ = virtual.cast(scene, o, d)
    z_true = (o[2] + t_true * d[:, 2]).reshape(h, w)
    ftp_imgs = fringe_images(up, proj.size[0], COUNTS)
    step_imgs = fringe_images(up, proj.size[0], COUNTS, steps=4, seed=1)
    print(
        f"setup (not timed): {time.perf_counter() - t0:.1f} s, Du-Wang fit RMS "
        f"{model.rms * 1e3:.2f} um"
    )
    seen = [k * (np.nanmax(up) - np.nanmin(up)) / proj.size[0] for k in COUNTS]
    plan = FtpPlan((h, w), decimate=8)

    def ftp_run():
        ph_abs, mod = plan.absolute_phase(ftp_imgs, COUNTS, seen)
        z = hm.height(ph_abs)
        return hm.points(z), z, mod

    def nstep_run():
        wr = [phase.nstep_phase(step_imgs[4 * i : 4 * i + 4]).phase for i in range(len(COUNTS))]
        ph_abs = unwrap.hierarchical(wr, COUNTS)
        z = hm.height(ph_abs)
        return hm.points(z), z, None

    for name, fn in (("FTP (decimated x8)", ftp_run), ("4-step N-step", nstep_run)):
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            pts, z, _ = fn()
            times.append(time.perf_counter() - t)
        inner = np.zeros_like(z, bool)
        mh, mw = h // 10, w // 10
        inner[mh:-mh, mw:-mw] = True
        err = (z - z_true)[inner & np.isfinite(z_true)]
        print(
            f"{name}: best {min(times):.3f} s, median {np.median(times):.3f} s over "
            f"{args.repeat}; cloud {pts.shape}; height error (inner 80%) mean "
            f"{err.mean():+.4f} mm, std {err.std():.4f} mm, "
            f"|err| > 1 mm: {np.mean(np.abs(err) > 1) * 100:.2f} %"
        )


if __name__ == "__main__":
    main()

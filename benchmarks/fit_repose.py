"""Re-pose robustness of the fit frame and dimensions, and the alignment time (docs/fit.md).

Each model is measured unmoved and then re-posed N times (pose seeds 0 .. N-1: random rotation
up to 30 degrees about each axis, translation up to 100 mm, remeshed, 0.2 mm normal noise;
:func:`biofoot.fit.synthetic.repose`); printed: per model and dimension the largest deviation
from the unmoved model over the poses, the frame's largest rotation and origin errors, and the
alignment time (best of 3, wall and CPU).

Run::

    PYTHONPATH=$PWD .venv/bin/python benchmarks/fit_repose.py --poses 5 --models phantom,find,vhf

The VHF skin is read from ``$BIOFOOT_TEST_CACHE/vhf_right_skin.stl`` (see tests/test_fit.py;
``biofoot segment ../shared/data/ct/vhf-feet --side right`` writes it as skin.stl).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from biofoot.fit.align import align
from biofoot.fit.io import from_arrays
from biofoot.fit.measure import measure
from biofoot.fit.synthetic import phantom_skin, random_pose, repose

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
CACHE = Path(
    os.environ.get("BIOFOOT_TEST_CACHE", Path(tempfile.gettempdir()) / "biofoot-test-cache")
)
DIMS = (
    "foot_length",
    "ball_of_foot_length",
    "foot_breadth",
    "heel_breadth",
    "ball_girth",
    "instep_girth",
    "short_heel_girth",
    "arch_height",
)


def load(name: str):
    """(label, mesh, side, subdivide) of a model, or None when its file is missing."""
    if name == "phantom":
        return "phantom skin (3 mm MC)", phantom_skin(3.0), "right", True
    if name == "find":
        path = SHARED / "surfaces/find-template/template.obj"
        if not path.is_file():
            return None
        m = trimesh.load(path, force="mesh")
        v, f = trimesh.remesh.subdivide_loop(m.vertices * 1000.0, m.faces, iterations=2)
        return "FIND template (loop x2)", trimesh.Trimesh(v, f), "right", False
    if name == "vhf":
        path = CACHE / "vhf_right_skin.stl"
        if not path.is_file():
            return None
        return "VHF right skin", trimesh.load(path), None, False
    raise SystemExit(f"unknown model {name!r}: phantom, find or vhf")


def frame_error(ref, other, rot, shift) -> tuple[float, float]:
    """Rotation (deg) and origin (mm) error of ``other``'s frame against ``ref``'s."""
    ra, rb = ref.frame.matrix[:3, :3], other.frame.matrix[:3, :3] @ rot
    ang = float(np.degrees(np.arccos(np.clip((np.trace(ra.T @ rb) - 1) / 2, -1, 1))))
    oa = np.linalg.inv(ref.frame.matrix)[:3, 3]
    return ang, float(np.linalg.norm(other.frame.apply((oa @ rot.T + shift)[None])[0]))


def repose_table(mesh, side, seeds, subdivide) -> tuple[dict, float, float]:
    """Largest |deviation| per dimension (mm), rotation (deg) and origin (mm) errors."""
    ref = measure(from_arrays(mesh.vertices, mesh.faces), side=side)
    worst = dict.fromkeys(DIMS, 0.0)
    ang_max = off_max = 0.0
    for seed in seeds:
        rot, shift = random_pose(np.random.default_rng(seed))
        r = repose(mesh, rot, shift, noise=0.2, seed=seed, subdivide=subdivide)
        m = measure(from_arrays(r.vertices, r.faces), side=side)
        ang, off = frame_error(ref, m, rot, shift)
        ang_max, off_max = max(ang_max, ang), max(off_max, off)
        for k in DIMS:
            worst[k] = max(worst[k], abs(m.dimensions[k] - ref.dimensions[k]))
    return worst, ang_max, off_max


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=5, help="pose seeds 0 .. N-1 (default 5)")
    ap.add_argument("--models", default="phantom,find,vhf")
    args = ap.parse_args()
    rows = {}
    for name in args.models.split(","):
        got = load(name)
        if got is None:
            print(f"{name}: file missing, skipped")
            continue
        label, mesh, side, subdivide = got
        align(mesh.vertices, mesh.faces, side=side)  # warm-up
        t, cpu = [], []
        for _ in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            align(mesh.vertices, mesh.faces, side=side)
            t.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        t0 = time.perf_counter()
        measure(from_arrays(mesh.vertices, mesh.faces), side=side)
        tm = time.perf_counter() - t0
        print(
            f"{label}: {len(mesh.faces)} faces; align {min(t):.2f} s wall / {min(cpu):.2f} s CPU "
            f"(best of 3); align + smoothing + sections + dimensions {tm:.2f} s wall",
            flush=True,
        )
        worst, ang, off = repose_table(mesh, side, range(args.poses), subdivide)
        print(f"  {args.poses} poses: frame rotation <= {ang:.3f} deg, origin <= {off:.3f} mm")
        rows[label] = worst
    head = f"| dimension (max abs deviation, mm, {args.poses} poses) | "
    print("\n" + head + " | ".join(rows) + " |")
    print("|---" * (len(rows) + 1) + "|")
    for k in DIMS:
        print(f"| {k} | " + " | ".join(f"{rows[r][k]:.3f}" for r in rows) + " |")


if __name__ == "__main__":
    main()

"""Alignment + measurement time per model, and the measures beside ANSUR II (docs/fit.md).

Run: ``.venv/bin/python benchmarks/fit_align.py`` (the VHF skin is read from
``$BIOFOOT_TEST_CACHE/vhf_right_skin.stl`` when present; see tests/test_fit.py).
"""

from __future__ import annotations

import csv
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from biofoot.fit.align import align
from biofoot.fit.io import from_arrays
from biofoot.fit.measure import measure
from biofoot.fit.synthetic import phantom_skin

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
CACHE = Path(
    os.environ.get("BIOFOOT_TEST_CACHE", Path(tempfile.gettempdir()) / "biofoot-test-cache")
)
#: Re-poses per model (random rotation <= 30 deg, shift <= 100 mm, remeshed, 0.2 mm noise).
REPOSES = int(os.environ.get("FIT_REPOSES", "5"))
COLS = {
    "footlength": "foot_length",
    "footbreadthhorizontal": "foot_breadth",
    "balloffootcircumference": "ball_girth",
    "balloffootlength": "ball_of_foot_length",
    "heelbreadth": "heel_breadth",
    "anklecircumference": "ankle_girth",
}


def models():
    yield "phantom skin (3 mm MC)", phantom_skin(3.0), "right"
    find = SHARED / "surfaces/find-template/template.obj"
    if find.is_file():
        m = trimesh.load(find, force="mesh")
        v, f = trimesh.remesh.subdivide_loop(m.vertices * 1000.0, m.faces, iterations=2)
        yield "FIND template (loop x2)", trimesh.Trimesh(v, f), "right"
    vhf = CACHE / "vhf_right_skin.stl"
    if vhf.is_file():
        yield "VHF right skin", trimesh.load(vhf), None


def repose_errors(mesh, side, seeds, subdivide):
    """Worst frame rotation (deg), origin (mm) and dimension (mm) errors over re-poses."""
    from biofoot.fit.synthetic import random_pose, repose

    dims = (
        "foot_length",
        "ball_of_foot_length",
        "foot_breadth",
        "heel_breadth",
        "ball_girth",
        "instep_girth",
        "short_heel_girth",
    )
    ref = measure(from_arrays(mesh.vertices, mesh.faces), side=side)
    worst = [0.0, 0.0, 0.0, ""]
    for seed in seeds:
        rot, shift = random_pose(np.random.default_rng(seed))
        r = repose(mesh, rot, shift, noise=0.2, seed=seed, subdivide=subdivide)
        m = measure(from_arrays(r.vertices, r.faces), side=side)
        ra, rb = ref.frame.matrix[:3, :3], m.frame.matrix[:3, :3] @ rot
        ang = np.degrees(np.arccos(np.clip((np.trace(ra.T @ rb) - 1) / 2, -1, 1)))
        oa = np.linalg.inv(ref.frame.matrix)[:3, 3]
        off = np.linalg.norm(m.frame.apply((oa @ rot.T + shift)[None])[0])
        err = {k: abs(m.dimensions[k] - ref.dimensions[k]) for k in dims}
        k = max(err, key=err.get)
        worst[0], worst[1] = max(worst[0], ang), max(worst[1], off)
        if err[k] > worst[2]:
            worst[2], worst[3] = err[k], k
    return worst


def main() -> None:
    results = {}
    for name, mesh, side in models():
        align(mesh.vertices, mesh.faces, side=side)  # warm-up
        t, cpu = [], []
        for _ in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            align(mesh.vertices, mesh.faces, side=side)
            t.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        t0 = time.perf_counter()
        m = measure(from_arrays(mesh.vertices, mesh.faces, name=name), side=side)
        tm = time.perf_counter() - t0
        print(
            f"{name}: {len(mesh.faces)} faces, align {min(t):.2f} s wall / {min(cpu):.2f} s "
            f"CPU (best of 3), align + sections + dimensions {tm:.2f} s wall"
        )
        results[name] = m
        if REPOSES:
            ang, off, dim, which = repose_errors(
                mesh, side, range(REPOSES), subdivide="VHF" not in name
            )
            print(
                f"  {REPOSES} re-poses: rotation <= {ang:.3f} deg, origin <= {off:.3f} mm, "
                f"dimensions <= {dim:.3f} mm ({which})"
            )
    path = SHARED / "anthropometry/ansur2_foot_summary.csv"
    if not path.is_file():
        return
    with path.open() as fh:
        ansur = {(r["sex"], r["measure"]): r for r in csv.DictReader(fh)}
    print(
        "\n| measure | " + " | ".join(results) + " | ANSUR II female p5 / p50 / p95 "
        "(mean ± sd) | male p5 / p50 / p95 |"
    )
    print("|---" * (len(results) + 3) + "|")
    for col, dim in COLS.items():
        vals = []
        for m in results.values():
            d = m.dimensions.get(dim)
            vals.append("-" if d is None else f"{d:.1f}")
        f, ml = ansur[("female", col)], ansur[("male", col)]
        print(
            f"| {dim} | "
            + " | ".join(vals)
            + f" | {f['p5']} / {f['p50']} / {f['p95']} ({f['mean']} ± {f['sd']}) | "
            f"{ml['p5']} / {ml['p50']} / {ml['p95']} |"
        )
    for name, m in results.items():
        print(
            name, {k: (round(v, 1) if isinstance(v, float) else v) for k, v in m.dimensions.items()}
        )


if __name__ == "__main__":
    main()

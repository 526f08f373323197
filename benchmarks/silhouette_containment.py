"""Containment vs tightness of the Middlebury dino hull (issue #15; docs/scan.md).

The acceptance asks both: the hull's bounding box within 1 mm of the published one in x and z,
and every point of the published box inside all silhouettes (nearest pixel, views that see it)
inside the hull. For each route it prints the sampled inside points outside the mesh (200k
uniform points in the published box per seed; point in mesh by the parity of +z ray
crossings), the box minus the published box (mm), volume, triangles and wall / CPU time:

- ``field 2 mm``: the plain route (octree carve of the silhouette-distance field, marching
  cubes), as the test runs it;
- ``exact V/F``: :func:`biofoot.scan.silhouette.exact.exact_hull` with a ``V`` mm surface
  lattice and octree cells down to ``F`` mm (containment-exact by construction).

With ``--extent`` it first prints the extent of the inside set itself (0.05 mm steps along
the axis, 0.5 mm across).

    PYTHONPATH=. python benchmarks/silhouette_containment.py [--extent] [V/F ...]  # 0.5/0.25
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

BOX = np.array([[-0.061897, -0.018874, -0.057845], [0.010897, 0.068227, 0.015495]]) * 1000
SEEDS = (0, 1, 2)


ROOT = Path(__file__).resolve().parents[1]


def main(configs, extent=False):
    from biofoot.scan.silhouette import pipeline
    from biofoot.scan.silhouette.exact import contains, inside_silhouettes

    m = pipeline.load(ROOT / "examples/scans/middlebury_dino.toml")
    masks = pipeline.view_masks(m)

    def inside(g):
        return inside_silhouettes(m.views, masks, g)

    for ax in (0, 2) if extent else ():  # the inside set's own extent vs the published box
        for side in (0, 1):
            a = [np.arange(BOX[0, i] - 3, BOX[1, i] + 3, 0.5) for i in range(3)]
            a[ax] = np.arange(BOX[side, ax] - 3, BOX[side, ax] + 3, 0.05)
            g = np.stack(np.meshgrid(*a, indexing="ij"), -1).reshape(-1, 3)
            v = g[inside(g), ax]
            ext = v.min() if side == 0 else v.max()
            which = ("min", "max")[side]
            print(
                f"inside set, axis {'xyz'[ax]} {which}: {ext - BOX[side, ax]:+.2f} mm", flush=True
            )
    draws = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        g = BOX[0] + rng.random((200000, 3)) * (BOX[1] - BOX[0])
        draws.append(g[inside(g)])

    def report(name, mesh, wall, cpu):
        outs = [int((~contains(mesh, P)).sum()) for P in draws]
        d = np.round(mesh.bounds - BOX, 2)
        print(
            f"{name}: outside {outs} of {[len(P) for P in draws]} (seeds {list(SEEDS)}), "
            f"box - published min {d[0].tolist()} max {d[1].tolist()}, volume "
            f"{mesh.volume:.0f} mm3, {len(mesh.faces)} triangles, watertight "
            f"{mesh.is_watertight}, {wall:.1f} s wall, {cpu:.1f} s CPU",
            flush=True,
        )

    t, c = time.perf_counter(), time.process_time()
    _, _, mesh, _ = pipeline.reconstruct(m, voxel=2.0)
    report("field 2 mm", mesh, time.perf_counter() - t, time.process_time() - c)
    for cfg in configs:
        vox, fine = (float(x) for x in cfg.split("/"))
        t, c = time.perf_counter(), time.process_time()
        _, _, mesh, _ = pipeline.reconstruct(m, voxel=vox, exact=fine)
        report(f"exact {vox}/{fine}", mesh, time.perf_counter() - t, time.process_time() - c)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--extent"]
    main(args or ["0.5/0.25"], extent="--extent" in sys.argv)

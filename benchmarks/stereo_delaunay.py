"""Thesis speed anchor: a Delaunay surface over 700 marker points (thesis: 4 s; goal <= 0.1 s).

PYTHONPATH=. python benchmarks/stereo_delaunay.py
"""

from __future__ import annotations

import time

import numpy as np

from biofoot.scan.surface import delaunay_surface
from biofoot.scan.virtual.views import foot_solid


def main(n: int = 700, repeats: int = 20) -> float:
    import trimesh

    solid = foot_solid()
    pts, _ = trimesh.sample.sample_surface_even(solid, n, seed=0)
    sole = pts[pts[:, 2] < 0]  # the lower half: a surface the cameras see as one sheet
    pts = np.vstack([sole, pts[pts[:, 2] >= 0]])[:n]
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        faces = delaunay_surface(pts, max_edge=40.0)
        best = min(best, time.perf_counter() - t)
    print(f"{len(pts)} points -> {len(faces)} triangles: best of {repeats} {best * 1000:.2f} ms")
    return best


if __name__ == "__main__":
    main()

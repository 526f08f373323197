"""Synthetic feet, lasts and solids with known geometry, for tests, benchmarks and examples.

- :func:`phantom_skin`: the skin of biofoot's phantom foot
  (:func:`biofoot.imaging.phantom.skin_sdf`) as a watertight mesh (marching cubes on the
  exact signed distance, narrow band);
- :func:`offset_last`: a "last" made from a foot with a known toe allowance and girth change
  (an offset surface plus a smooth forward stretch of the toe box);
- :func:`repose`: the same surface rotated, translated, remeshed and noised.
"""

from __future__ import annotations

import numpy as np

#: Narrow band (mm) around the phantom skin where the exact distance is evaluated.
BAND_MM = 6.0
#: Tangential relaxation of :func:`relaxed`: passes and step (share of the Laplacian).
RELAX_ITERATIONS = 3
RELAX_STEP = 0.5
#: Offset of the marching-cubes grid, in steps (an irrational-looking fraction per axis).
GRID_SHIFT = np.array([0.377, 0.411, 0.291])


def phantom_skin(spacing: float = 2.0):
    """The phantom foot's skin, right foot, in its foot frame (mm; x forward, y medial, z up).

    Parameters
    ----------
    spacing : float
        Marching-cubes grid step (mm).

    Returns
    -------
    trimesh.Trimesh
        Watertight, outward-oriented.
    """
    import trimesh
    from scipy import ndimage
    from skimage.measure import marching_cubes

    from biofoot.imaging.phantom import GRID_HI, GRID_LO, skin_sdf

    # the grid is offset by a fraction of a step so that no node lies exactly on the sole plane
    # or on a grid-aligned part of the skin (degenerate marching-cubes vertices)
    lo = np.array(GRID_LO, float) - 4.0 + GRID_SHIFT * spacing
    hi = np.array(GRID_HI, float) + 4.0
    axes = [np.arange(a, b + spacing, spacing) for a, b in zip(lo, hi, strict=True)]
    shape = tuple(len(a) for a in axes)
    coarse_step = 3
    cax = [a[::coarse_step] for a in axes]
    cg = np.stack(np.meshgrid(*cax, indexing="ij"), -1).reshape(-1, 3)
    cd = skin_sdf(cg).reshape(tuple(len(a) for a in cax))
    zoom = [s / c for s, c in zip(shape, cd.shape, strict=True)]
    approx = ndimage.zoom(cd, zoom, order=1)[: shape[0], : shape[1], : shape[2]]
    approx = np.pad(approx, [(0, s - a) for s, a in zip(shape, approx.shape, strict=True)], "edge")
    near = np.abs(approx) < BAND_MM + 2 * coarse_step * spacing
    idx = np.nonzero(near)
    pts = np.stack([axes[k][idx[k]] for k in range(3)], -1)
    d = np.where(approx > 0, BAND_MM * 2, -BAND_MM * 2)
    d[idx] = skin_sdf(pts)
    v, f, _, _ = marching_cubes(d, 0.0, spacing=(spacing,) * 3)
    mesh = trimesh.Trimesh(v + lo, f, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def offset_last(mesh, *, toe_allowance: float, girth_change: float, ball_x: float):
    """A last made from a foot: offset surface + forward stretch of the toe box.

    The surface is moved along its vertex normals by ``delta = girth_change / (2 pi)`` (the
    perimeter of a convex section grows by ``2 pi delta``); the part in front of
    ``ball_x + 25 mm`` is then moved forward smoothly (a smoothstep over 25 mm) so that the
    length grows by ``toe_allowance`` in total (``2 delta`` of it from the offset at heel and toe).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        An aligned foot (x forward from the pternion, mm).
    toe_allowance : float
        Last length minus foot length (mm).
    girth_change : float
        Last girth minus foot girth at the ball (mm).
    ball_x : float
        x of the ball region (mm); the stretch starts 25 mm in front of it.

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh

    delta = girth_change / (2.0 * np.pi)
    v = np.asarray(mesh.vertices, float) + delta * np.asarray(mesh.vertex_normals, float)
    stretch = toe_allowance - 2.0 * delta
    x0, x1 = ball_x + 25.0, ball_x + 50.0
    s = np.clip((v[:, 0] - x0) / (x1 - x0), 0.0, 1.0)
    v[:, 0] += stretch * s * s * (3 - 2 * s)
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)


def random_pose(rng: np.random.Generator, max_deg: float = 30.0, max_mm: float = 100.0):
    """A random rigid pose: rotation (3, 3) up to ``max_deg`` about each axis, translation (3,)."""
    from scipy.spatial.transform import Rotation

    ang = rng.uniform(-max_deg, max_deg, 3)
    rot = Rotation.from_euler("xyz", ang, degrees=True).as_matrix()
    return rot, rng.uniform(-max_mm, max_mm, 3)


def relaxed(vertices: np.ndarray, faces: np.ndarray, iterations: int = RELAX_ITERATIONS):
    """Vertices moved within the surface: tangential Laplacian relaxation (n, 3).

    Each pass moves every vertex :data:`RELAX_STEP` of the way to the mean of its neighbours,
    keeping only the component in its tangent plane, so the surface stays where it was and the
    sampling changes. Topology is unchanged (a closed surface stays closed).
    """
    import trimesh

    v = np.array(vertices, float)
    f = np.asarray(faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.concatenate([e, e[:, ::-1]])
    deg = np.bincount(e[:, 0], minlength=len(v)).astype(float)
    for _ in range(iterations):
        mean = np.zeros_like(v)
        np.add.at(mean, e[:, 0], v[e[:, 1]])
        lap = mean / np.maximum(deg, 1)[:, None] - v
        n = trimesh.Trimesh(v, f, process=False).vertex_normals
        lap -= (lap * n).sum(1)[:, None] * n
        v = v + RELAX_STEP * lap
    return v


def repose(
    mesh,
    rot: np.ndarray,
    shift: np.ndarray,
    *,
    noise: float,
    seed: int,
    remesh=True,
    subdivide=True,
):
    """``mesh`` rotated by ``rot``, shifted by ``shift`` (mm), remeshed and noised.

    Remeshing: one midpoint subdivision (4 times the faces; skipped with
    ``subdivide=False``), then :func:`relaxed`, so no vertex stays where it was and the
    triangles differ; the surface stays closed. Noise: Gaussian,
    ``noise`` mm along each vertex normal.
    """
    import trimesh

    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces)
    if remesh:
        if subdivide:
            v, f = trimesh.remesh.subdivide(v, f)
        v = relaxed(v, f)
    out = trimesh.Trimesh(v, f, process=False)
    rng = np.random.default_rng(seed)
    nv = out.vertices + noise * rng.standard_normal(len(out.vertices))[:, None] * out.vertex_normals
    return trimesh.Trimesh(nv @ np.asarray(rot).T + np.asarray(shift), out.faces, process=False)

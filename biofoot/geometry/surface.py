"""One smooth B-spline surface through all the section curves of a bone, closed at the tips.

The surface is a tensor-product cubic B-spline, periodic in ``u`` (around the axis, the common
section parametrisation of :mod:`biofoot.geometry.bspline`) and clamped in ``v`` (along the
axis). The section control polygons are interpolated *across* sections (scipy cubic
interpolation, chord-length ``v``), so the surface contains every section curve exactly and does
not swing between them as a ThruSections loft can. At both ends the first and last rows of
control points collapse onto the bone's tip (its extreme vertex along the axis) and the surface
leaves the tip perpendicular to the axis (a smooth dome), so the tips are kept instead of being
cut off by flat caps.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.geometry import bspline
from biofoot.geometry.axes import BoneAxis
from biofoot.geometry.sections import Sections

log = logging.getLogger(__name__)

#: Control points per mm of the longest section perimeter, and the allowed range.
CONTROLS_PER_MM = 1.0
MIN_CONTROLS, MAX_CONTROLS = 24, 256
#: Largest number of refinements of a tessellation grid.
MAX_REFINE = 7
#: Weight of even arc-length spacing when a section's samples follow its neighbour's (1: pure
#: arc length, 0: pure nearest point); see :func:`biofoot.geometry.bspline.follow`.
FOLLOW_BLEND = 0.4
#: Interpolation across sections (see :func:`loft`).
INTERPOLATIONS = ("makima", "pchip", "cubic")
DEFAULT_INTERPOLATION = "makima"
#: Largest tessellation grid (points); a rougher surface stops refining there.
MAX_GRID_POINTS = 120_000
#: Gauss points per knot span and direction in :meth:`LoftSurface.volume` (exact for bicubic).
GAUSS_POINTS = 5


@dataclass(frozen=True)
class LoftSurface:
    """A closed bicubic B-spline surface, periodic in ``u``, clamped in ``v``, poles at the ends.

    Attributes
    ----------
    poles : (nv, nu, 3) float
        Control points (mm); rows 0 and ``nv - 1`` are each a single repeated tip point.
    v_knots : (nv + 4,) float
        Clamped knot vector in ``v`` (chord-length, mm).
    v_sections : (k,) float
        ``v`` of each section curve (the tips are at ``v_knots[0]`` and ``v_knots[-1]``).
    """

    poles: np.ndarray
    v_knots: np.ndarray
    v_sections: np.ndarray

    @property
    def nu(self) -> int:
        """Number of control points around (periodic, period ``nu`` in ``u``)."""
        return self.poles.shape[1]

    @property
    def v_range(self) -> tuple[float, float]:
        return float(self.v_knots[0]), float(self.v_knots[-1])

    def grid(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Surface points (len(v), len(u), 3) mm on the grid ``u x v``."""
        from scipy.interpolate import BSpline

        v = np.clip(np.asarray(v, float), *self.v_range)
        bv = BSpline.design_matrix(v, self.v_knots, 3).toarray()
        rows = bv @ self.poles.reshape(len(self.poles), -1)
        rows = rows.reshape(len(v), self.nu, 3)
        return bspline.evaluate(rows, u)

    def volume(self) -> float:
        """Enclosed volume (mm^3), exact: divergence theorem with Gauss quadrature per span.

        ``V = 1/3 ∫∫ S · (S_u x S_v) du dv``; the integrand is a degree-8 polynomial on each
        knot span, so :data:`GAUSS_POINTS` points per span and direction integrate it exactly.
        """
        from scipy.interpolate import BSpline

        x, w = np.polynomial.legendre.leggauss(GAUSS_POINTS)
        x, w = 0.5 * (x + 1.0), 0.5 * w
        u = (np.arange(self.nu)[:, None] + x).ravel()
        wu = np.tile(w, self.nu)
        kv = np.unique(self.v_knots)
        dv = np.diff(kv)
        v = (kv[:-1, None] + dv[:, None] * x).ravel()
        wv = (dv[:, None] * w).ravel()
        spl = BSpline(self.v_knots, self.poles.reshape(len(self.poles), -1), 3)
        rows = spl(v).reshape(len(v), self.nu, 3)
        rows_v = spl.derivative()(v).reshape(len(v), self.nu, 3)
        s = bspline.evaluate(rows, u)
        s_v = bspline.evaluate(rows_v, u)
        s_u = bspline.evaluate(rows, u, derivative=True)
        integrand = np.einsum("vud,vud->vu", s, np.cross(s_u, s_v))
        return float(wv @ integrand @ wu / 3.0)


def n_controls(sections: Sections) -> int:
    """Common control-point count from the longest section perimeter (multiple of 4)."""
    longest = max(bspline.perimeter(p) for p in sections.loops)
    n = int(np.clip(np.ceil(longest * CONTROLS_PER_MM), MIN_CONTROLS, MAX_CONTROLS))
    return int(4 * np.ceil(n / 4))


def section_controls(
    sections: Sections, axis: BoneAxis, n: int, follow_blend: float | None = None
) -> np.ndarray:
    """Control points (k, n, 3) of every section on the common parametrisation.

    The largest section starts on the ray along ``e1`` from its centroid, evenly spaced by arc
    length. Walking outwards from it, each section is first shifted cyclically to minimise its
    twist against the previous one, then (``follow_blend`` < 1) its samples follow the previous
    section's (:func:`biofoot.geometry.bspline.follow`).
    """
    blend = FOLLOW_BLEND if follow_blend is None else follow_blend
    m = bspline.SAMPLES_PER_CONTROL * n
    starts = [bspline.ray_start(p, axis.e1, axis.e2) for p in sections.loops]
    samples = np.stack(
        [bspline.resample(p, m, s) for p, s in zip(sections.loops, starts, strict=True)]
    )
    seed = int(np.argmax(sections.areas))
    max_shift = int(bspline.MAX_SHIFT_FRACTION * m)
    for step in (1, -1):
        k = seed + step
        while 0 <= k < len(samples):
            s = bspline.best_shift(samples[k - step], samples[k], max_shift)
            start = starts[k] + s / m
            if blend < 1.0:
                samples[k] = bspline.follow(samples[k - step], sections.loops[k], start, blend)
            else:
                samples[k] = bspline.resample(sections.loops[k], m, start)
            k += step
    return bspline.fit_periodic(samples, n)


def tips(vertices: np.ndarray, axis: BoneAxis, sections: Sections) -> tuple[np.ndarray, np.ndarray]:
    """The bone's tips (3,), (3,) beyond the first and the last section.

    Each tip is the extreme vertex along the axis among the vertices beyond the end section
    that project inside its loop, so a fragment beside the bone's end is not taken for its tip;
    without such vertices, the loop's centroid half a spacing beyond the section.
    """
    from matplotlib.path import Path

    v = np.asarray(vertices, float)
    local = axis.to_local(v)
    out = []
    for end, sign in ((0, -1.0), (-1, 1.0)):
        loop = axis.to_local(sections.loops[end])
        h = sections.heights[end]
        beyond = np.flatnonzero(sign * (local[:, 2] - h) > 0)
        inside = beyond[Path(loop[:, :2]).contains_points(local[beyond, :2])]
        if inside.size:
            out.append(v[inside[np.argmax(sign * local[inside, 2])]])
        else:
            gap = abs(sections.heights[end] - sections.heights[end - sign]) / 2
            out.append(sections.loops[end].mean(axis=0) + sign * gap * axis.axis)
    return out[0], out[1]


def loft(
    ctrl: np.ndarray,
    tip_lo: np.ndarray,
    tip_hi: np.ndarray,
    axis: np.ndarray,
    method: str = DEFAULT_INTERPOLATION,
) -> LoftSurface:
    """Interpolate section control polygons across sections into a :class:`LoftSurface`.

    Parameters
    ----------
    ctrl : (k, n, 3) float
        Section control points, ordered along the axis.
    tip_lo, tip_hi : (3,) float
        The bone tips before the first and after the last section (mm).
    axis : (3,) float
        Unit axis; the surface leaves each tip perpendicular to it.
    method : {"makima", "pchip", "cubic"}
        Interpolation across sections: ``"cubic"`` is a C2 cubic spline (smoothest, but it
        overshoots into fins where a section changes abruptly, at ledges and ridges);
        ``"pchip"``/``"makima"`` are C1 piecewise cubic Hermite interpolants that do not
        overshoot, stored exactly as a B-spline with triple interior knots.

    Returns
    -------
    LoftSurface
    """
    from scipy.interpolate import Akima1DInterpolator, PchipInterpolator, make_interp_spline

    if method not in INTERPOLATIONS:
        raise ValueError(f"method must be one of {INTERPOLATIONS}, got {method!r}")
    n = ctrl.shape[1]
    rows = np.concatenate(
        [np.repeat(tip_lo[None, None], n, 1), ctrl, np.repeat(tip_hi[None, None], n, 1)]
    )
    step = np.linalg.norm(np.diff(rows, axis=0), axis=2).mean(axis=1)
    step = np.maximum(step, 1e-6)
    v = np.concatenate([[0.0], np.cumsum(step)])

    def radial(d: np.ndarray) -> np.ndarray:
        return d - (d @ axis)[:, None] * axis

    d_lo = radial(ctrl[0] - tip_lo) / step[0]
    d_hi = radial(tip_hi - ctrl[-1]) / step[-1]
    if method == "cubic":
        spl = make_interp_spline(v, rows, k=3, bc_type=([(1, d_lo)], [(1, d_hi)]))
        poles, knots = np.asarray(spl.c, float), np.asarray(spl.t, float)
    else:
        if method == "pchip":
            deriv = PchipInterpolator(v, rows, axis=0).derivative()(v)
        else:
            deriv = Akima1DInterpolator(v, rows, axis=0, method="makima").derivative()(v)
        deriv[0], deriv[-1] = d_lo, d_hi
        poles, knots = _hermite_bspline(v, rows, deriv)
    poles[0] = tip_lo
    poles[-1] = tip_hi
    return LoftSurface(poles=poles, v_knots=knots, v_sections=v[1:-1])


def _hermite_bspline(v: np.ndarray, p: np.ndarray, d: np.ndarray):
    """Piecewise cubic Hermite data (values ``p``, derivatives ``d`` at ``v``) as B-spline
    poles (3 (k - 1) + 1, ...) on a knot vector with triple interior knots (Bezier segments)."""
    h = np.diff(v).reshape(-1, *([1] * (p.ndim - 1)))
    k = len(v) - 1
    poles = np.zeros((3 * k + 1, *p.shape[1:]))
    poles[0::3] = p
    poles[1::3] = p[:-1] + d[:-1] * h / 3.0
    poles[2::3] = p[1:] - d[1:] * h / 3.0
    knots = np.concatenate([[v[0]] * 4, np.repeat(v[1:-1], 3), [v[-1]] * 4])
    return poles, knots


def tessellate(surf: LoftSurface, tolerance: float = 0.05):
    """A watertight, outward triangle mesh of the surface within ``tolerance`` (mm).

    The grid is refined in ``u`` and ``v`` until the surface is within ``tolerance`` of the
    midpoints of the grid edges and of the cell centres, or the grid reaches
    :data:`MAX_GRID_POINTS`; the tip rows become single vertices. The chord error reached is
    ``mesh.metadata["chord_error_mm"]``; ``["grid_capped"]`` says whether the point cap or the
    refinement count stopped it.

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh

    v0, v1 = surf.v_range
    n_u, n_v = surf.nu, len(np.unique(surf.v_knots))
    capped = False
    for _ in range(MAX_REFINE):
        u = np.arange(n_u) * surf.nu / n_u
        v = np.linspace(v0, v1, n_v)
        g = surf.grid(u, v)
        um = (np.arange(n_u) + 0.5) * surf.nu / n_u
        vm = 0.5 * (v[1:] + v[:-1])
        e_u = np.linalg.norm(surf.grid(um, v) - 0.5 * (g + np.roll(g, -1, axis=1)), axis=2).max()
        e_v = np.linalg.norm(surf.grid(u, vm) - 0.5 * (g[1:] + g[:-1]), axis=2).max()
        corners = 0.25 * (g[1:] + g[:-1] + np.roll(g[1:], -1, 1) + np.roll(g[:-1], -1, 1))
        e_c = np.linalg.norm(surf.grid(um, vm) - corners, axis=2).max()
        if max(e_u, e_v, e_c) <= tolerance:
            break
        grow_u = e_u > tolerance or (e_c > tolerance and e_u >= e_v)
        grow_v = e_v > tolerance or (e_c > tolerance and e_v > e_u)
        new_u, new_v = n_u * (2 if grow_u else 1), (2 * n_v - 1) if grow_v else n_v
        if new_u * new_v > MAX_GRID_POINTS:
            log.debug("tessellation stopped at %d x %d points (cap)", n_u, n_v)
            capped = True
            break
        n_u, n_v = new_u, new_v
    else:
        capped = True  # out of refinements
    verts, faces = _grid_mesh(g)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    mesh.metadata["chord_error_mm"] = float(max(e_u, e_v, e_c))
    mesh.metadata["grid_capped"] = capped
    return mesh


def _grid_mesh(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of a (rows, cols, 3) grid periodic in cols with single-point first/last rows."""
    r, c = g.shape[:2]
    inner = g[1:-1].reshape(-1, 3)
    verts = np.vstack([g[0, :1], inner, g[-1, :1]])
    idx = np.arange((r - 2) * c).reshape(r - 2, c) + 1
    top = len(verts) - 1
    j = np.arange(c)
    jn = (j + 1) % c
    fan_lo = np.stack([np.zeros(c, int), idx[0, jn], idx[0, j]], 1)
    fan_hi = np.stack([np.full(c, top), idx[-1, j], idx[-1, jn]], 1)
    a, b = idx[:-1, j], idx[:-1, jn]
    cc, d = idx[1:, j], idx[1:, jn]
    quads = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, cc], -1).reshape(-1, 3)]
    )
    return verts, np.concatenate([fan_lo, quads, fan_hi]).astype(np.int64)

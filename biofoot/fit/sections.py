"""Plane sections of a foot or last: area, girth, convex-hull girth, width, height, gaps.

Transverse sections are cut perpendicular to x (the foot axis) every ``step`` mm from the
pternion; an oblique section (the ball girth) is any plane. Loops come from the vectorised
slicer :func:`biofoot.geometry.sections.slice_loops`. The closed-perimeter girth is the summed
perimeter of a plane's loops; the convex-hull girth is the perimeter of their convex hull, as a
tape measure pulled around the foot would read it. A plane that crosses an open border of the
surface (an open scan) has a gap: its girth is flagged (``gap = True``) and not closed silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.geometry.sections import slice_loops

#: Arc-length resampling step (mm) of section loops before their perimeter is measured.
RESAMPLE_MM = 0.5
#: Gaussian smoothing (mm of arc) of section loops: removes the 1-6 mm ripple that 0.2 mm
#: scanner noise puts in an outline (it would lengthen a 240 mm girth by 1-2.5 mm) and shortens
#: a 20 mm-radius curve by only sigma^2 / (2 r^2) = 0.28 %.
SMOOTH_MM = 1.5
#: ... and at most this share of the loop's equivalent radius (perimeter / 2 pi), so a small
#: loop (a toe, a cone near its apex) shrinks by at most 0.32 %.
SMOOTH_RADIUS_SHARE = 0.08


@dataclass(frozen=True)
class Section:
    """One plane section (mm, mm^2).

    Attributes
    ----------
    distance : float
        Plane position along its normal (mm).
    area : float
        Enclosed area (mm^2; holes subtract).
    girth : float
        Summed perimeter of the closed loops (mm).
    hull_girth : float
        Perimeter of the convex hull of all section points (mm).
    width, height : float
        Extents along the plane's first and second in-plane axes (mm).
    loops : list of (p, 2) float
        Closed loops in the plane's (e1, e2) coordinates.
    gap : bool
        The plane crosses an open border of the surface (open chains not counted in ``girth``).
    """

    distance: float
    area: float
    girth: float
    hull_girth: float
    width: float
    height: float
    loops: list
    gap: bool

    @property
    def empty(self) -> bool:
        return not self.loops


def border_edges(faces: np.ndarray) -> np.ndarray:
    """Edges (k, 2) used by exactly one face (the open borders of a surface)."""
    f = np.asarray(faces, np.int64)
    if len(f) == 0:
        return np.zeros((0, 2), np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    base = int(f.max()) + 1
    u, c = np.unique(e[:, 0] * base + e[:, 1], return_counts=True)  # 1-D keys: fast
    u = u[c == 1]
    return np.column_stack([u // base, u % base])


def crossings(vertices: np.ndarray, edges: np.ndarray, origin, normal, heights) -> np.ndarray:
    """Number of ``edges`` (k, 2) crossing each plane ``(p - origin) . normal = h``."""
    h = np.asarray(heights, float)
    if len(edges) == 0:
        return np.zeros(len(h), int)
    t = (np.asarray(vertices, float) - np.asarray(origin, float)) @ np.asarray(normal, float)
    lo = np.minimum(t[edges[:, 0]], t[edges[:, 1]])
    hi = np.maximum(t[edges[:, 0]], t[edges[:, 1]])
    return np.array([int(np.count_nonzero((lo <= x) & (x < hi))) for x in h])


def hull_perimeter(points: np.ndarray) -> float:
    """Perimeter (mm) of the convex hull of 2-D points (p, 2)."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 3:
        return 0.0
    try:
        hull = ConvexHull(points)
    except QhullError:  # collinear points
        return float(2 * np.ptp(points, axis=0).max())
    ring = points[hull.vertices]
    return float(np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1).sum())


def perimeter(loop: np.ndarray) -> float:
    """Perimeter (mm) of a closed polygon (p, d)."""
    return float(np.linalg.norm(loop - np.roll(loop, 1, axis=0), axis=1).sum())


def signed_area(loop: np.ndarray) -> float:
    """Signed area (mm^2) of a closed 2-D polygon (p, 2); > 0 counter-clockwise."""
    x, y = loop[:, 0], loop[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def smoothed(loop: np.ndarray, sigma: float = SMOOTH_MM) -> np.ndarray:
    """A closed loop (p, d) resampled every :data:`RESAMPLE_MM` of arc and Gaussian-smoothed
    along its arc length (``sigma`` mm, at most :data:`SMOOTH_RADIUS_SHARE` of its equivalent
    radius), so scanner noise does not lengthen its perimeter."""
    from scipy.ndimage import gaussian_filter1d

    seg = np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1)
    total = float(seg.sum())
    n = max(16, int(np.ceil(total / RESAMPLE_MM)))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(n) * total / n
    ring = np.vstack([loop, loop[:1]])
    pts = np.column_stack([np.interp(t, s, ring[:, k]) for k in range(loop.shape[1])])
    sigma = min(sigma, SMOOTH_RADIUS_SHARE * total / (2 * np.pi))
    if sigma <= 0:
        return pts
    return gaussian_filter1d(pts, sigma * n / total, axis=0, mode="wrap")


def section_of(loops2d: list, distance: float, gap: bool) -> Section:
    """A :class:`Section` from a plane's closed loops (2-D, in-plane coordinates).

    The area is the polygons' own; perimeters, the hull girth, width and height come from the
    :func:`smoothed` loops.
    """
    if not loops2d:
        return Section(distance, 0.0, 0.0, 0.0, 0.0, 0.0, [], gap)
    smooth = [smoothed(lp) for lp in loops2d]
    pts = np.vstack(smooth)
    ext = np.ptp(pts, axis=0)
    return Section(
        distance=float(distance),
        area=float(sum(signed_area(lp) for lp in loops2d)),
        girth=float(sum(perimeter(lp) for lp in smooth)),
        hull_girth=hull_perimeter(pts),
        width=float(ext[0]),
        height=float(ext[1]),
        loops=loops2d,
        gap=gap,
    )


def plane_frame(normal, e1=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normal and in-plane axes ``e1, e2`` with ``e1 x e2 = normal``."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    if e1 is None:
        e1 = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = np.asarray(e1, float) - np.dot(e1, n) * n
    e1 = e1 / np.linalg.norm(e1)
    return n, e1, np.cross(n, e1)


def sections(vertices, faces, origin, normal, heights, e1=None, borders=None) -> list[Section]:
    """Sections of a surface by parallel planes ``(p - origin) . normal = h``.

    Parameters
    ----------
    vertices : (n, 3) float
        mm.
    faces : (m, 3) int
    origin : (3,) float
    normal : (3,) float
        Plane normal (normalised here).
    heights : (k,) float
        Increasing plane positions (mm).
    e1 : (3,) float, optional
        First in-plane axis (width); ``e2 = normal x e1`` (height).
    borders : (b, 2) int, optional
        Open border edges (computed when not given).

    Returns
    -------
    list of Section
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n, a1, a2 = plane_frame(normal, e1)
    h = np.asarray(heights, float)
    o = np.asarray(origin, float)
    # only the faces that some plane crosses go to the slicer (a single plane: a few thousand)
    t = (v - o) @ n
    tf = t[f]
    hs = np.sort(h)
    cut = np.searchsorted(hs, tf.max(1), side="right") > np.searchsorted(hs, tf.min(1))
    planes = slice_loops(v, f[cut], o, n, h)
    b = border_edges(f) if borders is None else borders
    gaps = crossings(v, b, o, n, h) > 0
    out = []
    for hk, loops, gap in zip(h, planes, gaps, strict=True):
        out.append(section_of([(lp - o) @ np.stack([a1, a2], 1) for lp in loops], hk, bool(gap)))
    return out


@dataclass(frozen=True)
class SectionTable:
    """Transverse sections every ``step`` mm along x (the thesis's table).

    Attributes
    ----------
    number : (k,) int
        Section number, 1 at the first plane behind the pternion.
    x : (k,) float
        Distance from the pternion (mm).
    area, girth, hull_girth, width, height : (k,) float
        mm^2 and mm (width along y, height along z).
    gap : (k,) bool
    sections : list of Section
    """

    number: np.ndarray
    x: np.ndarray
    area: np.ndarray
    girth: np.ndarray
    hull_girth: np.ndarray
    width: np.ndarray
    height: np.ndarray
    gap: np.ndarray
    sections: list

    def rows(self) -> list[dict]:
        """One dict per section (for CSV/JSON)."""
        return [
            {
                "section": int(self.number[i]),
                "distance_mm": round(float(self.x[i]), 3),
                "area_mm2": round(float(self.area[i]), 2),
                "girth_mm": round(float(self.girth[i]), 3),
                "hull_girth_mm": round(float(self.hull_girth[i]), 3),
                "width_mm": round(float(self.width[i]), 3),
                "height_mm": round(float(self.height[i]), 3),
                "gap": bool(self.gap[i]),
            }
            for i in range(len(self.x))
        ]

    def at(self, x: np.ndarray, name: str) -> np.ndarray:
        """Column ``name`` interpolated at ``x`` (mm); NaN outside the sections."""
        col = getattr(self, name)
        return np.interp(x, self.x, col, left=np.nan, right=np.nan)


def transverse(vertices, faces, length: float, step: float = 5.0) -> SectionTable:
    """Sections perpendicular to x every ``step`` mm, x = ``step`` ... ``length`` (aligned).

    Parameters
    ----------
    vertices : (n, 3) float
        Aligned surface (x forward from the pternion at 0, y across, z up), mm.
    faces : (m, 3) int
    length : float
        Foot or last length (mm).
    step : float
        Spacing (mm), > 0.

    Returns
    -------
    SectionTable
    """
    from biofoot.errors import InputError

    if not step > 0:
        raise InputError(f"section step must be > 0 mm, got {step}")
    x = np.arange(step, length, step)
    secs = sections(vertices, faces, np.zeros(3), (1.0, 0.0, 0.0), x, e1=(0.0, 1.0, 0.0))
    return SectionTable(
        number=np.arange(1, len(x) + 1),
        x=x,
        area=np.array([s.area for s in secs]),
        girth=np.array([s.girth for s in secs]),
        hull_girth=np.array([s.hull_girth for s in secs]),
        width=np.array([s.width for s in secs]),
        height=np.array([s.height for s in secs]),
        gap=np.array([s.gap for s in secs], bool),
        sections=secs,
    )

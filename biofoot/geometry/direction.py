"""Choosing the section direction of a bone: the long axis, or one whose planes cut one loop.

A loft through parallel sections represents a bone exactly only where every plane cuts it in
one closed loop. Along the inertia long axis that holds for most bones, but not for branched
ones: planes along the calcaneus's long axis cut the sustentaculum tali and the anterior
process off the body (up to 10-15 % of the planes, secondary loops up to 15 mm away), and a
single loop per plane must then bridge or drop them. :func:`section_direction` keeps the long
axis when it cuts single loops and otherwise searches the sphere of directions for the one whose
planes cut the least secondary-loop area (:func:`branch_area`), preferring directions near the
long axis among equals.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.geometry.axes import BoneAxis, long_axis, perpendicular_frame, plane_heights
from biofoot.geometry.sections import loop_area, slice_loops

log = logging.getLogger(__name__)

#: Best directions of the decimated copy measured again on the full surface.
FULL_CHECKS = 3
#: Directions tried by the search (a Fibonacci lattice on the half sphere).
N_DIRECTIONS = 120
#: Directions of a second, finer search around the best one: count and cone half-angle (deg).
N_LOCAL, LOCAL_DEG = 40, 12.0
#: The search cuts a copy of the surface decimated to this many triangles (the chosen
#: direction's figures are then measured on the full surface).
SEARCH_FACES = 4000
#: Branch area (mm^2 summed over planes) below which a direction counts as single-loop; also
#: the tolerance within which the search prefers the direction nearest the long axis.
AREA_TOL_MM2 = 1.0


@dataclass(frozen=True)
class DirectionChoice:
    """The section direction chosen for a bone.

    Attributes
    ----------
    axis : BoneAxis
        Frame of the chosen direction (origin at the centre of mass).
    source : str
        ``"inertia"`` (the long axis), ``"searched"`` or ``"user"``.
    branch_area_mm2 : float
        Secondary-loop area of the chosen direction (:func:`branch_area`).
    long_axis_branch_area_mm2 : float
        The same along the inertia long axis.
    long_axis_multi_planes : int
        Planes with several loops along the long axis.
    angle_deg : float
        Angle between the chosen direction and the long axis (deg).
    tried : int
        Directions evaluated.
    """

    axis: BoneAxis
    source: str
    branch_area_mm2: float
    long_axis_branch_area_mm2: float
    long_axis_multi_planes: int
    angle_deg: float
    tried: int

    def as_dict(self) -> dict:
        return {
            "source": self.source,
            "branch_area_mm2": self.branch_area_mm2,
            "long_axis_branch_area_mm2": self.long_axis_branch_area_mm2,
            "long_axis_multi_loop_planes": self.long_axis_multi_planes,
            "angle_to_long_axis_deg": self.angle_deg,
            "directions_tried": self.tried,
        }


def branch_area(
    vertices: np.ndarray, faces: np.ndarray, axis: BoneAxis, spacing: float
) -> tuple[float, int]:
    """Area (mm^2, summed over the planes) a one-loop-per-plane loft cannot follow.

    Planes ``spacing`` mm apart along ``axis`` (:func:`~biofoot.geometry.axes.plane_heights`);
    per plane, the area of every outer loop but the
    largest one (branches, processes cut off the body) plus the area of the holes.

    Returns
    -------
    area : float
        Secondary-loop area summed over the planes (mm^2).
    multi : int
        Number of planes with more than one loop.
    """
    h = plane_heights(axis, spacing)
    raw = slice_loops(vertices, faces, axis.origin, axis.axis, h)
    total, multi = 0.0, 0
    for loops in raw:
        if len(loops) < 2:
            continue
        multi += 1
        a = np.array([loop_area(p, axis.e1, axis.e2) for p in loops])
        outer = np.sort(a[a > 0])
        total += float(outer[:-1].sum() - a[a < 0].sum())
    return total, multi


def _along(base: BoneAxis, d: np.ndarray, vertices: np.ndarray) -> BoneAxis:
    """The frame of ``base`` (same origin) turned to the unit direction ``d``."""
    d = d / np.linalg.norm(d)
    e1, e2 = perpendicular_frame(d, base.e1)
    t = (vertices - base.origin) @ d
    return BoneAxis(base.origin, d, e1, e2, float(t.min()), float(t.max()), np.zeros(3))


def _fibonacci(n: int) -> np.ndarray:
    """(n, 3) unit vectors evenly over the half sphere z >= 0."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - i / n)
    th = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)


def _cone(axis: np.ndarray, n: int, half_deg: float) -> np.ndarray:
    """(n, 3) unit vectors spread over a cone of ``half_deg`` around ``axis``."""
    i = np.arange(n) + 0.5
    c = 1.0 - (i / n) * (1.0 - np.cos(np.radians(half_deg)))
    s = np.sqrt(1.0 - c**2)
    th = np.pi * (1.0 + 5.0**0.5) * i
    e1 = np.eye(3)[np.argmin(np.abs(axis))]
    e1 = e1 - (e1 @ axis) * axis
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return c[:, None] * axis + s[:, None] * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)


def section_direction(
    vertices: np.ndarray, faces: np.ndarray, spacing: float, direction=None, search: bool = True
) -> DirectionChoice:
    """The direction of the section planes of a closed bone surface.

    Parameters
    ----------
    vertices : (n, 3) float
        Surface vertices (mm).
    faces : (m, 3) int
        Outward triangles of a closed surface.
    spacing : float
        Plane spacing (mm).
    direction : (3,) float, optional
        A user axis: used as it is (``source="user"``).
    search : bool
        Search other directions when the long axis cuts secondary loops; False keeps the
        long axis.

    Returns
    -------
    DirectionChoice
    """
    v, f = np.asarray(vertices, float), np.asarray(faces)
    ax0 = long_axis(v, f)
    a0, m0 = branch_area(v, f, ax0, spacing)
    if direction is not None:
        ax = long_axis(v, f, direction)
        a, _ = branch_area(v, f, ax, spacing)
        ang = float(np.degrees(np.arccos(min(1.0, abs(ax.axis @ ax0.axis)))))
        return DirectionChoice(ax, "user", a, a0, m0, ang, 1)
    if not search or a0 <= AREA_TOL_MM2:
        return DirectionChoice(ax0, "inertia", a0, a0, m0, 0.0, 1)
    sv, sf = v, f
    if len(f) > SEARCH_FACES:
        import trimesh

        low = trimesh.Trimesh(v, f, process=False).simplify_quadric_decimation(
            face_count=SEARCH_FACES
        )
        sv, sf = np.asarray(low.vertices, float), np.asarray(low.faces)
    cands = [(branch_area(sv, sf, ax0, spacing)[0], 0.0, ax0)]

    def trial(dirs):
        for d in dirs:
            ax = _along(ax0, d, sv)
            a, _ = branch_area(sv, sf, ax, spacing)
            cands.append((a, float(np.degrees(np.arccos(min(1.0, abs(d @ ax0.axis))))), ax))

    trial(_fibonacci(N_DIRECTIONS))
    best = min(cands, key=lambda c: c[0])
    if best[0] > AREA_TOL_MM2:
        trial(_cone(best[2].axis, N_LOCAL, LOCAL_DEG))
    # the decimated copy ranks the directions; the best few are measured again on the full
    # surface, with the long axis (on the VHF calcaneus the copy's best cut 44 mm^2 at full
    # resolution, the long axis 27: the loft dropped a flap, max 2.7 mm)
    full = [(a0, 0.0, ax0)]
    for _, ang, ax in sorted(cands[1:], key=lambda c: (c[0], c[1]))[:FULL_CHECKS]:
        ax = _along(ax0, ax.axis, v)
        full.append((branch_area(v, f, ax, spacing)[0], ang, ax))
    low = min(c[0] for c in full)
    area, ang, ax = min((c for c in full if c[0] <= low + AREA_TOL_MM2), key=lambda c: c[1])
    if ax is ax0:
        log.info(
            "section direction: long axis kept (%.0f mm^2 of secondary loops on %d planes; "
            "no searched direction cuts less on the full surface)",
            a0,
            m0,
        )
        return DirectionChoice(ax0, "inertia", a0, a0, m0, 0.0, len(cands))
    log.info(
        "section direction: long axis cuts %.0f mm^2 of secondary loops on %d planes; "
        "a direction %.0f deg from it cuts %.1f mm^2 (%d tried)",
        a0,
        m0,
        ang,
        area,
        len(cands),
    )
    return DirectionChoice(ax, "searched", area, a0, m0, ang, len(cands))

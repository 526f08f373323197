"""Rebuild one bone surface as a smooth B-spline solid, with a two-way deviation report.

``rebuild_bone(mesh)`` runs: input checks → long axis → planes every ``spacing`` mm (plus
half-way planes where consecutive sections jump, :func:`refined_sections`) → one loop per
plane → periodic B-spline per section on a common parametrisation → one B-spline surface
through them, closed at the tips → OpenCASCADE solid (checked) → tessellation → two-way
deviation. ``write_rebuild`` writes the STEP (and checks its re-imported volume), the rebuilt
STL and the deviation picture.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from biofoot.errors import InputError, StageError
from biofoot.geometry import checks, deviation
from biofoot.geometry import solid as occ
from biofoot.geometry import surface as loftsurf
from biofoot.geometry.axes import BoneAxis, long_axis, plane_heights
from biofoot.geometry.direction import AREA_TOL_MM2, section_direction
from biofoot.geometry.remesh import DEFAULT_VOXEL_MM, fold_free_surface
from biofoot.geometry.sections import Sections, loop_jumps, select_loops, slice_loops

log = logging.getLogger(__name__)

#: Default section spacing (mm).
DEFAULT_SPACING_MM = 1.0
#: Default chord tolerance (mm) of the tessellation handed to the mesher.
DEFAULT_TOLERANCE_MM = 0.05
#: Chord tolerance (mm) of the tessellation the deviation is measured on (finer, so its own
#: error does not show in the figures).
DEVIATION_TOLERANCE_MM = 0.03
#: Consecutive sections farther apart than this (mm, :func:`~biofoot.geometry.sections.loop_jumps`)
#: get an extra plane half-way (the surface there runs nearly parallel to the planes, which a
#: loft through the regular planes alone turns into a slanted curtain).
JUMP_MM = 1.5
#: Extra planes are inserted at most this many times between two regular planes (halving the
#: gap each time: down to ``spacing / 2**MAX_REFINE_LEVELS``).
MAX_REFINE_LEVELS = 4
#: Largest relative volume change (%) accepted for the STEP round trip.
STEP_ROUNDTRIP_PCT = 0.5


@dataclass(frozen=True)
class Rebuild:
    """A rebuilt bone.

    Attributes
    ----------
    name : str
        Bone name.
    original : trimesh.Trimesh
        The checked input surface (mm).
    axis : BoneAxis
        Long axis and frame.
    sections : Sections
        The kept section loops.
    surface : LoftSurface
        The B-spline surface.
    solid : OCP.TopoDS.TopoDS_Solid
        The valid closed solid.
    mesh : trimesh.Trimesh
        The surface for the tet mesher: watertight and free of self-intersections
        (:func:`biofoot.geometry.remesh.fold_free_surface` of the tessellation), within the
        distances to the solid given in ``report["mesher_surface"]``.
    report : dict
        Deviation figures (both ways), volumes, section and timing information.
    d_vertices : (n,) float
        Deviation (mm) at each vertex of ``original`` (for the colour plot).
    loft_mesh : trimesh.Trimesh
        The tessellation of the B-spline surface itself at the requested chord tolerance
        (watertight; it may fold over itself by hundredths of a mm at ledges).
    """

    name: str
    original: object
    axis: BoneAxis
    sections: Sections
    surface: loftsurf.LoftSurface
    solid: object
    mesh: object
    report: dict
    d_vertices: np.ndarray = field(repr=False)
    loft_mesh: object = field(default=None, repr=False)


#: The deviation report's own threshold: a rebuild with less than this share of the surface
#: within ±WITHIN_MM (both ways) is flagged (``below_threshold`` in the report) and warned
#: about; every bone of the VHF foot is >= 98.8 % (docs/rebuild.md), a two-body STL 49.6 %.
WITHIN_THRESHOLD = 0.95


def _flag_deviation(rep: dict, name: str) -> None:
    key = f"within_{deviation.WITHIN_MM}mm"
    rep["within_threshold"] = WITHIN_THRESHOLD
    rep["below_threshold"] = bool(rep[key] < WITHIN_THRESHOLD)
    if rep["below_threshold"]:
        log.warning(
            "%s: only %.1f %% of the surface within ±%g mm (threshold %.0f %%): the rebuild "
            "does not follow the bone; see the deviation report",
            name or "bone",
            100 * rep[key],
            deviation.WITHIN_MM,
            100 * WITHIN_THRESHOLD,
        )


#: Bytes per cell of the mesher-surface grid at its peak (distance field, masks, marching
#: cubes; measured ~20 on the VHF talus, rounded up).
GRID_BYTES_PER_CELL = 32


def _check_memory(mesh, spacing: float, voxel: float, name: str) -> None:
    """Refuse a rebuild whose voxel grid would exceed the memory budget, before allocating."""
    from biofoot.guards import check_memory

    if not (voxel > 0 and np.isfinite(voxel)):
        raise InputError(f"{name or 'bone'}: voxel must be > 0 mm, got {voxel}")
    ext = np.ptp(np.asarray(mesh.vertices), axis=0)
    cells = float(np.prod(ext / voxel + 8))
    check_memory(
        cells * GRID_BYTES_PER_CELL,
        f"{name or 'bone'}: rebuild on a {voxel:g} mm grid over {np.round(ext, 1).tolist()} mm",
        "is the surface in mm?",
    )


def refined_sections(
    vertices: np.ndarray,
    faces: np.ndarray,
    axis: BoneAxis,
    heights: np.ndarray,
    *,
    jump: float = JUMP_MM,
    levels: int = MAX_REFINE_LEVELS,
) -> tuple[Sections, int]:
    """Sections on the regular planes ``heights`` (k,) plus extra planes where they jump.

    Where two consecutive kept loops are more than ``jump`` mm apart
    (:func:`~biofoot.geometry.sections.loop_jumps`: the surface runs nearly parallel to the
    planes between them, at a ledge, a pit wall, a branch joining the body), a plane is added
    half-way and the loops are selected again; this is repeated up to ``levels`` times. A loft
    through the regular planes alone spans such a jump with a slanted curtain that misses the
    true surface by up to half a spacing; the extra planes put sections where the shape
    changes. Every section is still an exact cut of the input surface; the threshold is in mm,
    not relative to the spacing, so the loft never spans more than ``jump`` mm radially unless
    ``levels`` runs out.

    Returns
    -------
    sections : Sections
    added : int
        Number of extra planes.
    """
    v, f = np.asarray(vertices, float), np.asarray(faces)
    h = np.asarray(heights, float)
    sec = select_loops(slice_loops(v, f, axis.origin, axis.axis, h), h, axis.e1, axis.e2)
    added = 0
    for _ in range(levels):
        if len(sec.loops) < 2:
            break
        big = np.flatnonzero(loop_jumps(sec.loops, axis.e1, axis.e2) > jump)
        if not big.size:
            break
        new = 0.5 * (sec.heights[big] + sec.heights[big + 1])
        added += len(new)
        h = np.sort(np.concatenate([h, new]))
        sec = select_loops(slice_loops(v, f, axis.origin, axis.axis, h), h, axis.e1, axis.e2)
    return sec, added


def rebuild_bone(
    mesh,
    spacing: float = DEFAULT_SPACING_MM,
    *,
    name: str = "",
    direction=None,
    tolerance: float = DEFAULT_TOLERANCE_MM,
    units: str = "auto",
    repair: bool = True,
    report: bool = True,
    interpolation: str = loftsurf.DEFAULT_INTERPOLATION,
    refine: bool = True,
    search: bool = True,
    voxel: float = DEFAULT_VOXEL_MM,
) -> Rebuild:
    """Rebuild a bone surface as a smooth closed B-spline solid.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed bone surface (mm); not changed.
    spacing : float
        Distance between section planes (mm).
    name : str
        Bone name (messages, report, file names).
    direction : (3,) float, optional
        User section direction; default: the smallest-moment principal axis (long axis), or,
        when its planes cut secondary loops and ``search`` is on, the direction found by
        :func:`biofoot.geometry.direction.section_direction`.
    tolerance : float
        Chord tolerance (mm) of the tessellation of the B-spline surface ``Rebuild.loft_mesh``.
    voxel : float
        Grid spacing (mm) of the fold-free mesher surface ``Rebuild.mesh``.
    units, repair
        See :func:`biofoot.geometry.checks.checked_mesh`.
    report : bool
        Compute the two-way deviation (the costliest step).
    interpolation : {"makima", "pchip", "cubic"}
        Interpolation across sections, see :func:`biofoot.geometry.surface.loft`.
    refine : bool
        Add planes half-way where consecutive sections jump (:func:`refined_sections`); False
        keeps only the regular planes.
    search : bool
        Search for a single-loop section direction when the long axis cuts branches.

    Returns
    -------
    Rebuild
    """
    timing: dict[str, float] = {}
    t0, cpu0 = time.perf_counter(), time.process_time()
    checks.check_spacing(float("inf"), spacing, name)  # finite and > 0, before any work
    original, notes = checks.checked_mesh(
        mesh, name=name, units=units, repair=repair, several="refuse"
    )
    _check_memory(original, spacing, voxel, name)
    choice = section_direction(original.vertices, original.faces, spacing, direction, search=search)
    ax = choice.axis
    checks.check_spacing(ax.length, spacing, name)
    heights = plane_heights(ax, spacing)
    levels = MAX_REFINE_LEVELS if refine else 0
    sec, n_added = refined_sections(original.vertices, original.faces, ax, heights, levels=levels)
    if choice.source == "searched":
        # the search ranks directions by their secondary loops on the regular planes; what the
        # loft loses is the loops dropped on the refined planes too (VHF calcaneus: 108 mm^2
        # along the searched direction, 37 along the long axis; max deviation 2.6 vs 2.4 mm)
        ax0 = long_axis(original.vertices, original.faces)
        h0 = plane_heights(ax0, spacing)
        sec0, n0 = refined_sections(original.vertices, original.faces, ax0, h0, levels=levels)
        if sec0.dropped_area_mm2 + AREA_TOL_MM2 < sec.dropped_area_mm2:
            notes.append(
                f"long axis kept: its sections drop {sec0.dropped_area_mm2:.0f} mm^2 of "
                f"secondary loops, those of the searched direction ({choice.angle_deg:.0f} deg "
                f"off) {sec.dropped_area_mm2:.0f} mm^2"
            )
            choice = replace(
                choice,
                axis=ax0,
                source="inertia",
                branch_area_mm2=choice.long_axis_branch_area_mm2,
                angle_deg=0.0,
            )
            ax, heights, sec, n_added = ax0, h0, sec0, n0
    if choice.source == "searched":
        notes.append(
            f"long axis cut {choice.long_axis_multi_planes} planes in several loops "
            f"({choice.long_axis_branch_area_mm2:.0f} mm^2 of secondary loops); sections "
            f"taken along a direction {choice.angle_deg:.0f} deg from it instead "
            f"({choice.branch_area_mm2:.1f} mm^2)"
        )
    if n_added:
        notes.append(
            f"{n_added} planes added between the {len(heights)} regular ones where sections "
            f"jumped > {JUMP_MM:g} mm (down to {spacing / 2**MAX_REFINE_LEVELS:g} mm apart)"
        )
    if len(sec.loops) < checks.MIN_SECTIONS:
        raise StageError(f"{name or 'bone'}: only {len(sec.loops)} usable sections")
    timing["sections_s"] = time.perf_counter() - t0
    t = time.perf_counter()
    n = loftsurf.n_controls(sec)
    ctrl = loftsurf.section_controls(sec, ax, n)
    lo, hi = loftsurf.tips(original.vertices, ax, sec)
    surf = loftsurf.loft(ctrl, lo, hi, ax.axis, interpolation)
    timing["fit_s"] = time.perf_counter() - t
    t = time.perf_counter()
    solid = occ.make_solid(surf, name)
    timing["solid_s"] = time.perf_counter() - t
    t = time.perf_counter()
    out_mesh = loftsurf.tessellate(surf, tolerance)
    fine = out_mesh
    meta = out_mesh.metadata
    if report and meta["chord_error_mm"] > DEVIATION_TOLERANCE_MM and not meta["grid_capped"]:
        fine = loftsurf.tessellate(surf, DEVIATION_TOLERANCE_MM)  # (a capped grid cannot grow)
    chord = out_mesh.metadata["chord_error_mm"]
    if chord > tolerance:
        notes.append(f"tessellation within {chord:.3f} mm, not the {tolerance:g} mm asked")
        log.info("%s: %s", name or "bone", notes[-1])
    mesher = fold_free_surface(fine, ax, voxel, name)
    timing["tessellation_s"] = time.perf_counter() - t
    d_mesher = np.abs(deviation.signed_distance(fine.vertices, fine.faces, mesher.vertices))
    v_orig = float(original.volume)
    v_solid = surf.volume()
    rep: dict = {
        "name": name,
        "spacing_mm": float(spacing),
        "axis": {
            "origin": ax.origin,
            "direction": ax.axis,
            "length_mm": ax.length,
            **choice.as_dict(),
        },
        "sections": len(sec.loops),
        "planes": len(heights),
        "refined_planes": n_added,
        "multi_loop_planes": len(sec.multi_loop_planes),
        "bridged_loops": sec.bridged,
        "dropped_loop_area_mm2": sec.dropped_area_mm2,
        "controls_per_section": n,
        "interpolation": interpolation,
        "volume_original_mm3": v_orig,
        "volume_rebuilt_mm3": v_solid,
        "volume_error_pct": 100.0 * (v_solid - v_orig) / v_orig,
        "tessellation": {
            "tolerance_mm": float(tolerance),
            "chord_error_mm": out_mesh.metadata["chord_error_mm"],
            "triangles": len(out_mesh.faces),
            "watertight": bool(out_mesh.is_watertight),
            "volume_mm3": float(out_mesh.volume),
        },
        "mesher_surface": {
            "voxel_mm": float(voxel),
            "triangles": len(mesher.faces),
            "watertight": bool(mesher.is_watertight),
            "self_intersecting_triangles": checks.self_intersections(mesher.vertices, mesher.faces),
            "volume_mm3": float(mesher.volume),
            "distance_to_solid_rms_mm": float(np.sqrt(np.mean(d_mesher**2))),
            "distance_to_solid_p99_mm": float(np.percentile(d_mesher, 99)),
            "distance_to_solid_max_mm": float(d_mesher.max()),
        },
        "solid_valid": occ.is_valid_closed(solid),
        "notes": notes + sec.notes,
    }
    d_vert = np.zeros(len(original.vertices))
    if report:
        t = time.perf_counter()
        dev, d_vert = deviation.two_way(original, fine)
        rep.update(dev)
        timing["deviation_s"] = time.perf_counter() - t
        _flag_deviation(rep, name)
    timing["total_s"] = time.perf_counter() - t0
    timing["cpu_s"] = time.process_time() - cpu0
    rep["timing"] = timing
    log.info(
        "%s: %d sections, %d controls, volume error %.3f %%, within ±0.3 mm %.1f %% (%.1f s)",
        name or "bone",
        len(sec.loops),
        n,
        rep["volume_error_pct"],
        100 * rep.get(f"within_{deviation.WITHIN_MM}mm", float("nan")),
        timing["total_s"],
    )
    return Rebuild(name, original, ax, sec, surf, solid, mesher, rep, d_vert, out_mesh)


def write_rebuild(rb: Rebuild, out_dir: str | Path, *, png: bool = True) -> dict:
    """Write ``<name>.step``, ``<name>_rebuilt.stl`` and ``<name>_deviation.png`` into ``out_dir``.

    The STEP file is read back and its volume compared with the solid's (``step_roundtrip``
    in the returned report); a difference over :data:`STEP_ROUNDTRIP_PCT` raises.

    Returns
    -------
    dict
        The bone's report with the file names and the STEP round trip added.
    """
    from biofoot.io.atomic import atomic_path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = rb.name or "bone"
    step = occ.write_step(rb.solid, out / f"{name}.step", name)
    # the same OpenCASCADE volume integration on both sides of the round trip
    v_back = occ.volume(occ.read_step(step))
    v = occ.volume(rb.solid)
    err = 100.0 * (v_back - v) / v
    if abs(err) > STEP_ROUNDTRIP_PCT:
        why = ""
        if abs(v_back + v) <= 1e-3 * abs(v):
            # same magnitude, opposite sign: the reader oriented the shell the other way (its
            # shape healing classifies points; VHF toe group 3, whose B-spline volume is 5 %
            # off the solid's, does this)
            why = " (read back inside out)"
        raise StageError(
            f"{step}: re-imported volume {v_back:.1f} mm^3 differs by {err:.3f} % from {v:.1f}{why}"
        )
    with atomic_path(out / f"{name}_rebuilt.stl") as tmp:
        rb.mesh.export(tmp)
    rep = dict(rb.report)
    rep["step_roundtrip"] = {"exported_mm3": v, "reimported_mm3": v_back, "error_pct": err}
    rep["files"] = {"step": step.name, "stl": f"{name}_rebuilt.stl"}
    if png and "original_to_rebuilt" in rep:
        w = 100 * rep[f"within_{deviation.WITHIN_MM}mm"]
        title = (
            f"{name}: {w:.1f} % within ±{deviation.WITHIN_MM} mm, max {rep['max_abs_mm']:.2f} mm"
        )
        deviation.deviation_png(
            rb.original.vertices,
            rb.original.faces,
            rb.d_vertices,
            out / f"{name}_deviation.png",
            title,
        )
        rep["files"]["png"] = f"{name}_deviation.png"
    return rep

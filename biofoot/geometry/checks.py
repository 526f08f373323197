"""Input checks of a bone surface before it is rebuilt.

Each problem is either repaired (with a note for the report and a log line) or refused with an
:class:`~biofoot.errors.InputError` naming the bone and the problem:

- units: extents below :data:`METRES_MAX_EXTENT` suggest metres → :class:`UnitsWarning`, and the
  mesh is scaled to mm (``units="auto"``); ``units="m"`` scales silently, ``"mm"`` never;
- not watertight / inconsistent winding → :func:`biofoot.imaging.surfaces.repair`;
- self-intersecting triangles (MeshFix's detector) → MeshFix repair, checked again;
- inward normals → inverted;
- a bone too short along its axis for the section spacing → refused.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: A bone whose largest extent is below this (in file units) is taken to be in metres: the
#: smallest foot bone (a cuneiform) is ~15 mm, the largest (calcaneus) ~0.09 m.
METRES_MAX_EXTENT = 1.0
#: Metres → mm.
MM_PER_M = 1000.0
#: Fewest section planes a rebuild accepts.
MIN_SECTIONS = 5


#: A bone whose largest extent (in mm, after any unit conversion) is above this is refused: the
#: longest bone in a foot CT (the distal tibia as cut by the scan) is well below it, while a
#: bone in cm read as mm (x 10) or a mm file read as metres (x 1000) is far above.
MAX_BONE_EXTENT_MM = 350.0
#: ... and below this (a sesamoid is ~5 mm; a file in metres read as mm is ~0.05).
MIN_BONE_EXTENT_MM = 1.0
#: Enclosed volume below this share of the bounding box is "no volume" (a flat or open surface).
MIN_VOLUME_SHARE = 1e-6


def one_line(exc: BaseException, limit: int = 200) -> str:
    """An exception as one short line (library messages can span lines)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def load_surface(path):
    """A triangle surface from an STL/PLY/OBJ file; a corrupt file is an InputError naming it."""
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types on a corrupt file
        raise InputError(
            f"{path}: not a readable surface mesh ({type(exc).__name__}: {one_line(exc)})"
        ) from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path}: holds no triangles")
    return mesh


class UnitsWarning(UserWarning):
    """A surface's extents suggest it is not in mm."""


def self_intersections(vertices: np.ndarray, faces: np.ndarray) -> int:
    """Number of self-intersecting triangles (MeshFix ``select_intersecting_triangles``)."""
    import pymeshfix

    t = pymeshfix.PyTMesh()
    t.set_quiet(True)
    t.load_array(np.ascontiguousarray(vertices, float), np.ascontiguousarray(faces, np.int32))
    return len(np.asarray(t.select_intersecting_triangles(justproper=True)))


#: Detached bodies adding up to at most this share of a surface's volume are fragments
#: (dropped, noted); larger ones are kept and show in the section report.
FRAGMENT_SHARE = 0.01


def bodies(mesh) -> tuple[list, float]:
    """The separate bodies of a surface, largest volume first, and the share (0..1) of the
    total volume outside the largest one."""
    parts = mesh.split(only_watertight=False) if mesh.body_count > 1 else [mesh]
    parts = sorted(parts, key=lambda m: -abs(m.volume))
    vol = [abs(m.volume) for m in parts]
    return parts, float(sum(vol[1:]) / sum(vol)) if sum(vol) > 0 else 0.0


def checked_mesh(
    mesh,
    *,
    name: str = "",
    units: str = "auto",
    repair: bool = True,
    intersections: bool = True,
    several: str = "keep",
):
    """A watertight, outward, non-self-intersecting copy of ``mesh`` in mm, and notes.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The bone surface (not changed).
    name : str
        The bone name used in messages.
    units : {"auto", "mm", "m"}
        Units of the mesh; ``"auto"`` warns and converts when extents suggest metres.
    repair : bool
        Repair a non-watertight or self-intersecting surface (else refuse it).
    intersections : bool
        Look for self-intersections at all (the slowest check on large meshes).
    several : {"keep", "refuse"}
        Detached bodies over :data:`FRAGMENT_SHARE` of the volume: kept, or refused (a rebuild
        of one bone through two bodies loses half of them).

    Returns
    -------
    mesh : trimesh.Trimesh
    notes : list of str
    """
    import trimesh

    from biofoot.imaging.surfaces import repair as repair_surface

    label = name or "bone"
    if units not in ("auto", "mm", "m"):
        raise InputError(f"{label}: units must be 'auto', 'mm' or 'm', got {units!r}")
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces)
    if len(f) < 4 or not np.all(np.isfinite(v)):
        raise InputError(f"{label}: needs >= 4 triangles with finite vertices, got {len(f)}")
    notes: list[str] = []
    out = trimesh.Trimesh(v.copy(), f.copy(), process=True)
    ext = float(np.ptp(out.vertices, axis=0).max())
    if units == "m" or (units == "auto" and ext < METRES_MAX_EXTENT):
        if units == "auto":
            warnings.warn(
                f"{label}: extents {ext:.4g} (largest) suggest metres; scaling by 1000 to mm "
                "(--units mm keeps them)",
                UnitsWarning,
                stacklevel=3,
            )
        out.apply_scale(MM_PER_M)
        notes.append("scaled from metres to mm")
        ext *= MM_PER_M
    if ext > MAX_BONE_EXTENT_MM:
        hint = " (units='m' on a file in mm?)" if units == "m" else " (is the file in cm?)"
        raise InputError(
            f"{label}: largest extent {ext:.4g} mm is longer than any foot bone "
            f"(<= {MAX_BONE_EXTENT_MM:g} mm){hint}; scale the surface to mm"
        )
    if ext < MIN_BONE_EXTENT_MM:
        raise InputError(
            f"{label}: largest extent {ext:.4g} mm is too small for any bone "
            f"(>= {MIN_BONE_EXTENT_MM:g} mm); is the file in metres (units='m')?"
        )
    thin = float(np.ptp(out.vertices, axis=0).min())
    if thin <= 1e-9 * ext:
        raise InputError(
            f"{label}: the surface is flat (extent {thin:.3g} mm across, {ext:.4g} mm along): "
            "it encloses no volume"
        )
    if not out.is_watertight or not out.is_winding_consistent:
        if not repair:
            raise InputError(f"{label}: surface is not watertight (repair=False)")
        n_open = int(len(out.edges) - 2 * len(out.edges_unique)) if out.edges.size else 0
        out = repair_surface(out, name=label)
        notes.append(f"repaired a non-watertight surface (open edges: {abs(n_open)})")
        log.warning("%s: surface was not watertight; repaired", label)
    n_x = self_intersections(out.vertices, out.faces) if intersections else 0
    if n_x:
        if not repair:
            raise InputError(f"{label}: {n_x} self-intersecting triangles (repair=False)")
        out = _fix_intersections(out, label)
        notes.append(f"removed {n_x} self-intersecting triangles (MeshFix)")
        log.warning("%s: %d self-intersecting triangles; repaired", label, n_x)
    box = float(np.prod(np.maximum(np.ptp(out.vertices, axis=0), 1e-12)))
    if not abs(out.volume) > MIN_VOLUME_SHARE * box:
        raise InputError(
            f"{label}: the surface encloses no volume ({out.volume:.3g} mm^3 in a "
            f"{box:.3g} mm^3 box): a flat, open or degenerate surface"
        )
    if out.volume < 0:
        out.invert()
        notes.append("inverted inward-facing normals")
    parts, share = bodies(out)
    if len(parts) > 1:
        small = sum(abs(m.volume) for m in parts[1:])
        if share <= FRAGMENT_SHARE:
            out = parts[0]
            notes.append(
                f"{len(parts) - 1} detached fragment(s) dropped ({small:.1f} mm^3, "
                f"{100 * share:.2f} % of the volume)"
            )
            log.info("%s: %s", label, notes[-1])
        elif several == "refuse":
            vols = ", ".join(f"{abs(m.volume):.0f}" for m in parts[:6])
            raise InputError(
                f"{label}: the surface holds {len(parts)} separate bodies (volumes {vols} mm^3; "
                f"{100 * share:.1f} % outside the largest): one bone per file; split it "
                "(e.g. trimesh split) and rebuild each body"
            )
    return out, notes


def _fix_intersections(mesh, label: str):
    import pymeshfix
    import trimesh

    fixer = pymeshfix.MeshFix(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32))
    from biofoot.capture import library_output

    with library_output("meshfix"):
        fixer.repair(joincomp=False, remove_smallest_components=True)
    out = trimesh.Trimesh(np.asarray(fixer.points), np.asarray(fixer.faces), process=True)
    if not out.is_watertight or self_intersections(out.vertices, out.faces):
        raise InputError(f"{label}: self-intersecting surface could not be repaired")
    if out.volume < 0:
        out.invert()
    return out


def check_spacing(length: float, spacing: float, name: str = "") -> None:
    """Refuse a spacing that gives fewer than :data:`MIN_SECTIONS` planes along ``length``."""
    label = name or "bone"
    if not np.isfinite(spacing) or spacing <= 0:
        raise InputError(f"{label}: spacing must be > 0 mm, got {spacing}")
    if length / spacing < MIN_SECTIONS + 1:
        raise InputError(
            f"{label}: {length:.2f} mm along its axis is too small for a {spacing:g} mm spacing "
            f"(needs >= {MIN_SECTIONS} sections): use a spacing <= "
            f"{length / (MIN_SECTIONS + 1):.2g} mm"
        )

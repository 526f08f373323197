"""``biofoot validate``: an FE result against unloaded and/or loaded scans, with its files.

Outputs (``out``): ``validate.json`` (every number), ``validate.vtu`` (the skin with point data
``zone``, ``fe_displacement``, ``shape_residual``, ``loaded_distance``,
``measured_displacement``, ``displacement_difference``), PNG maps of each, ``validate.html``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.validate.compare import (
    compare_scan,
    displacement_comparison,
    loaded_shape_change,
    normal_comparison,
    normal_displacement,
    scan_summary,
)
from biofoot.validate.register import MIN_OVERLAP, read_scan
from biofoot.validate.skin import ZONES, Skin, read_skin, vertex_normals

log = logging.getLogger(__name__)

LOADED_FRAMES = ("unloaded", "register", "model")


def validate_arrays(
    skin: Skin, unloaded=None, loaded=None, *, loaded_frame: str = "unloaded", field: bool = True
) -> tuple[dict, dict]:
    """Compare scans (:class:`~biofoot.validate.register.Scan`) with the skin.

    Parameters
    ----------
    skin : Skin
    unloaded, loaded : Scan, optional
        At least one.
    loaded_frame : str
        How the loaded scan reaches the model frame: ``"unloaded"`` (the same scanner frame as
        the unloaded scan: its rigid transform is used; default when both are given),
        ``"register"`` (its own rigid fit to the deformed skin; absorbs rigid motion) or
        ``"model"`` (already in model coordinates).
    field : bool
        With both scans, also the full displacement vector field by non-rigid registration
        (:func:`biofoot.validate.nonrigid.nonrigid_field`, a few seconds; the normal
        displacement is always measured).

    Returns
    -------
    summary : dict
        JSON-ready numbers.
    fields : dict
        Per-skin-vertex arrays (NaN where not seen) for the VTU and the maps.
    """
    from biofoot.validate.register import Registration

    if unloaded is None and loaded is None:
        raise InputError("validate needs an unloaded or a loaded scan (or both)")
    if loaded_frame not in LOADED_FRAMES:
        raise InputError(f"loaded_frame must be one of {LOADED_FRAMES}, got {loaded_frame!r}")
    summary: dict = {
        "skin": {"vertices": len(skin.vertices), "faces": len(skin.faces)},
        "model_shape_change": loaded_shape_change(skin),
    }
    fields: dict = {
        "zone": skin.zone.astype(float),
        "fe_displacement": skin.displacement,
        "fe_displacement_magnitude": np.linalg.norm(skin.displacement, axis=1),
    }
    cu = cl = None
    if unloaded is not None:
        cu = compare_scan(unloaded, skin.vertices, skin, None, None)
        summary["unloaded"] = scan_summary(cu) | {"file": unloaded.path, "unit": unloaded.unit}
        fields["shape_residual"] = cu.skin_map
    if loaded is not None:
        reg = None
        frame = loaded_frame if cu is not None or loaded_frame != "unloaded" else "register"
        if frame == "unloaded":
            reg = cu.registration
        elif frame == "model":
            reg = Registration(np.eye(3), np.zeros(3), float("nan"), float("nan"), False, 0)
        cl = compare_scan(loaded, skin.deformed, skin, reg, None)
        if reg is not None:
            ov = float(np.mean(np.abs(cl.distance) < 2.0))
            if ov < MIN_OVERLAP:
                raise InputError(
                    f"{loaded.path}: too little overlap with the deformed skin in the "
                    f"{frame!r} frame: {ov:.0%} of its points within 2 mm (need "
                    f"{MIN_OVERLAP:.0%}); was it taken in another scanner frame? "
                    "Try loaded_frame='register'"
                )
        summary["loaded"] = scan_summary(cl) | {
            "file": loaded.path,
            "unit": loaded.unit,
            "frame": frame,
        }
        fields["loaded_distance"] = cl.skin_map
    if cu is not None and cl is not None:
        nrm = vertex_normals(skin.vertices, skin.faces)
        un = normal_displacement(skin.vertices, nrm, cu.skin_map, cl.points, skin.up)
        fe_n = np.einsum("ij,ij->i", skin.displacement, nrm)
        fields["measured_normal_displacement"] = un
        fields["fe_normal_displacement"] = fe_n
        fields["normal_displacement_difference"] = un - fe_n
        summary["normal_displacement"] = {
            "method": "loaded scan found along each skin normal, minus the unloaded offset",
            "zones": normal_comparison(skin, un, nrm),
        }
    if cu is not None and cl is not None and field:
        from biofoot.validate.nonrigid import nonrigid_field

        fld = nonrigid_field(cu.points, cl.points)
        measured = fld(skin.vertices)
        # seen by both scans: the unloaded one at the vertex, the loaded one where it moved
        covered = cu.covered & np.isfinite(_cover(skin.vertices + measured, cl.points))
        measured[~covered] = np.nan
        fields["measured_displacement"] = measured
        diff = measured - skin.displacement
        fields["displacement_difference"] = np.linalg.norm(diff, axis=1)
        summary["displacement"] = {
            "method": "non-rigid ICP (point-to-plane, regularised Gaussian RBF field), "
            "unloaded -> loaded scan",
            "beta_mm": fld.beta,
            "control_points": len(fld.centres),
            "residual_rms_mm": round(fld.rms, 4),
            "pairs": fld.pairs,
            "iterations": fld.iterations,
            "zones": displacement_comparison(skin, measured, covered),
        }
    return summary, fields


def _cover(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    from scipy.spatial import cKDTree

    from biofoot.validate.compare import COVER_MM

    d, _ = cKDTree(points).query(vertices, distance_upper_bound=COVER_MM)
    return np.where(np.isfinite(d), d, np.nan)


def validate(
    result_vtu: str | Path,
    model_json: str | Path,
    *,
    unloaded: str | Path | None = None,
    loaded: str | Path | None = None,
    out: str | Path | None = None,
    loaded_frame: str = "unloaded",
    field: bool = True,
) -> dict:
    """Validate an FE result against scan files; write the outputs into ``out`` if given.

    Parameters
    ----------
    result_vtu : path
        ``result.vtu`` of a solved foot case.
    model_json : path
        ``model.json`` of its mesh stage.
    unloaded, loaded : path, optional
        Scans (PLY/STL/OBJ; any unit among mm, cm, m, in, found from the extent).
    loaded_frame, field
        See :func:`validate_arrays`.
    """
    skin = read_skin(result_vtu, model_json)
    su = read_scan(unloaded, skin.vertices) if unloaded is not None else None
    sl = read_scan(loaded, skin.deformed) if loaded is not None else None
    summary, fields = validate_arrays(skin, su, sl, loaded_frame=loaded_frame, field=field)
    summary = {"result": str(result_vtu), "model": str(model_json), "zones": list(ZONES)} | summary
    if out is not None:
        write_outputs(Path(out), skin, summary, fields)
    return summary


MAPS = {
    "shape_residual": ("Unloaded scan - undeformed skin (mm)", "coolwarm", True, "undeformed"),
    "loaded_distance": ("Loaded scan - deformed skin (mm)", "coolwarm", True, "deformed"),
    "fe_displacement_magnitude": ("FE displacement |u| (mm)", "viridis", False, "undeformed"),
    "normal_displacement_difference": (
        "measured - FE normal displacement (mm)",
        "coolwarm",
        True,
        "undeformed",
    ),
    "displacement_difference": ("|measured - FE displacement| (mm)", "magma", False, "undeformed"),
}


def write_outputs(out: Path, skin: Skin, summary: dict, fields: dict) -> dict:
    """``validate.json``, ``validate.vtu``, the PNG maps and ``validate.html``."""
    import meshio

    from biofoot.io.atomic import atomic_path, write_json
    from biofoot.post.report import write_report

    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "validate.vtu") as tmp:
        meshio.write(
            tmp,
            meshio.Mesh(
                skin.vertices,
                [("triangle", skin.faces)],
                point_data={k: np.asarray(v, float) for k, v in fields.items()},
            ),
        )
    images = {}
    for key, (title, cmap, symmetric, state) in MAPS.items():
        if key not in fields:
            continue
        verts = skin.vertices if state == "undeformed" else skin.deformed
        images[title] = skin_map_png(
            out / f"{key}.png", verts, skin, fields[key], title, cmap, symmetric
        )
    summary = summary | {"files": ["validate.json", "validate.vtu", *images.values()]}
    write_json(out / "validate.json", summary)
    tables = {}
    for part in ("unloaded", "loaded"):
        if part in summary:
            for zone, st in summary[part]["distance"].items():
                tables.setdefault(f"{part} scan: signed distance to the skin, per zone", {})[
                    zone
                ] = ", ".join(f"{k} {v}" for k, v in st.items())
    if "normal_displacement" in summary:
        for zone, st in summary["normal_displacement"]["zones"].items():
            tables.setdefault("measured vs FE normal displacement, per zone", {})[zone] = ", ".join(
                f"{k} {v}" for k, v in st.items()
            )
    if "displacement" in summary:
        for zone, st in summary["displacement"]["zones"].items():
            head = "measured (non-rigid) vs FE displacement, per zone"
            tables.setdefault(head, {})[zone] = ", ".join(f"{k} {v}" for k, v in st.items())
    write_report(out / "validate.html", "FE against scans", tables, images, {}, [])
    return summary


def skin_map_figure(vertices, skin: Skin, values, title: str, cmap: str, symmetric: bool):
    """The figure of :func:`skin_map_png` (not saved): a per-vertex value on the skin, medial
    and lateral views side by side, each with an orientation triad, one colour bar.

    The colour range comes from the data (:func:`biofoot.viz.rules.colour_range`): symmetric
    about zero for signed values, from zero for magnitudes; a clipped side is marked.

    Parameters
    ----------
    vertices : (n, 3) float
        Skin vertices to draw (undeformed or deformed), mm.
    skin : Skin
        The skin (faces, ``medial`` and ``up`` directions).
    values : (n,) float
        The value at each vertex (NaN where there is none: drawn in the no-data grey).
    title : str
        ``quantity (unit)``: the figure title and the colour-bar label.
    cmap : str
        matplotlib colour map name.
    symmetric : bool
        Signed value (symmetric range) or magnitude (range from 0).
    """
    from biofoot.geometry.deviation import _polydata
    from biofoot.viz import render3d, rules

    values = np.asarray(values, float)
    quantity, _, unit = title.rpartition(" (")
    quantity, unit = (quantity, unit.rstrip(")")) if quantity else (title, "")
    rng = rules.colour_range(values, symmetric=symmetric, floor=None if symmetric else 0.0)
    surf = _polydata(vertices, skin.faces)
    surf.point_data["v"] = values
    centre = np.asarray(surf.center)
    ext = float(np.linalg.norm(np.ptp(np.asarray(surf.points), axis=0)))
    views = []
    for side, name in ((1.0, "medial"), (-1.0, "lateral")):
        cam = render3d.look_from(centre, ext, side * 0.8 * skin.medial + 0.6 * skin.up, skin.up)
        mesh = {
            "mesh": surf,
            "scalars": "v",
            "cmap": cmap,
            "clim": (rng.vmin, rng.vmax),
            "nan_color": rules.NO_DATA_COLOUR,
        }
        img, used = render3d.render([mesh], cam, window=(700, 560))
        views.append((img, used, name))
    head = title + ("; grey: no data" if np.isnan(values).any() else "")
    fig, _ = render3d.views_figure(
        views, head, values=values, rng=rng, cmap=cmap, quantity=quantity, unit=unit
    )
    return fig


def skin_map_png(
    path: Path, vertices, skin: Skin, values, title: str, cmap: str, symmetric: bool
) -> str:
    """Write :func:`skin_map_figure` to ``path`` (PNG, atomically, rule-checked); returns
    the file name."""
    from biofoot.viz import rules

    rules.save(skin_map_figure(vertices, skin, values, title, cmap, symmetric), path)
    return path.name

"""Pictures of a solved foot: displacement x and z, von Mises in bones, plantar pressure map.

3-D views are pyvista off-screen renders of the outer surface (corner nodes of the TET10
mesh) placed in matplotlib figures by :mod:`biofoot.viz.render3d` (colour bar checked against
the data, orientation triad); the pressure map is a matplotlib plot of the insole-top facets in
the foot frame. Colour ranges follow :func:`biofoot.viz.rules.colour_range`.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from biofoot.viz import render3d, rules

log = logging.getLogger(__name__)

#: Camera: looking at the medial side, slightly from above (foot-frame directions).
_VIEW_MEDIAL_UP = (1.0, 0.35)


def _grid(mesh, point_data: dict, cells: np.ndarray | None = None):
    import pyvista as pv

    tets = mesh.elements[:, :4] if cells is None else cells[:, :4]
    cell = np.hstack([np.full((len(tets), 1), 4), tets]).ravel()
    types = np.full(len(tets), pv.CellType.TETRA, np.uint8)
    g = pv.UnstructuredGrid(cell, types, mesh.nodes)
    for k, v in point_data.items():
        g.point_data[k] = v
    return g


def surface_figure(grid, scalars: str, frame, title: str, cmap: str, rng, quantity, unit):
    """The figure of one field on the outer surface of ``grid``, seen from the medial side
    slightly above; the colour bar covers the values on that surface."""
    surf = grid.extract_surface(algorithm="dataset_surface")
    centre = np.asarray(surf.center)
    ext = float(np.linalg.norm(np.ptp(np.asarray(surf.points), axis=0)))
    a, b = _VIEW_MEDIAL_UP
    cam = render3d.look_from(centre, ext, a * frame.medial + b * frame.up, frame.up)
    img, cam = render3d.render(
        [{"mesh": surf, "scalars": scalars, "cmap": cmap, "clim": (rng.vmin, rng.vmax)}], cam
    )
    fig, _ = render3d.views_figure(
        [(img, cam, "medial view")],
        title,
        values=np.asarray(surf.point_data[scalars]),
        rng=rng,
        cmap=cmap,
        quantity=quantity,
        unit=unit,
    )
    return fig


def displacement_pngs(mesh, u: np.ndarray, frame, out: Path) -> dict[str, str]:
    """``displacement_x.png``, ``displacement_z.png`` (patient x and z, mm) of the whole model;
    the colour range is symmetric about zero and taken from the data."""
    n = len(mesh.nodes)
    g = _grid(mesh, {"ux": u[:n, 0], "uz": u[:n, 2]})
    files = {}
    for comp in ("x", "z"):
        v = u[:n, "xyz".index(comp)]
        rng = rules.colour_range(v, symmetric=True)
        path = out / f"displacement_{comp}.png"
        word = {"x": "x (+ = patient left)", "z": "z (+ = up)"}[comp]
        fig = surface_figure(
            g,
            f"u{comp}",
            frame,
            f"displacement {word}: {v.min():.3g} to {v.max():.3g} mm",
            "coolwarm",
            rng,
            f"displacement {comp}",
            "mm",
        )
        rules.save(fig, path)
        files[f"displacement_{comp}"] = path.name
    return files


def von_mises_png(mesh, von_mises: np.ndarray, frame, out: Path, bone_ids) -> str:
    """``von_mises_bones.png``: nodal von Mises stress (MPa) on the bone regions."""
    cells = mesh.elements[np.isin(mesh.region, list(bone_ids))]
    g = _grid(mesh, {"vm": von_mises[: len(mesh.nodes)]}, cells)
    g = g.extract_cells(np.arange(g.n_cells))
    vals = von_mises[np.unique(cells[:, :4])]
    rng = rules.colour_range(vals, floor=0.0)
    path = out / "von_mises_bones.png"
    fig = surface_figure(
        g,
        "vm",
        frame,
        f"von Mises stress in the bones: max {vals.max():.3g} MPa",
        "viridis",
        rng,
        "von Mises stress",
        "MPa",
    )
    rules.save(fig, path)
    return path.name


def _plan_figure(span: np.ndarray):
    """A figure for a map of the support plane whose extent is ``span`` (2,) mm."""
    return rules.new_figure(10, float(np.clip(8.8 * span[1] / span[0] + 2.4, 3.6, 9.0)))


def _plan_axes(fig, ax, mappable, rng) -> None:
    """Labels, background and pressure colour bar of a map of the support plane."""
    ax.set_facecolor(rules.NO_DATA_COLOUR)
    ax.set(xlabel="forward from the heel support point (mm)", ylabel="medial (mm)")
    rules.colour_bar(fig, mappable, ax, rng, "pressure", "kPa", location="bottom", shrink=0.8)


def pressure_figure(pp, nodes: np.ndarray, frame, summary: dict):
    """The figure of :func:`pressure_png` (not saved)."""
    import matplotlib.tri as mtri

    corners = pp.facets[:, :3]
    used, inv = np.unique(corners, return_inverse=True)
    loc = frame.to_local(nodes[used])
    kpa = np.asarray(pp.pressure, float) * 1e3
    rng = rules.colour_range(kpa, floor=0.0)
    fig, ax = _plan_figure(np.ptp(loc[:, :2], axis=0) + 10.0)
    tri = mtri.Triangulation(loc[:, 0], loc[:, 1], inv.reshape(-1, 3))
    tp = ax.tripcolor(tri, facecolors=kpa, cmap="jet", vmin=rng.vmin, vmax=rng.vmax)
    ax.set_aspect("equal")
    _plan_axes(fig, ax, tp, rng)
    ax.set_title(
        f"plantar pressure: peak {summary['peak_pressure_kPa']:.0f} kPa, contact area "
        f"{summary['contact_area_mm2'] / 100:.1f} cm², force {summary['contact_force_N']:.1f} N"
    )
    return fig


def pressure_png(pp, nodes: np.ndarray, frame, out: Path, summary: dict) -> str:
    """``plantar_pressure.png``: facet pressure (kPa) on the insole top, heel at the left."""
    path = out / "plantar_pressure.png"
    rules.save(pressure_figure(pp, nodes, frame, summary), path)
    return path.name


def sensor_png(cells: np.ndarray, kpa: np.ndarray, pitch_mm: float, out: Path) -> str:
    """``plantar_pressure_sensor.png``: the contact forces read on a pressure plate of
    ``pitch_mm`` cells (:func:`biofoot.post.pressure.sensor_grid`), kPa, heel at the left.

    Parameters
    ----------
    cells : (c, 2) int
        Cell indices (forward, medial) of the loaded cells.
    kpa : (c,) float
        Cell pressure, kPa.
    pitch_mm : float
    out : Path
        Folder.
    """
    path = out / "plantar_pressure_sensor.png"
    cells = np.asarray(cells, np.int64).reshape(-1, 2)
    kpa = np.asarray(kpa, float)
    lo = cells.min(axis=0) - 2 if len(cells) else np.zeros(2, np.int64)
    hi = cells.max(axis=0) + 3 if len(cells) else np.ones(2, np.int64)
    img = np.full((int(hi[1] - lo[1]), int(hi[0] - lo[0])), np.nan)
    img[cells[:, 1] - lo[1], cells[:, 0] - lo[0]] = kpa
    rng = rules.colour_range(kpa if kpa.size else np.zeros(1), floor=0.0)
    fig, ax = _plan_figure((hi - lo) * pitch_mm)
    im = ax.imshow(
        np.ma.masked_invalid(img),
        origin="lower",
        extent=(lo[0] * pitch_mm, hi[0] * pitch_mm, lo[1] * pitch_mm, hi[1] * pitch_mm),
        cmap="jet",
        vmin=rng.vmin,
        vmax=rng.vmax,
        interpolation="nearest",
    )
    _plan_axes(fig, ax, im, rng)
    ax.set_title(
        f"pressure-plate readout ({pitch_mm:g} mm cells): peak {kpa.max(initial=0.0):.0f} kPa, "
        f"{int((kpa > 2.0).sum())} loaded cells"
    )
    rules.save(fig, path)
    return path.name

"""Pictures of a solved foot: displacement x and z, von Mises in bones, plantar pressure map.

3-D views are pyvista off-screen renders of the outer surface (corner nodes of the TET10
mesh); the pressure map is a matplotlib plot of the insole-top facets in the foot frame.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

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


def _render(grid, scalars: str, path: Path, frame, title: str, cmap: str, clim=None) -> Path:
    import pyvista as pv

    from biofoot.io.atomic import atomic_path

    surf = grid.extract_surface(algorithm="dataset_surface")
    p = pv.Plotter(off_screen=True, window_size=(1100, 700))
    p.add_mesh(
        surf,
        scalars=scalars,
        cmap=cmap,
        clim=clim,
        scalar_bar_args={"title": title, "vertical": True},
    )
    centre = np.asarray(surf.center)
    ext = float(np.linalg.norm(np.ptp(np.asarray(surf.points), axis=0)))
    a, b = _VIEW_MEDIAL_UP
    eye = centre + ext * 1.3 * (a * frame.medial + b * frame.up)
    p.camera_position = [tuple(eye), tuple(centre), tuple(frame.up)]
    p.add_text(title, font_size=10)
    with atomic_path(path) as tmp:
        p.screenshot(str(tmp))
    p.close()
    return path


def displacement_pngs(mesh, u: np.ndarray, frame, out: Path) -> dict[str, str]:
    """``displacement_x.png``, ``displacement_z.png`` (patient x and z, mm) of the whole model."""
    n = len(u)
    g = _grid(mesh, {"ux": u[:n, 0], "uz": u[:n, 2]})
    files = {}
    for comp in ("x", "z"):
        v = u[:, "xz".index(comp) * 2]
        lim = float(np.abs(v).max()) or 1.0
        path = out / f"displacement_{comp}.png"
        _render(g, f"u{comp}", path, frame, f"displacement {comp} (mm)", "coolwarm", (-lim, lim))
        files[f"displacement_{comp}"] = path.name
    return files


def von_mises_png(mesh, von_mises: np.ndarray, frame, out: Path, bone_ids) -> str:
    """``von_mises_bones.png``: nodal von Mises stress (MPa) on the bone regions."""
    cells = mesh.elements[np.isin(mesh.region, list(bone_ids))]
    g = _grid(mesh, {"vm": von_mises[: len(mesh.nodes)]}, cells)
    g = g.extract_cells(np.arange(g.n_cells))
    vmax = float(np.percentile(von_mises[np.unique(cells[:, :4])], 99)) or 1.0
    path = out / "von_mises_bones.png"
    _render(g, "vm", path, frame, "von Mises stress in bones (MPa)", "viridis", (0.0, vmax))
    return path.name


def pressure_png(pp, nodes: np.ndarray, frame, out: Path, summary: dict) -> str:
    """``plantar_pressure.png``: facet pressure (kPa) on the insole top, heel at the left."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from biofoot.io.atomic import atomic_path

    corners = pp.facets[:, :3]
    used, inv = np.unique(corners, return_inverse=True)
    loc = frame.to_local(nodes[used])
    kpa = pp.pressure * 1e3
    vmax = max(float(np.percentile(kpa, 99.5)), 1.0)
    fig, ax = plt.subplots(figsize=(10, 4.6))
    tp = ax.tripcolor(
        loc[:, 0], loc[:, 1], inv.reshape(-1, 3), facecolors=kpa, cmap="jet", vmin=0, vmax=vmax
    )
    ax.set_aspect("equal")
    ax.set(xlabel="forward from the heel support point (mm)", ylabel="medial (mm)")
    fig.colorbar(tp, ax=ax, label="pressure (kPa)")
    ax.set_title(
        f"plantar pressure: peak {summary['peak_pressure_kPa']:.0f} kPa, contact area "
        f"{summary['contact_area_mm2'] / 100:.1f} cm², force {summary['contact_force_N']:.1f} N"
    )
    fig.tight_layout()
    path = out / "plantar_pressure.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return path.name

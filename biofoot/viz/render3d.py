"""3-D views: pyvista off-screen renders placed in a matplotlib figure with the rules of
:mod:`biofoot.viz.rules` — a colour bar checked against the data, a title inside the canvas and
an orientation triad of the patient axes (x → L, y → P, z → S) projected through the camera
that made the render.

pyvista draws only the shaded surface (no text: VTK's scalar bar cuts long titles and knows no
"clipped"); everything written is matplotlib text.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.capture import library_output
from biofoot.viz import rules
from biofoot.viz.orient import LETTERS

#: Render size of one view (pixels, width x height).
WINDOW = (1000, 700)
#: Colours of the triad arrows for patient x, y, z.
TRIAD_COLOURS = ("tab:red", "tab:green", "tab:blue")


@dataclass(frozen=True)
class Camera:
    """Where a view was rendered from (patient mm): eye position, focal point, view-up."""

    position: np.ndarray
    focal: np.ndarray
    up: np.ndarray

    def screen_axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit vectors (3,) of screen right, screen up and the viewing direction."""
        d = self.focal - self.position
        d = d / np.linalg.norm(d)
        right = np.cross(d, self.up)
        right = right / np.linalg.norm(right)
        return right, np.cross(right, d), d


def look_from(centre, extent: float, direction, up) -> Camera:
    """A camera looking at ``centre`` from ``direction`` (towards the eye), ``extent`` mm away
    times 1.3, with view-up ``up``."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    c = np.asarray(centre, float)
    return Camera(c + 1.3 * extent * d, c, np.asarray(up, float))


def render(
    meshes: list[dict],
    camera: Camera | None = None,
    *,
    window: tuple[int, int] = WINDOW,
    view_vector=None,
    view_up=(0.0, 0.0, 1.0),
) -> tuple[np.ndarray, Camera]:
    """Render surfaces off-screen; returns the RGB image ``(h, w, 3) uint8`` and the camera.

    Parameters
    ----------
    meshes : list of dict
        Keyword arguments of ``pyvista.Plotter.add_mesh`` each (``mesh``, ``scalars``,
        ``cmap``, ``clim``, ``color``...); scalar bars are never drawn.
    camera : Camera, optional
        Default: pyvista's fit along ``view_vector`` (default isometric) with ``view_up``.
    """
    import pyvista as pv

    with library_output("vtk"):
        pl = pv.Plotter(off_screen=True, window_size=window)
        pl.set_background("white")
        for kw in meshes:
            pl.add_mesh(**{"show_scalar_bar": False, **kw})
        if camera is not None:
            pl.camera_position = [tuple(camera.position), tuple(camera.focal), tuple(camera.up)]
        elif view_vector is not None:
            pl.view_vector(np.asarray(view_vector, float), viewup=view_up)
            pl.reset_camera()
        else:
            pl.view_isometric()
        img = pl.screenshot(return_img=True)
        cam = pl.camera
        used = Camera(
            np.asarray(cam.position, float),
            np.asarray(cam.focal_point, float),
            np.asarray(cam.up, float),
        )
        pl.close()
    return crop(np.asarray(img)[..., :3]), used


def crop(img: np.ndarray, margin: int = 12) -> np.ndarray:
    """The image cut to its non-background content plus ``margin`` pixels (white background).
    The camera stays valid: cropping only moves the picture, it does not turn it."""
    content = np.argwhere((img < 250).any(axis=-1))
    if content.size == 0:
        return img
    (r0, c0), (r1, c1) = content.min(axis=0), content.max(axis=0) + 1
    r0, c0 = max(r0 - margin, 0), max(c0 - margin, 0)
    return img[r0 : r1 + margin, c0 : c1 + margin]


def triad(ax, camera: Camera, *, size: float = 0.2, loc=(0.0, 0.0)) -> None:
    """Draw the patient axes as seen by ``camera`` in an inset at the lower left of ``ax``:
    one arrow per axis with its anatomical letter (x → L, y → P, z → S); an axis pointing away
    from the viewer is drawn dashed."""
    right, up, d = camera.screen_axes()
    ins = ax.inset_axes([loc[0], loc[1], size, size])
    ins.set_xlim(-1.6, 1.6)
    ins.set_ylim(-1.6, 1.6)
    ins.set_aspect("equal")
    ins.set_xticks([])
    ins.set_yticks([])
    ins.patch.set_alpha(0.8)
    for sp in ins.spines.values():
        sp.set_color("0.7")
    for k in range(3):
        e = np.eye(3)[k]
        u, v = float(e @ right), float(e @ up)
        away = float(e @ d) > 0.2
        ins.annotate(
            "",
            xy=(u, v),
            xytext=(0, 0),
            arrowprops={
                "arrowstyle": "-|>",
                "color": TRIAD_COLOURS[k],
                "lw": 2,
                "linestyle": "--" if away else "-",
            },
        )
        n = max(np.hypot(u, v), 1e-6)
        ins.text(
            u + 0.3 * u / n,
            v + 0.3 * v / n,
            f"{LETTERS[k][0]} ({'xyz'[k]})",
            color=TRIAD_COLOURS[k],
            fontsize=10,
            fontweight="bold",
            ha="center",
            va="center",
        )


def views_figure(
    views: list[tuple[np.ndarray, Camera, str]],
    title: str,
    *,
    values: np.ndarray | None = None,
    rng: rules.ColourRange | None = None,
    cmap: str = "viridis",
    quantity: str = "",
    unit: str = "",
    width_in: float = 11.0,
):
    """A matplotlib figure of one or more rendered views side by side, each with a triad, a
    colour bar for ``values`` (when given) and the title; returns (fig, colour bar or None)."""
    n = len(views)
    aspect = max(v[0].shape[0] / v[0].shape[1] for v in views)
    height = min(max((width_in - 1.5) * aspect / n + (1.0 if n == 1 else 2.6), 3.0), 9.0)
    fig, axes = rules.new_figure(width_in, height, ncols=n)
    axes = np.atleast_1d(axes)
    for ax, (img, cam, sub) in zip(axes, views, strict=True):
        ax.imshow(img, interpolation="antialiased")
        ax.set_axis_off()
        if sub:
            ax.set_title(sub, fontsize=10)
        triad(ax, cam)
    cb = None
    if values is not None and rng is not None:
        sm = rules.scalar_mappable(values, rng, cmap)
        where = {"location": "bottom", "shrink": 0.6} if n > 1 else {"shrink": 0.85}
        cb = rules.colour_bar(fig, sm, list(axes), rng, quantity, unit, **where)
    fig.suptitle(title)
    return fig, cb

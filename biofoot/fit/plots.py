"""Pictures of fit results: the measured model, section overlays, profiles, history.

Each picture has a ``*_figure`` function returning the matplotlib figure (built with
:func:`biofoot.viz.rules.new_figure`, units in every axis label) and a ``*_png`` writer that
saves it through :func:`biofoot.viz.rules.save` (atomic, deterministic, rule-checked).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biofoot.viz import rules

_AXES = "xyz"


def measurement_figure(m):
    """Side and top views of the aligned model with its landmarks and girth lines.

    Parameters
    ----------
    m : biofoot.fit.measure.Measurement
        Needs ``vertices`` (n, 3) mm and ``faces`` (m, 3) in the standard frame, ``landmarks``
        (``mt1``, ``mt5``, ``instep`` among them, (3,) mm each), ``name``, ``kind`` and
        ``frame`` (``side``, ``mirrored``).
    """
    from biofoot.fit.landmarks import oblique_girth

    v = np.asarray(m.vertices, float)
    step = max(1, len(v) // 20000)
    ball = oblique_girth(v, m.faces, m.landmarks["mt1"], m.landmarks["mt5"])
    d = np.asarray(m.landmarks["mt1"], float) - m.landmarks["mt5"]
    d[2] = 0
    d /= np.linalg.norm(d)
    fig, axes = rules.new_figure(9, 7, nrows=2)
    for ax, (i, j, view) in zip(axes, ((0, 2, "side"), (0, 1, "top")), strict=True):
        ax.scatter(v[::step, i], v[::step, j], s=0.2, c="0.7", rasterized=True)
        for name, p in m.landmarks.items():
            ax.plot(p[i], p[j], "r+", ms=8)
            ax.annotate(name, (p[i], p[j]), fontsize=7, color="darkred", annotation_clip=True)
        for lp in ball.loops:
            p3 = m.landmarks["mt1"] + lp[:, :1] * d + lp[:, 1:] * np.array([0, 0, 1.0])
            ax.plot(p3[:, i], p3[:, j], "b-", lw=0.8)
        ax.axvline(m.landmarks["instep"][0], color="g", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(f"{view} view; blue: ball girth, green: instep girth", fontsize=8)
        ax.set(xlabel=f"{_AXES[i]} (mm)", ylabel=f"{_AXES[j]} (mm)")
    mirrored = ", mirrored" if m.frame.mirrored else ""
    fig.suptitle(f"{m.name} ({m.kind}, {m.frame.side}{mirrored})", fontsize=9)
    return fig


def measurement_png(m, path: str | Path) -> Path:
    """Write :func:`measurement_figure` to ``path`` (PNG)."""
    return rules.save(measurement_figure(m), path, dpi=110)


def overlay_figure(foot, last, stations=(0.2, 0.4, 0.55, 0.7, 0.85)):
    """Foot (grey) and last (red) outlines at a few transverse stations.

    Parameters
    ----------
    foot, last : biofoot.fit.measure.Measurement
        ``vertices`` (n, 3) mm, ``faces`` (m, 3), ``name``; ``foot.frame.length`` (mm).
    stations : sequence of float
        Shares of the foot length (0 = pternion) at which to cut.
    """
    from biofoot.fit.sections import sections

    fig, axes = rules.new_figure(3 * len(stations), 3.4, ncols=len(stations), squeeze=False)
    for ax, s in zip(axes[0], stations, strict=True):
        x = s * foot.frame.length
        for mm, col in ((foot, "0.4"), (last, "r")):
            sec = sections(
                mm.vertices, mm.faces, np.zeros(3), (1.0, 0, 0), np.array([x]), e1=(0, 1.0, 0)
            )[0]
            for lp in sec.loops:
                ring = np.vstack([lp, lp[:1]])
                ax.plot(ring[:, 0], ring[:, 1], color=col, lw=1)
        ax.set_aspect("equal")
        ax.set_title(f"x = {x:.0f} mm ({100 * s:.0f} %)", fontsize=8)
        ax.set(xlabel="y (mm)", ylabel="z (mm)")
    fig.suptitle(f"transverse sections: {foot.name} (grey), {last.name} (red)", fontsize=9)
    return fig


def overlay_png(foot, last, path: str | Path, stations=(0.2, 0.4, 0.55, 0.7, 0.85)) -> Path:
    """Write :func:`overlay_figure` to ``path`` (PNG)."""
    return rules.save(overlay_figure(foot, last, stations), path)


def profiles_figure(x, diffs: dict, title: str = ""):
    """Last - foot differences along the foot.

    Parameters
    ----------
    x : (k,) float
        Distance from the pternion (mm).
    diffs : dict
        name (``girth``, ``width``, ``height``) -> (k,) last - foot difference (mm).
    title : str
        Figure title.
    """
    fig, ax = rules.new_figure(8, 4)
    for name, d in diffs.items():
        ax.plot(x, d, label=name)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("x from the pternion (mm)")
    ax.set_ylabel("last - foot (mm)")
    ax.legend()
    if title:
        ax.set_title(title, fontsize=9)
    return fig


def profiles_png(x, diffs: dict, path: str | Path, title: str = "") -> Path:
    """Write :func:`profiles_figure` to ``path`` (PNG)."""
    return rules.save(profiles_figure(x, diffs, title), path)


def history_figure(dates: list, values: list, label: str):
    """A dimension of the same foot over visits.

    Parameters
    ----------
    dates : list of str
        Visit labels (dates), one per value.
    values : list of float
        The dimension at each visit (mm).
    label : str
        Name of the dimension.
    """
    fig, ax = rules.new_figure(6, 3.5)
    ax.plot(range(len(values)), values, "o-")
    ax.set_xticks(range(len(values)), [str(d) for d in dates], rotation=30, fontsize=7)
    ax.set_xlabel("visit (date)")
    ax.set_ylabel(f"{label} (mm)")
    return fig


def history_png(dates: list, values: list, path: str | Path, label: str) -> Path:
    """Write :func:`history_figure` to ``path`` (PNG)."""
    return rules.save(history_figure(dates, values, label), path)

"""Pictures of fit results (matplotlib, Agg): the measured model, section overlays, profiles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biofoot.io.atomic import atomic_path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def measurement_png(m, path: str | Path) -> Path:
    """Side and top views of the aligned model with its landmarks and girth lines."""
    from biofoot.fit.landmarks import oblique_girth

    plt = _plt()
    v = m.vertices
    step = max(1, len(v) // 20000)
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), constrained_layout=True)
    for ax, (i, j, title) in zip(axes, ((0, 2, "side (x, z)"), (0, 1, "top (x, y)")), strict=True):
        ax.scatter(v[::step, i], v[::step, j], s=0.2, c="0.7", rasterized=True)
        for name, p in m.landmarks.items():
            ax.plot(p[i], p[j], "r+", ms=8)
            ax.annotate(name, (p[i], p[j]), fontsize=7, color="darkred")
        ball = oblique_girth(v, m.faces, m.landmarks["mt1"], m.landmarks["mt5"])
        d = m.landmarks["mt1"] - m.landmarks["mt5"]
        d[2] = 0
        d /= np.linalg.norm(d)
        for lp in ball.loops:
            p3 = m.landmarks["mt1"] + lp[:, :1] * d + lp[:, 1:] * np.array([0, 0, 1.0])
            ax.plot(p3[:, i], p3[:, j], "b-", lw=0.8)
        x_in = m.landmarks["instep"][0]
        ax.axvline(x_in, color="g", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(
            f"{m.name} ({m.kind}, {m.frame.side}"
            f"{', mirrored' if m.frame.mirrored else ''}): {title}; "
            "blue: ball girth, green: instep girth",
            fontsize=8,
        )
        ax.set_xlabel("mm")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def overlay_png(foot, last, path: str | Path, stations=(0.2, 0.4, 0.55, 0.7, 0.85)) -> Path:
    """Foot (grey) and last (red) outlines at a few transverse stations (shares of foot length)."""
    from biofoot.fit.sections import sections

    plt = _plt()
    fig, axes = plt.subplots(
        1, len(stations), figsize=(3 * len(stations), 3.2), constrained_layout=True
    )
    for ax, s in zip(axes, stations, strict=True):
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
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(path)


def profiles_png(x, diffs: dict, path: str | Path, title: str = "") -> Path:
    """Last - foot differences (girth, width, height) along x (mm)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    for name, d in diffs.items():
        ax.plot(x, d, label=name)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("x from the pternion (mm)")
    ax.set_ylabel("last - foot (mm)")
    ax.legend()
    ax.set_title(title, fontsize=9)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(path)


def history_png(dates: list, values: list, path: str | Path, label: str) -> Path:
    """A dimension of the same foot over visits."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
    ax.plot(range(len(values)), values, "o-")
    ax.set_xticks(range(len(values)), dates, rotation=30, fontsize=7)
    ax.set_ylabel(f"{label} (mm)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(path)

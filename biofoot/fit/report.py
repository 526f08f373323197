"""``fit.json`` and pictures of a foot against one or several lasts (ranked by comfort index)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biofoot.fit.comfort import comfort


def fit_report(
    foot, lasts: list, out_dir: str | Path, params: dict | None = None, png: bool = True
) -> dict:
    """Score every last for the foot, rank them and write the outputs.

    Writes ``fit.json`` (per last: index, per-zone terms, differences; the ranking),
    ``overlay_<last>.png`` (outlines at a few stations) and ``profiles_<last>.png``
    (girth/width/height differences along x).
    """
    from biofoot import __version__
    from biofoot.io.atomic import write_json

    out = Path(out_dir)
    results = []
    for last in lasts:
        r = comfort(foot, last, params)
        prof = r.pop("profiles")
        r["name"] = last.name
        r["source"] = last.source
        r["profiles"] = {k: np.round(np.asarray(v, float), 3).tolist() for k, v in prof.items()}
        results.append(r)
        if png:
            from biofoot.fit.plots import overlay_png, profiles_png

            overlay_png(foot, last, out / f"overlay_{last.name}.png")
            profiles_png(
                prof["x_mm"],
                {k: prof[f"{k}_mm"] for k in ("girth", "width", "height")},
                out / f"profiles_{last.name}.png",
                title=f"{last.name} - {foot.name}: index {r['index']:.1f}",
            )
    order = sorted(range(len(results)), key=lambda i: -results[i]["index"])
    data = {
        "biofoot_version": __version__,
        "foot": {
            "name": foot.name,
            "source": foot.source,
            "side": foot.frame.side,
            "mirrored": foot.frame.mirrored,
            "dimensions_mm": {k: v for k, v in foot.dimensions.items() if isinstance(v, float)},
        },
        "ranking": [
            {"rank": k + 1, "name": results[i]["name"], "index": results[i]["index"]}
            for k, i in enumerate(order)
        ],
        "lasts": results,
    }
    write_json(out / "fit.json", data)
    return data

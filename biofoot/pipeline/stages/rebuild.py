"""Stage ``rebuild``: smooth each bone (loft rebuild, issue 4) or pass the raw STLs through.

Options (``[stages.rebuild]``)
------------------------------
method : "raw" | "loft"
    ``raw`` (default) copies the segmented STLs unchanged (fast; the mesher resamples them
    anyway); ``loft`` runs :func:`biofoot.geometry.rebuild.rebuild_bone` per bone and keeps the
    fold-free rebuilt surface for the mesher, falling back to the raw STL of a bone whose
    rebuild fails (listed in the summary); a label of several separate bodies (a phalanx
    group: several bones of one toe; detached bodies over 1 % of the volume) keeps its raw STL
    too (``raw_several_bodies``); smaller fragments are dropped by the rebuild (noted).
spacing : float
    Section spacing of the loft (mm, default 1).

Outputs: ``<bone>.stl``, ``skin.stl``, ``bones.json`` (same layout as stage ``segment``); with
``loft`` also ``loft/<bone>.step``, ``loft/<bone>_rebuilt.stl``, ``loft/<bone>_deviation.png``
and ``loft/deviation.json`` (the two-way deviation report per bone; the key figures also go
into the stage summary).
"""

from __future__ import annotations

import json
import logging
import shutil
from typing import Any

from biofoot.config import Table
from biofoot.errors import BiofootError, InputError
from biofoot.geometry.checks import FRAGMENT_SHARE, bodies
from biofoot.guards import Param
from biofoot.io.atomic import write_json
from biofoot.pipeline.runner import StageContext

log = logging.getLogger(__name__)

#: Numeric options: unit, physical range, plausible range.
PARAMS = {"spacing": Param("mm", 0.2, 10.0, plausible=(0.3, 3.0))}
OTHER = ("method",)


def rebuild_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    method = opt.string("method", "raw", choices=("raw", "loft"))
    spacing = opt.param("spacing", PARAMS["spacing"], 1.0)
    src = ctx.upstream.get("segment")
    if src is None:
        raise InputError(f"{opt.where}: stage 'rebuild' needs stage 'segment' before it")
    entries = json.loads((src / "bones.json").read_text())
    shutil.copyfile(src / "skin.stl", ctx.work / "skin.stl")
    failed: list[str] = []
    several: list[str] = []
    reports: dict[str, dict] = {}
    entries = [e for e in entries if e.get("status") != "absent"]  # outside the CT's view
    for e in entries:
        stl = src / e["stl"]
        if method == "raw":
            shutil.copyfile(stl, ctx.work / e["stl"])
            continue
        import trimesh

        from biofoot.geometry.rebuild import rebuild_bone, write_rebuild

        mesh = trimesh.load_mesh(stl)
        parts, share = bodies(mesh)
        if share > FRAGMENT_SHARE:  # a phalanx group: several bones
            log.info("%s: %d separate bodies, raw STL kept", e["name"], len(parts))
            several.append(e["name"])
            shutil.copyfile(stl, ctx.work / e["stl"])
            continue
        try:
            rb = rebuild_bone(mesh, spacing, name=e["name"])
            rep = write_rebuild(rb, ctx.work / "loft")
            rb.mesh.export(ctx.work / e["stl"])
            reports[e["name"]] = rep
        except BiofootError as exc:
            log.warning("rebuild of %s failed (%s): raw STL kept", e["name"], exc)
            failed.append(e["name"])
            shutil.copyfile(stl, ctx.work / e["stl"])
    write_json(ctx.work / "bones.json", entries)
    out: dict[str, Any] = {"method": method, "bones": [e["name"] for e in entries]}
    if reports:
        write_json(ctx.work / "loft" / "deviation.json", {"spacing_mm": spacing, "bones": reports})
        out["deviation"] = {
            name: {
                k: r.get(k) for k in ("within_0.3mm", "max_abs_mm", "rms_mm", "volume_error_pct")
            }
            for name, r in reports.items()
        }
    if failed:
        out["raw_fallback"] = failed
    if several:
        out["raw_several_bodies"] = several
    return out

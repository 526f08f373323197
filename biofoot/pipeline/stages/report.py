"""Stage ``report``: pictures and ``report.html`` of the solved case.

No options. Reads ``result.vtu``, ``summary.json``, ``pressure.npz`` and ``fe_case.toml`` of
stage ``solve`` and ``model.json`` of stage ``mesh``; writes ``displacement_x.png``,
``displacement_z.png``, ``von_mises_bones.png``, ``plantar_pressure.png``, ``summary.json``
(every number of the case) and ``report.html``.
"""

from __future__ import annotations

import json
from types import SimpleNamespace
from typing import Any

import numpy as np

from biofoot.config import Table
from biofoot.errors import InputError
from biofoot.io.atomic import write_json
from biofoot.pipeline.runner import StageContext

PARAMS: dict = {}
OTHER: tuple = ()

#: Stages whose summaries carry fallback notes.
_NOTE_STAGES = ("segment", "rebuild")


def report_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    from biofoot.io.meshfile import read_meshio
    from biofoot.model.frame import frame_from_dict
    from biofoot.post.figures import displacement_pngs, pressure_png, von_mises_png
    from biofoot.post.report import write_report

    solve, mesh_dir = ctx.upstream.get("solve"), ctx.upstream.get("mesh")
    if solve is None or mesh_dir is None:
        raise InputError(f"{opt.where}: stage 'report' needs stages 'mesh' and 'solve' first")
    info = json.loads((mesh_dir / "model.json").read_text())
    frame = frame_from_dict(info["frame"])
    summary = json.loads((solve / "summary.json").read_text())
    res = read_meshio(solve / "result.vtu")
    cells = next(c.data for c in res.cells if c.type.startswith("tetra"))
    region = np.concatenate([d for d in res.cell_data["region"]]).astype(int)
    mesh = SimpleNamespace(nodes=np.asarray(res.points), elements=cells, region=region)
    u = np.asarray(res.point_data["displacement"])
    names = {int(k): v for k, v in info["regions"].items()}
    bone_ids = [
        k
        for k, v in names.items()
        if v not in ("soft_tissue", "insole", "cartilage") and not v.startswith("capsule")
    ]
    images = {}
    files = displacement_pngs(mesh, u, frame, ctx.work)
    images["Displacement x (mm), patient x = medial for a right foot"] = files["displacement_x"]
    images["Displacement z (mm), patient z = up"] = files["displacement_z"]
    images["von Mises stress in the bones (MPa)"] = von_mises_png(
        mesh, np.asarray(res.point_data["von_mises"]), frame, ctx.work, bone_ids
    )
    pz = np.load(solve / "pressure.npz")
    pp = SimpleNamespace(facets=pz["facets"], pressure=pz["pressure"])
    images["Plantar pressure on the insole top (kPa)"] = pressure_png(
        pp, mesh.nodes, frame, ctx.work, summary["pressure"]
    )
    notes = []
    for st in _NOTE_STAGES:
        r = ctx.results.get(st, {})
        if r.get("method") in ("truth", "raw", "stl"):
            notes.append(
                f"stage {st}: method {r['method']!r}" + (f" — {r['note']}" if r.get("note") else "")
            )
        if r.get("raw_fallback"):
            notes.append(f"stage {st}: raw STL kept for {', '.join(r['raw_fallback'])}")
    mesh_sum = ctx.results.get("mesh", {})
    tables = {
        "Plantar pressure and force balance": summary["pressure"],
        "Foot measures (mm)": {k: v for k, v in summary["measures"].items()},
        "Spring forces (N, tension > 0)": summary["springs_N"],
        "Load case": summary["load"],
        "Mesh": {k: v for k, v in mesh_sum.items() if not isinstance(v, dict)}
        | {"per_region": json.dumps(mesh_sum.get("per_region", {}))},
        "Solver": {
            k: (json.dumps(v) if isinstance(v, dict) else v) for k, v in summary["solver"].items()
        },
    }
    inputs = {
        "case file": (ctx.out_root / "case.toml").read_text()
        if (ctx.out_root / "case.toml").is_file()
        else ""
    }
    inputs["generated FE case (fe_case.toml)"] = (solve / "fe_case.toml").read_text()
    write_report(
        ctx.work / "report.html",
        f"biofoot foot model — {ctx.out_root.name}",
        tables,
        images,
        inputs,
        notes,
    )
    full = {"case": ctx.out_root.name, **summary, "mesh": mesh_sum, "notes": notes}
    write_json(ctx.work / "summary.json", full)
    return {
        "report": str((ctx.out_root / ctx.name / "report.html").resolve()),
        "peak_pressure_kPa": summary["pressure"]["peak_pressure_kPa"],
        "navicular_drop_mm": summary["measures"]["navicular_drop_mm"],
    }

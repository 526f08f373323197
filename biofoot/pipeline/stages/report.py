"""Stage ``report``: pictures and ``report.html`` of the solved case.

No options. Reads ``result.vtu``, ``summary.json``, ``pressure.npz`` and ``fe_case.toml`` of
stage ``solve`` and ``model.json`` of stage ``mesh``; writes ``displacement_x.png``,
``displacement_z.png``, ``von_mises_bones.png``, ``plantar_pressure.png``, ``summary.json``
(every number of the case) and ``report.html``.
"""

from __future__ import annotations

import json
import shutil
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
#: Pictures of earlier stages copied next to the report: (stage, file, caption).
_UPSTREAM_PICTURES = (
    ("segment", "overlay_sagittal.png", "Segmentation: sagittal slices, labels outlined and named"),
    ("mesh", "quality.png", "Mesh quality: smallest dihedral angle, scaled Jacobian, elements"),
)
#: What each solver name means (the requested name can resolve to another).
SOLVER_TEXT = {
    "amg": "algebraic multigrid (p-multigrid for TET10 meshes, smoothed aggregation otherwise)",
    "auto": "sparse direct up to 8000 DOFs, else amg",
    "pmg": "p-multigrid preconditioned conjugate gradients (TET10 smoothed by Gauss-Seidel, "
    "linear level by smoothed aggregation)",
    "sa": "smoothed-aggregation AMG preconditioned conjugate gradients",
    "direct": "sparse direct LU (SuperLU)",
    "cg": "Jacobi-preconditioned conjugate gradients",
}


def pp_from(solve):
    """The pressure map of stage ``solve`` (``pressure.npz``), pressure in MPa."""
    pz = np.load(solve / "pressure.npz")
    kpa = pz["pressure_kPa"] if "pressure_kPa" in pz else pz["pressure"] * 1e3
    return SimpleNamespace(facets=pz["facets"], pressure=kpa / 1e3)


def _materials_table(solve, fe_case_text: str, mesh_sum: dict):
    import tomllib

    from biofoot.post.report import Table

    regions = tomllib.loads(fe_case_text).get("regions", {})
    mats = {}
    if (solve / "materials.toml").is_file():
        mats = tomllib.loads((solve / "materials.toml").read_text()).get("materials", {})
    counts = mesh_sum.get("per_region", {})
    rows = []
    for region, mat in regions.items():
        m = mats.get(mat, {})
        rows.append(
            (
                region.replace("_", " "),
                mat,
                m.get("E", "?"),
                m.get("nu", "?"),
                counts.get(region, ""),
            )
        )
    return Table(("region", "material", "E (MPa)", "ν", "elements"), rows)


def _solver_table(summary: dict):
    from biofoot.post.report import Table

    s = summary["solver"]
    asked = summary["load"].get("solver", s["name"])
    ran = s["name"]
    rows = [
        ("solver requested", asked, "", SOLVER_TEXT.get(asked, "")),
        ("solver that ran", ran, "", SOLVER_TEXT.get(ran, "")),
        ("iterations", s.get("iterations"), "", ""),
        ("final relative residual", s.get("residual"), "", "||b - A x|| / ||b||"),
        ("degrees of freedom", s.get("dofs"), "", ""),
        ("elements", s.get("elements"), "", "TET10"),
        ("peak memory", s.get("peak_rss_mb"), "MB", ""),
    ]
    for k, v in s.get("times_s", {}).items():
        rows.append((f"time: {k}", v, "s", ""))
    rows.append(("time: total solve stage", s.get("total_s"), "s", ""))
    return Table(("quantity", "value", "unit", "note"), rows)


def report_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    from biofoot.io.meshfile import read_meshio
    from biofoot.model.frame import frame_from_dict
    from biofoot.post.figures import (
        displacement_pngs,
        pressure_png,
        sensor_png,
        von_mises_png,
    )
    from biofoot.post.report import Table, quantities, write_report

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
    images["Plantar pressure on the insole top (kPa), heel at the left"] = pressure_png(
        pp_from(solve), mesh.nodes, frame, ctx.work, summary["pressure"]
    )
    pz = np.load(solve / "pressure.npz")
    if "sensor_kPa" in pz:
        pitch = float(pz["sensor_pitch_mm"])
        images[f"The same read on a pressure plate of {pitch:g} mm cells (kPa)"] = sensor_png(
            pz["sensor_cells"], pz["sensor_kPa"], pitch, ctx.work
        )
    images["von Mises stress in the bones (MPa), medial view"] = von_mises_png(
        mesh, np.asarray(res.point_data["von_mises"]), frame, ctx.work, bone_ids
    )
    files = displacement_pngs(mesh, u, frame, ctx.work)
    images["Displacement x (mm); patient x = left, i.e. medial for a right foot"] = files[
        "displacement_x"
    ]
    images["Displacement z (mm); patient z = up"] = files["displacement_z"]
    for stage, name, cap in _UPSTREAM_PICTURES:
        src = ctx.upstream.get(stage)
        if src is not None and (src / name).is_file():
            shutil.copyfile(src / name, ctx.work / f"{stage}_{name}")
            images[cap] = f"{stage}_{name}"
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
    fe_case_text = (solve / "fe_case.toml").read_text()
    tables = {
        "Plantar pressure and force balance": summary["pressure"],
        "Foot measures": summary["measures"],
        "Spring forces": Table(
            ("spring", "force (N)", "state"),
            [(k, v, "tension" if v > 0 else "slack") for k, v in summary["springs_N"].items()],
        ),
        "Load case": {k: v for k, v in summary["load"].items() if k != "solver"},
        "Materials by region": _materials_table(solve, fe_case_text, mesh_sum),
        "Solver": _solver_table(summary),
        "Mesh": quantities(mesh_sum, skip=("per_region", "timings_s", "source")),
    }
    inputs = {
        "case file": (ctx.out_root / "case.toml").read_text()
        if (ctx.out_root / "case.toml").is_file()
        else ""
    }
    inputs["generated FE case (fe_case.toml)"] = fe_case_text
    if (solve / "materials.toml").is_file():
        inputs["material set (materials.toml)"] = (solve / "materials.toml").read_text()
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
        "report": f"{ctx.name}/report.html",  # relative to the output root
        "peak_pressure_kPa": summary["pressure"]["peak_pressure_kPa"],
        "navicular_drop_mm": summary["measures"]["navicular_drop_mm"],
    }

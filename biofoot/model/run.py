"""Solve one foot load case and derive its results (pressure, measures) — the ``solve`` stage.

:func:`solve_foot` writes the FE case for :mod:`biofoot.fem`, solves it and post-processes;
it works on files (``mesh.msh`` + ``model.json`` of the mesh stage) so that a case can be
re-solved without re-meshing.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.model.case import LoadCase, fe_case, to_toml
from biofoot.model.frame import FootFrame, frame_from_dict

log = logging.getLogger(__name__)

#: Default material set, relative to the package root (models/foot.toml).
DEFAULT_MATERIALS = Path(__file__).resolve().parents[2] / "models" / "foot.toml"


@dataclass(frozen=True)
class FootResult:
    """A solved foot case: the FE result, its pressure map and the derived numbers."""

    result: object
    frame: FootFrame
    pressure: object
    summary: dict


def solve_foot(
    model_dir: Path,
    out: Path,
    load: LoadCase,
    *,
    name: str = "foot",
    materials: Path | None = None,
    mesh=None,
    final_dir: Path | None = None,
) -> FootResult:
    """Solve a meshed foot (``model_dir`` of the mesh stage) under ``load``; write into ``out``.

    Parameters
    ----------
    model_dir : Path
        Holds ``mesh.msh``, ``mesh.regions.json`` and ``model.json``.
    out : Path
        Existing folder for ``fe_case.toml``, ``materials.toml`` (a copy of the material set,
        so the case is self-contained), ``result.vtu``, ``fe_summary.json``, ``pressure.npz``
        (``pressure_kPa``, ``area_mm2``, ``centroids_mm``, ``facets``, ``units``).
    load : LoadCase
    materials : Path, optional
        Material set (default ``models/foot.toml``).
    mesh : biofoot.model.mesh.FootMesh, optional
        The mesh already in memory (skips reading it back).
    final_dir : Path, optional
        Where ``out`` is moved once the stage succeeds (default ``out`` itself): the mesh path
        in ``fe_case.toml`` is written relative to it, so the case reads from there.
    """
    from biofoot import fem

    t0 = time.perf_counter()
    model, frame = _foot_model(model_dir, out, load, name, materials, mesh, final_dir)
    result = fem.solve(model)
    return _finish(result, model, frame, load, out, t0)


def _foot_model(model_dir: Path, out: Path, load: LoadCase, name, materials, mesh, final_dir=None):
    """Write ``fe_case.toml`` into ``out`` and build the engine model: (Model, FootFrame).

    The case is read back from ``out`` with paths relative to ``out``; the file left there has
    its mesh path relative to ``final_dir`` (the folder ``out`` becomes), so that
    ``biofoot solve/export .../fe_case.toml`` works on the stage's output.
    """
    import os

    from biofoot import fem
    from biofoot.io.atomic import write_text
    from biofoot.model.build import springs_from_json
    from biofoot.model.mesh import read_mesh

    info = json.loads((model_dir / "model.json").read_text())
    frame = frame_from_dict(info["frame"])
    springs = springs_from_json(info["springs"])
    fmesh = mesh if mesh is not None else read_mesh(model_dir / "mesh.msh")
    marks = {k: np.asarray(v) for k, v in info["landmarks"].items()}
    # the material set travels with the case (a moved output folder still solves)
    mat_copy = write_text(out / "materials.toml", Path(materials or DEFAULT_MATERIALS).read_text())
    doc = fe_case(
        name,
        model_dir / "mesh.msh",
        fmesh,
        frame,
        marks,
        springs,
        load,
        mat_copy,
        out,
        info.get("support", "bonded"),
        np.asarray(info.get("support_point", frame.origin)),
    )
    case_path = write_text(out / "fe_case.toml", to_toml(doc))
    case = fem.read_case(case_path)
    if final_dir is not None and Path(final_dir).resolve() != Path(out).resolve():
        doc["mesh"]["file"] = os.path.relpath(model_dir / "mesh.msh", final_dir)
        write_text(case_path, to_toml(doc))
    tmesh = fem.TetMesh.from_arrays(
        fmesh.nodes,
        fmesh.elements,
        fmesh.region,
        {v: k for k, v in fmesh.region_names.items()},
    )
    return fem.build_model(case, tmesh), frame


def _finish(result, model, frame: FootFrame, load: LoadCase, out: Path, t0: float) -> FootResult:
    """Write the result files of one solved foot case into ``out``."""
    from biofoot import fem
    from biofoot.io.atomic import write_json
    from biofoot.post.measures import foot_measures
    from biofoot.post.pressure import (
        contact_pressure,
        plantar_pressure,
        pressure_summary,
        sensor_grid,
    )
    from biofoot.post.results import (
        bone_stress,
        centre_of_pressure,
        pressure_zones,
        strain_report,
    )

    fe_sum = fem.write_result(result, out)
    if (out / "summary.json").is_file():  # the engine's summary: keep it beside ours
        (out / "summary.json").replace(out / "fe_summary.json")
    pp = (
        contact_pressure(result, "plantar")
        if result.contact
        else plantar_pressure(result, frame.up)
    )
    applied = model.f.reshape(-1, 3).sum(axis=0)
    p_sum = pressure_summary(pp, frame, float(-(applied @ frame.up)))
    sensor = sensor_grid(pp, frame)
    p_sum["sensor_peak_kPa"] = round(float(sensor["pressure_kPa"].max(initial=0.0)), 2)
    p_sum["sensor_pitch_mm"] = sensor["pitch_mm"]
    measures = foot_measures(model.mesh, result.displacement, frame)
    bones = [n for n, m in model.region_material.items() if m == "bone"]
    readout = {
        "zones": pressure_zones(pp, model.mesh, frame, sensor_kPa=sensor["facet_kPa"]),
        "centre_of_pressure": centre_of_pressure(pp, frame),
        "bone_von_mises": bone_stress(result, bones),
        "strain": strain_report(result),
    }
    np.savez_compressed(
        out / "pressure.npz",
        facets=pp.facets,
        pressure_kPa=np.asarray(pp.pressure) * 1e3,
        area_mm2=pp.area,
        centroids_mm=pp.centroids,
        sensor_cells=sensor["cells"],
        sensor_kPa=sensor["pressure_kPa"],
        sensor_pitch_mm=sensor["pitch_mm"],
        units=np.array(
            "pressure_kPa: kPa per facet; area_mm2: mm^2; centroids_mm: patient mm; "
            "facets: node ids (TET10 face, 6 nodes); sensor_cells: (forward, medial) indices "
            "of sensor_pitch_mm cells of the foot frame's plane; sensor_kPa: kPa per cell"
        ),
    )
    summary = {
        "units": {"length": "mm", "force": "N", "stress": "MPa", "pressure": "kPa", "time": "s"},
        "load": load.__dict__
        | {"talar_force_N": load.talar_force_N, "achilles_force_N": load.achilles_force_N},
        "pressure": p_sum,
        "measures": measures,
        "springs_N": {k: round(v, 3) for k, v in result.spring_forces.items()},
        "contact": result.contact,
        **readout,
        "solver": {
            "dofs": fe_sum["dofs"],
            "elements": fe_sum["elements"],
            "name": fe_sum["solver"]["name"],
            "iterations": fe_sum["solver"]["iterations"],
            "residual": fe_sum["solver"]["residual"],
            "times_s": fe_sum["times_s"],
            "peak_rss_mb": fe_sum["peak_rss_mb"],
            "total_s": round(time.perf_counter() - t0, 2),
        },
    }
    write_json(out / "summary.json", summary)
    return FootResult(result, frame, pp, summary)


def solve_foot_many(
    model_dir: Path,
    outs: list[Path],
    loads: list[LoadCase],
    *,
    names: list[str] | None = None,
    materials: Path | None = None,
    mesh=None,
) -> list[FootResult]:
    """Solve load-only variations of one meshed foot with one factorisation.

    The loads must share everything that enters the stiffness (insole, springs, supports,
    spring patches): :func:`biofoot.fem.multi.solve_many` solves them as one multi-column
    right-hand side. Each ``outs[i]`` gets the files :func:`solve_foot` writes.
    """
    from biofoot.fem.multi import solve_many
    from biofoot.model.mesh import read_mesh

    t0 = time.perf_counter()
    names = names or [f"foot_{i}" for i in range(len(loads))]
    fmesh = mesh if mesh is not None else read_mesh(model_dir / "mesh.msh")
    built = [
        _foot_model(model_dir, o, ld, nm, materials, fmesh)
        for o, ld, nm in zip(outs, loads, names, strict=True)
    ]
    results = solve_many([m for m, _ in built])
    return [
        _finish(r, m, fr, ld, o, t0)
        for r, (m, fr), ld, o in zip(results, built, loads, outs, strict=True)
    ]

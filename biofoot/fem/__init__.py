"""Linear-elastic TET10 finite elements: any tet mesh, regions, springs, BCs, loads.

Schema and API: docs/fe_case.md. Units: mm, N, MPa.

>>> from biofoot import fem
>>> summary = fem.run_case("cases/fe_block.toml", "out/fe_block")  # doctest: +SKIP
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

from biofoot.fem.assembly import assemble_stiffness
from biofoot.fem.case import Case, build_model, read_case
from biofoot.fem.io import summary, write_mesh, write_result, write_vtu
from biofoot.fem.materials import Material, load_material_set
from biofoot.fem.mesh import TetMesh, box_mesh, load_mesh, promote_tet4
from biofoot.fem.model import Model
from biofoot.fem.sets import Selection, face_table, select
from biofoot.fem.solve import Result, solve
from biofoot.fem.solvers import SOLVERS

log = logging.getLogger(__name__)

__all__ = [
    "SOLVERS",
    "Case",
    "Material",
    "Model",
    "Result",
    "Selection",
    "TetMesh",
    "assemble_stiffness",
    "box_mesh",
    "build_model",
    "face_table",
    "load_material_set",
    "load_mesh",
    "promote_tet4",
    "read_case",
    "run_case",
    "select",
    "solve",
    "summary",
    "write_mesh",
    "write_result",
    "write_vtu",
]


def run_case(
    case_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    solver: str | None = None,
    *,
    force: bool = False,
) -> dict[str, Any]:
    """Read, build, solve and write one case; returns the summary dict.

    ``out_dir`` defaults to ``out/<case name>/solve``. It must be new, empty or an earlier
    output of ``biofoot solve`` unless ``force`` (see :mod:`biofoot.io.outdir`); the files
    move in only on success and other files in it are never touched.
    """
    from biofoot.io.outdir import check_out_dir, owned_dir

    t0 = time.perf_counter()
    case = read_case(case_path)
    out = Path(out_dir) if out_dir is not None else Path("out") / case.name / "solve"
    check_out_dir(out, "solve", force=force)
    t = time.perf_counter()
    model = build_model(case)
    t_model = time.perf_counter() - t
    result = solve(model, solver=solver)
    result.times["model"] = t_model
    with owned_dir(out, "solve", force=force) as tmp:
        shutil.copyfile(case.path, tmp / "case.toml")
        result.times["total"] = time.perf_counter() - t0
        s = write_result(result, tmp)
    log.info(
        "solve %s: %d DOFs, %s in %.1f s -> %s",
        case.name,
        model.n_dofs,
        result.info.solver,
        result.times["total"],
        out,
    )
    return s

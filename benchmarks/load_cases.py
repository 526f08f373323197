"""Ten load-only cases of one foot model against one: one factorisation, a multi-column RHS.

Usage: python benchmarks/load_cases.py MESH_DIR [--cases 10]

MESH_DIR is the ``mesh`` stage folder of a case (``out/<case>/mesh``, e.g. from
``biofoot run cases/demo.toml``). Prints the wall time of one load case solved the ordinary
way (``solve_foot``, the case's default solver), of one case through the shared-factorisation
path, and of ``--cases`` load-only variations (ground reaction 200-650 N, Achilles fraction
0.3-0.7) solved together; the issue's target is <= 1.5 x the ordinary single case.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from biofoot.model.case import LoadCase
from biofoot.model.mesh import read_mesh
from biofoot.model.run import solve_foot, solve_foot_many


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mesh_dir", type=Path)
    ap.add_argument("--cases", type=int, default=10)
    a = ap.parse_args()
    mesh = read_mesh(a.mesh_dir / "mesh.msh")
    tmp = Path(tempfile.mkdtemp(prefix="load_cases_"))
    loads = [
        LoadCase(ground_reaction_N=float(g), achilles_fraction=float(f))
        for g, f in zip(np.linspace(200, 650, a.cases), np.linspace(0.3, 0.7, a.cases), strict=True)
    ]
    t = time.perf_counter()
    one = solve_foot(a.mesh_dir, _d(tmp / "one"), loads[0], mesh=mesh)
    t_one = time.perf_counter() - t
    t = time.perf_counter()
    solve_foot_many(a.mesh_dir, [_d(tmp / "single")], loads[:1], mesh=mesh)
    t_single = time.perf_counter() - t
    t = time.perf_counter()
    many = solve_foot_many(
        a.mesh_dir, [_d(tmp / f"c{i}") for i in range(a.cases)], loads, mesh=mesh
    )
    t_many = time.perf_counter() - t
    u0, u1 = one.result.displacement, many[0].result.displacement
    diff = float(np.abs(u0 - u1).max() / np.abs(u0).max())
    dofs = one.summary["solver"]["dofs"]
    print(f"model: {dofs} DOFs, {one.summary['solver']['elements']} TET10")
    print(f"one case, solve_foot ({one.summary['solver']['name']}): {t_one:.1f} s")
    print(f"one case, shared-factorisation path: {t_single:.1f} s")
    print(f"{a.cases} load cases together: {t_many:.1f} s = {t_many / t_one:.2f} x one case")
    print(f"max |u| difference, case 0, ordinary vs shared path: {diff:.1e} (relative)")
    print(
        f"peak pressure of the {a.cases} cases (kPa):",
        [round(m.summary["pressure"]["peak_pressure_kPa"], 1) for m in many],
    )


def _d(p: Path) -> Path:
    p.mkdir(parents=True)
    return p


if __name__ == "__main__":
    main()

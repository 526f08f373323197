"""A sweep of ten load-only runs against a sweep of one: the load-only group path of
``biofoot sweep`` (one task, one factorisation, a multi-column right-hand side, an ordinary
case folder per run).

Usage: python benchmarks/sweep_load_cases.py CASE_DIR [--runs 10]

CASE_DIR is a solved case folder of ``tests/data/small_foot.toml`` (or any case with stages
ct, read, segment, mesh, solve), e.g. from ``biofoot run tests/data/small_foot.toml --out
out/small_foot``; its ct/read/segment/mesh stages are copied as the sweeps' base, so only the
solves are timed. Prints the wall time of a one-run sweep (the ordinary solve stage, the
case's default solver) and of a ``--runs`` sweep over the ground reaction (200-650 N, one
LocalCluster worker), the ratio (issue 17: <= 1.5), the solver each run reports, and each
run's contact force against its applied load.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from biofoot.sweep import read_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]


def _sweep(tmp: Path, case_dir: Path, name: str, values: list[float]) -> tuple[float, Path]:
    d = tmp / name
    d.mkdir()
    (d / "s.toml").write_text(
        f'[sweep]\nname = "{name}"\ncase = "{ROOT / "tests" / "data" / "small_foot.toml"}"\n'
        '[[parameter]]\nname = "ground_reaction_N"\ntarget = "stages.solve.ground_reaction_N"\n'
        f"values = {json.dumps(values)}\n"
        '[outputs]\ncontact_force_N = "solve.pressure.contact_force_N"\n'
    )
    out = d / "out"
    for st in ("ct", "read", "segment", "mesh"):
        shutil.copytree(case_dir / st, out / "base" / st)
    shutil.copy2(case_dir / ".biofoot-output.json", out / "base")  # a run output: reusable
    t = time.perf_counter()
    s = run_sweep(read_sweep(d / "s.toml"), out, workers=1)
    wall = time.perf_counter() - t
    assert s["ok"] == len(values), s["failed"]
    return wall, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("case_dir", type=Path)
    ap.add_argument("--runs", type=int, default=10)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="sweep_load_cases_"))
    values = [round(float(v), 1) for v in np.linspace(200, 650, a.runs)]
    t_one, _ = _sweep(tmp, a.case_dir, "one", values[:1])
    t_many, out = _sweep(tmp, a.case_dir, "many", values)
    print(f"one-run sweep: {t_one:.1f} s; {a.runs}-run load-only sweep: {t_many:.1f} s")
    print(f"ratio: {t_many / t_one:.2f} x (issue 17 target <= 1.5)")
    for i, g in enumerate(values):
        run = out / "runs" / f"run_{i:03d}"
        rec = json.loads((run / "run.json").read_text())
        solver = json.loads((run / "solve" / "summary.json").read_text())["solver"]["name"]
        print(
            f"  {rec['run']}: {g:6.1f} N applied, contact force "
            f"{rec['outputs']['contact_force_N']:.2f} N, solver {solver}"
        )
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

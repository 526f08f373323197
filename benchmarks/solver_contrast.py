"""Iterative solver on the bone / soft-tissue contrast: near-nullspace variants, measured.

Run: .venv/bin/python benchmarks/solver_contrast.py [out/demo/solve/fe_case.toml ...]

For each FE case (e.g. the solve stage's fe_case.toml of the demo or of cases/vhf_right.toml)
solves with the p-multigrid CG twice: the global six rigid-body modes as the P1 level's
near-nullspace (``region_modes = false``), and with six more per stiff region (each bone,
``region_modes = true``). Prints DOFs, iterations, final residual, setup and solve seconds and
peak RSS. Figures: docs/fe_case.md ("How it is fast").
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from biofoot import fem
from biofoot.fem.solve import peak_rss_mb


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=["out/demo/solve/fe_case.toml"])
    ap.add_argument("--variants", nargs="+", default=["global", "bones"])
    args = ap.parse_args()
    for path in args.cases:
        base = fem.build_model(fem.read_case(path))
        for v in args.variants:
            opts = replace(base.solver, name="amg", region_modes=(v == "bones"))
            r = fem.solve(replace(base, solver=opts))
            i = r.info
            print(
                f"{path} [{v}]: {base.n_dofs} DOFs, {i.solver} {i.iterations} it, residual "
                f"{i.residual:.1e}, setup {r.times['setup']:.1f} s, solve {r.times['solve']:.1f}"
                f" s, active-set iterations {r.active_set_iterations}, peak RSS "
                f"{peak_rss_mb():.0f} MB"
            )


if __name__ == "__main__":
    main()

"""``biofoot solve CASE.toml [--out DIR]``: a linear-elastic TET10 FE solve (docs/fe_case.md)."""

from __future__ import annotations

import argparse
import sys

from biofoot.fem.case import SOLVER_NAMES

NAME = "solve"
HELP = "solve a linear-elastic TET10 FE case file (writes result.vtu and summary.json)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("case", metavar="CASE.toml", help="FE case file (schema: docs/fe_case.md)")
    p.add_argument("--out", default=None, help="output folder (default out/<case name>/solve)")
    p.add_argument(
        "--solver",
        default=None,
        choices=SOLVER_NAMES,
        help="override the case's [solver] name",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot solve output "
        "(only the files it writes are replaced)",
    )


def run(args: argparse.Namespace) -> int:
    from biofoot.fem import run_case

    s = run_case(args.case, args.out, solver=args.solver, force=args.force)
    sys.stdout.write(
        f"{s['name']}: {s['dofs']} DOFs, {s['elements']} TET10, solver {s['solver']['name']} "
        f"({s['solver']['iterations']} it, residual {s['solver']['residual']:.1e}), "
        f"max |u| {s['max_displacement_mm']:.4g} mm, energy {s['strain_energy_Nmm']:.4g} N mm, "
        f"{s['times_s'].get('total', 0):.1f} s\n"
    )
    for k, v in s["reactions_N"].items():
        sys.stdout.write(f"  reaction {k}: [{v[0]:.4g}, {v[1]:.4g}, {v[2]:.4g}] N\n")
    for k, v in s["spring_forces_N"].items():
        sys.stdout.write(f"  spring {k}: {v:.4g} N\n")
    return 0

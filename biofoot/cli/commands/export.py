"""``biofoot export MODEL --format inp|feb``: an FE case as a CalculiX/Abaqus or FEBio deck."""

from __future__ import annotations

import argparse
import sys

NAME = "export"
HELP = "write an FE case (e.g. out/<case>/solve/fe_case.toml) as an Abaqus/CalculiX or FEBio deck"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "model", metavar="MODEL", help="FE case file (docs/fe_case.md), e.g. the solve stage's"
    )
    p.add_argument("--format", required=True, choices=("inp", "feb"), dest="fmt")
    p.add_argument("--out", default=None, help="output file (default: MODEL with the suffix)")
    p.add_argument(
        "--active-set",
        action="store_true",
        help="solve first and write tension-only springs in the solved state (linear springs; "
        "the default when the model has tension-only springs)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot import fem
    from biofoot.fem.export import export_model

    case = fem.read_case(args.model)
    model = fem.build_model(case)
    need = args.active_set or any(s.tension_only for s in model.springs)
    active = fem.solve(model).spring_active if need else None
    out = Path(args.out) if args.out else Path(args.model).with_suffix(f".{args.fmt}")
    export_model(model, out, args.fmt, spring_active=active)
    sys.stdout.write(
        f"{model.name}: {model.mesh.n_elements} TET10, {model.mesh.n_nodes} nodes, "
        f"{len(model.springs)} springs -> {out}\n"
    )
    return 0

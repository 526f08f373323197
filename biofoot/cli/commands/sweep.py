"""``biofoot sweep SWEEP.toml --out DIR``: a parameter sweep of a case on Dask (docs/sweep.md)."""

from __future__ import annotations

import argparse
import sys

NAME = "sweep"
HELP = "run a parameter sweep of a case (grid, zip or Latin hypercube) on a Dask cluster"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", metavar="SWEEP.toml", help="sweep file (see cases/demo_sweep.toml)")
    p.add_argument("--out", default=None, help="output folder (default out/<sweep name>)")
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of a running Dask scheduler (default: a LocalCluster on this machine)",
    )
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers")
    p.add_argument("--threads", type=int, default=1, help="solver threads per worker")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot sweep output "
        "(only the files it writes are replaced)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot.io.outdir import claim_dir
    from biofoot.sweep import read_sweep, run_sweep
    from biofoot.sweep.engine import SWEEP_ENTRIES

    sw = read_sweep(args.sweep)
    out = Path(args.out) if args.out else Path("out") / sw.name
    # written run by run (a re-run skips the runs done): the folder is claimed, not swapped in
    claim_dir(out, "sweep", SWEEP_ENTRIES, force=args.force)
    s = run_sweep(sw, out, scheduler=args.scheduler, workers=args.workers, threads=args.threads)
    sys.stdout.write(
        f"sweep {s['sweep']}: {s['ok']} of {s['runs']} runs ok "
        f"({s['skipped_done']} already done), {s['seconds']:.0f} s; table {out / 'table.csv'}\n"
    )
    for f in s["failed"]:
        sys.stdout.write(f"  failed {f['run']} {f['values']}: {f['error']}\n")
    return 0

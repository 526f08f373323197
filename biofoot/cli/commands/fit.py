"""``biofoot fit ...``: foot and last measures, fit against lasts, the feet/lasts database.

Forms (docs/fit.md)::

    biofoot fit measure FILE --out DIR          measures.json, sections.csv, measures.png
    biofoot fit FOOT LAST [LAST...] --out DIR   fit.json (index, zones, ranking), pictures
    biofoot fit add foot|last FILE --db DB      store a measured model (same file once)
    biofoot fit list --db DB                    stored scans
    biofoot fit export --db DB --out CSV        one row per scan, one column per dimension
    biofoot fit closest FOOT --db DB            stored lasts nearest a foot
    biofoot fit group NAME --db DB              the feet of a group (dimensions)
    biofoot fit history SUBJECT --db DB --dimension NAME [--out PNG]
"""

from __future__ import annotations

import argparse
import json
import sys

NAME = "fit"
HELP = "foot/last alignment, 5 mm sections, dimensions, comfort index and database"
ACTIONS = ("measure", "add", "list", "export", "closest", "group", "history")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = __doc__.split("::", 1)[1]
    p.add_argument("items", nargs="+", metavar="ARG", help="an action and its files (below)")
    p.add_argument("--out", default=None, help="output folder (CSV/PNG file for export/history)")
    p.add_argument(
        "--kind", choices=("foot", "last"), default=None, help="what `measure` reads (default foot)"
    )
    p.add_argument(
        "--side",
        choices=("right", "left"),
        default=None,
        help="override the detected side (a left model is mirrored)",
    )
    p.add_argument(
        "--units",
        choices=("auto", "mm", "m", "cm", "in"),
        default="auto",
        help="model units: auto converts metres/inches with a warning; mm refuses them",
    )
    p.add_argument(
        "--heel-height",
        type=float,
        default=0.0,
        help="a last's heel-seat height above the tread (mm)",
    )
    p.add_argument("--landmarks", default=None, help="JSON of landmark overrides (frame mm)")
    p.add_argument("--step", type=float, default=5.0, help="section spacing (mm, default 5)")
    p.add_argument(
        "--no-shape-check",
        action="store_true",
        help="accept a model whose shape looks like the other kind",
    )
    p.add_argument("--comfort", default=None, help="comfort TOML (default models/fit_comfort.toml)")
    p.add_argument("--db", default="biofoot_fit.sqlite", help="database file or SQLAlchemy URL")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot fit output "
        "(only the files it writes are replaced)",
    )
    p.add_argument("--subject", default=None, help="subject id stored with `add` (a person)")
    p.add_argument("--sex", default=None, help="subject's sex stored with `add` (e.g. F, M)")
    p.add_argument("--group", default=None, help="group label stored with `add` / read by `group`")
    p.add_argument("--visit", default=None, help="visit date (YYYY-MM-DD)")
    p.add_argument("--size", default=None, help="a last's size label")
    p.add_argument("--dimension", default="ball_girth", help="dimension for history")
    p.add_argument("--no-png", action="store_true", help="skip the pictures")


def _measure(args, path, kind):
    from biofoot.fit.io import read_model
    from biofoot.fit.landmarks import read_landmarks
    from biofoot.fit.measure import measure

    lm = read_landmarks(args.landmarks) if args.landmarks else None
    return measure(
        read_model(path, units=args.units),
        kind=kind,
        side=args.side,
        heel_height=args.heel_height if kind == "last" else 0.0,
        landmarks=lm,
        step=args.step,
        check_kind=not args.no_shape_check,
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot.errors import InputError
    from biofoot.fit import database as fdb
    from biofoot.io.outdir import check_out_dir, owned_dir

    action, rest = args.items[0], args.items[1:]
    out = sys.stdout
    if action == "measure":
        if len(rest) != 1:
            raise InputError("fit measure: give one FILE")
        from biofoot.fit.measure import write_measurement

        dest = Path(args.out or f"out/fit/{Path(rest[0]).stem}")
        check_out_dir(dest, "fit measure", force=args.force)
        m = _measure(args, rest[0], args.kind or "foot")
        with owned_dir(dest, "fit measure", force=args.force) as tmp:
            data = write_measurement(m, tmp, png=not args.no_png)
        out.write(json.dumps(data["dimensions_mm"], indent=1) + f"\noutputs in {dest}\n")
        return 0
    if action == "add":
        if len(rest) != 2 or rest[0] not in ("foot", "last"):
            raise InputError("fit add: give foot|last FILE")
        m = _measure(args, rest[1], rest[0])
        sid, added = fdb.add(
            fdb.open_db(args.db),
            m,
            subject=args.subject,
            sex=args.sex,
            group=args.group,
            visit=args.visit,
            size=args.size,
        )
        out.write(f"{'added' if added else 'already stored'}: scan {sid} ({m.name})\n")
        return 0
    if action == "list":
        for r in fdb.list_scans(fdb.open_db(args.db)):
            out.write(json.dumps(r) + "\n")
        return 0
    if action == "export":
        path = fdb.export_csv(fdb.open_db(args.db), args.out or "fit_export.csv")
        out.write(f"written {path}\n")
        return 0
    if action == "closest":
        m = _measure(args, rest[0], "foot")
        for r in fdb.closest_lasts(fdb.open_db(args.db), m.dimensions):
            out.write(json.dumps(r) + "\n")
        return 0
    if action == "group":
        for r in fdb.group_dimensions(fdb.open_db(args.db), rest[0]):
            out.write(json.dumps(r) + "\n")
        return 0
    if action == "history":
        rows = fdb.history(fdb.open_db(args.db), rest[0], args.side or "right", args.dimension)
        for visit, val in rows:
            out.write(f"{visit}\t{val:.2f}\n")
        if args.out and rows:
            from biofoot.fit.plots import history_png

            history_png([r[0] for r in rows], [r[1] for r in rows], args.out, args.dimension)
        return 0
    if not rest:
        raise InputError(
            f"fit: unknown action {action!r}; use one of {', '.join(ACTIONS)} "
            "or give FOOT LAST [LAST...]"
        )
    from biofoot.fit.comfort import load_params
    from biofoot.fit.report import fit_report

    params = load_params(args.comfort)
    dest = Path(args.out or f"out/fit/{Path(action).stem}")
    check_out_dir(dest, "fit", force=args.force)
    foot = _measure(args, action, "foot")
    lasts = [_measure(args, p, "last") for p in rest]
    with owned_dir(dest, "fit", force=args.force) as tmp:
        data = fit_report(foot, lasts, tmp, params, png=not args.no_png)
    for r in data["ranking"]:
        out.write(f"{r['rank']}. {r['name']}: comfort index {r['index']:.1f}\n")
    out.write(f"outputs in {dest}\n")
    return 0

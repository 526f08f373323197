"""``biofoot run CASE.toml``: run every stage of a case that is not already up to date."""

from __future__ import annotations

import argparse
import tomllib

from biofoot.errors import ConfigError

NAME = "run"
HELP = "run a case file's pipeline stage by stage, re-using up-to-date stage outputs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("case", metavar="CASE.toml", help="case file (see cases/)")
    p.add_argument("--out", default=None, help="output folder (default out/<case name>)")
    p.add_argument(
        "--force",
        action="store_true",
        help="re-run every stage; also write into an --out folder that is not a biofoot run "
        "output (only the files the run writes are replaced)",
    )
    p.add_argument(
        "--until", default=None, metavar="STAGE", help="stop after this stage (e.g. mesh)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="STAGE.KEY=VALUE",
        help="override a stage option, value in TOML syntax (e.g. ct.path='\"/data/ct\"'); "
        "repeatable",
    )


def parse_set(items: list[str]) -> dict[str, dict[str, object]]:
    """Parse ``STAGE.KEY=VALUE`` overrides; VALUE is TOML, bare words are strings."""
    out: dict[str, dict[str, object]] = {}
    for item in items:
        lhs, sep, rhs = item.partition("=")
        stage, dot, key = lhs.partition(".")
        if not sep or not dot or not stage or not key:
            raise ConfigError(f"--set {item!r}: expected STAGE.KEY=VALUE")
        try:
            value = tomllib.loads(f"v = {rhs}")["v"]
        except tomllib.TOMLDecodeError:
            value = rhs
        out.setdefault(stage, {})[key] = value
    return out


def run(args: argparse.Namespace) -> int:
    import logging

    from biofoot.pipeline.runner import run_case

    results = run_case(
        args.case, args.out, force=args.force, overrides=parse_set(args.set), until=args.until
    )
    logging.getLogger(__name__).info("case finished: %d stage(s)", len(results))
    return 0

"""Entry point of the ``biofoot`` console script.

Subcommands are discovered from :mod:`biofoot.cli.commands`: each module defines ``NAME``,
``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``. A new stage adds one module and
nothing else. Errors become one line on stderr and a non-zero exit code; ``-v`` adds the
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
import warnings
from collections.abc import Sequence

from biofoot import __version__, progress
from biofoot.errors import BiofootError

log = logging.getLogger("biofoot")


def _commands() -> dict[str, object]:
    from biofoot.cli import commands

    mods = {}
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        mods[mod.NAME] = mod
    return mods


def _common(default: object = 0) -> argparse.ArgumentParser:
    """-v/-q options; subcommands get ``SUPPRESS`` defaults so they don't reset the top level."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("output")
    g.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=default,
        help="more log output (-vv for debug); tracebacks on errors",
    )
    g.add_argument(
        "-q",
        "--quiet",
        action="count",
        default=default,
        help="only warnings and errors; no progress bars",
    )
    return p


def build_parser() -> argparse.ArgumentParser:
    common, sub_common = _common(), _common(argparse.SUPPRESS)
    parser = argparse.ArgumentParser(
        prog="biofoot",
        description="biofoot: the human foot from CT imaging to FE mechanics to fit "
        "(units: mm, N, MPa).",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"biofoot {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, mod in _commands().items():
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP, parents=[sub_common])
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _setup_logging(verbose: int, quiet: int) -> None:
    level = logging.INFO
    if quiet:
        level = logging.WARNING
    elif verbose >= 2:
        level = logging.DEBUG
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)-7s %(message)s", "%H:%M:%S"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    logging.captureWarnings(True)
    warnings.simplefilter("default")
    progress.enable(not quiet and sys.stderr.isatty())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code (0 ok, 1 bad input, 2 internal error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    verbose = getattr(args, "verbose", 0)
    _setup_logging(verbose, getattr(args, "quiet", 0))
    try:
        return int(args._run(args) or 0)
    except BiofootError as exc:
        if verbose:
            log.exception("failed")
        sys.stderr.write(f"biofoot {args.command}: error: {exc}\n")
        return 1
    except (OSError, MemoryError) as exc:
        if verbose:
            log.exception("failed")
        sys.stderr.write(f"biofoot {args.command}: error: {exc}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write("biofoot: interrupted\n")
        return 130
    except Exception as exc:
        if verbose:
            log.exception("internal error")
        hint = "" if verbose else " (run with -v for the traceback)"
        sys.stderr.write(
            f"biofoot {args.command}: internal error: {type(exc).__name__}: {exc}{hint}\n"
        )
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

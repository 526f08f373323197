"""Entry point of the ``biofoot`` console script.

Subcommands are discovered from :mod:`biofoot.cli.commands`: each module defines ``NAME``,
``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``. A new stage adds one module and
nothing else. Every subcommand, nested ones (``scan fpp``) included, takes ``-v/-q``.

Messages are one line each, ``biofoot COMMAND: error: ...`` or ``biofoot COMMAND: warning:
...`` (Python warnings and WARNING log records alike); ``-v`` adds the traceback of an error,
``-vv`` debug lines (among them what compiled libraries print: VTK, MeshFix, Gmsh).

Exit codes (:data:`EXIT_CODES`): 0 success; 1 a user error (bad input file, value or option
value, missing file: the message says what to change); 2 a usage error (unknown option, missing
argument: argparse's message); 3 an internal error (a bug or a broken installation: the
message names the exception; please report it with ``-v``); 130 interrupted.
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

EXIT_OK, EXIT_USER, EXIT_USAGE, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: exit code -> meaning (also in ``biofoot --help``)
EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_USER: "user error: bad input file, value or option (the message says what)",
    EXIT_USAGE: "usage error: unknown option or missing argument",
    EXIT_INTERNAL: "internal error: a bug or a broken installation (rerun with -v, report it)",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C)",
}


def _commands() -> dict[str, object]:
    from biofoot.cli import commands

    mods = {}
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        mods[mod.NAME] = mod
    return mods


def _add_common(p: argparse.ArgumentParser, default: object) -> None:
    """Add -v/-q to ``p`` and to every nested subcommand parser of ``p``."""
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
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                _add_common(sub, argparse.SUPPRESS)


def build_parser() -> argparse.ArgumentParser:
    codes = "".join(f"\n  {k:>3}  {v}" for k, v in EXIT_CODES.items())
    parser = argparse.ArgumentParser(
        prog="biofoot",
        description="biofoot: the human foot from CT imaging to FE mechanics to fit "
        "(units: mm, N, MPa).",
        epilog=f"exit codes:{codes}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"biofoot {__version__}")
    _add_common(parser, 0)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, mod in _commands().items():
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        _add_common(p, argparse.SUPPRESS)
        p.set_defaults(_run=mod.run)
    return parser


class _Formatter(logging.Formatter):
    """INFO/DEBUG: ``HH:MM:SS LEVEL message``; WARNING and above: the one-line message format
    of errors, ``biofoot COMMAND: warning: message``."""

    def __init__(self, command: str):
        super().__init__("%(asctime)s %(levelname)-7s %(message)s", "%H:%M:%S")
        self.command = command

    def format(self, record: logging.LogRecord) -> str:
        if record.levelno >= logging.WARNING:
            level = "warning" if record.levelno < logging.ERROR else "error"
            text = " ".join(record.getMessage().split("\n"))
            out = f"biofoot {self.command}: {level}: {text}"
            if record.exc_info:
                out += "\n" + self.formatException(record.exc_info)
            return out
        return super().format(record)


class _Handler(logging.StreamHandler):
    """stderr handler that tells :mod:`biofoot.progress` something was reported."""

    def emit(self, record: logging.LogRecord) -> None:
        progress.touch()
        super().emit(record)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings as one log line (no source line)."""
    logging.getLogger("biofoot.warnings").warning("%s", message)


def _setup_logging(verbose: int, quiet: int, command: str = "") -> None:
    level = logging.INFO
    if quiet:
        level = logging.WARNING
    elif verbose >= 2:
        level = logging.DEBUG
    handler = _Handler(sys.stderr)
    handler.setFormatter(_Formatter(command))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    warnings.simplefilter("default")
    warnings.showwarning = _show_warning
    progress.enable(not quiet and sys.stderr.isatty())


def _error(command: str, text: str) -> None:
    text = " ".join(str(text).split("\n"))
    sys.stderr.write(f"biofoot {command}: error: {text}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code (see :data:`EXIT_CODES`)."""
    parser = build_parser()
    args = parser.parse_args(argv)  # usage errors: SystemExit(2) from argparse
    verbose = getattr(args, "verbose", 0)
    command = " ".join(
        str(c) for c in (args.command, getattr(args, "scan_command", None)) if c is not None
    )
    _setup_logging(verbose, getattr(args, "quiet", 0), command)
    try:
        with progress.heartbeat(f"biofoot {command}"):
            return int(args._run(args) or 0)
    except (BiofootError, OSError, MemoryError) as exc:
        if verbose:
            log.error("traceback", exc_info=exc)
        text = str(exc) if not isinstance(exc, MemoryError) else "out of memory"
        _error(command, text + _notes(exc))
        return EXIT_USER
    except KeyboardInterrupt:
        sys.stderr.write("biofoot: interrupted\n")
        return EXIT_INTERRUPTED
    except Exception as exc:
        if verbose:
            log.error("internal error", exc_info=exc)
        hint = " (run with -v for the traceback)" if not verbose else ""
        _error(command, f"internal error: {type(exc).__name__}: {exc}{_notes(exc)}{hint}")
        return EXIT_INTERNAL


def _notes(exc: BaseException) -> str:
    notes = [n for n in getattr(exc, "__notes__", ()) if n]
    return "".join(f" ({n})" for n in notes)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

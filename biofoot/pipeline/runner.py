"""Running a case file stage by stage, re-using what is up to date.

Case file (TOML)::

    [case]
    name = "demo"                  # output folder out/<name> unless --out is given
    description = "..."            # optional
    stages = ["ct", "read"]        # optional: which stages, in order (default: all)

    [stages.ct]                    # options of one stage (see each stage's docstring)
    source = "phantom"

A stage's key is a hash of its options, the content of every file or folder its options name
(materials, seeds, label maps, STL folders, DICOM series: :func:`biofoot.io.digest.
content_digest`), the keys of the stages before it and the biofoot version;
``<out>/<stage>/stage.json`` records it, and a stage whose key is unchanged is reused.
Before the first stage runs, every stage's options are checked against their declarations
(:data:`biofoot.pipeline.stages.SCHEMAS`: units, ranges, unknown keys, referenced files).
Every stage folder is written to a temporary folder and moved into place only when the stage
succeeds, so a failed stage leaves earlier results intact. The output root must be new, empty
or an earlier output of ``biofoot run`` unless ``force`` (:mod:`biofoot.io.outdir`). The case
file itself is copied to ``<out>/case.toml``.

Messages name final folders, never the temporary ones: a log line or an error raised while a
stage runs has its temporary folder replaced by ``<out>/<stage>``. An exception that is not a
:class:`~biofoot.errors.BiofootError` (a bug, a missing package) is re-raised as it is, with a
note naming the stage, so the CLI reports it as an internal error.

Paths in a stage summary (``stage.json``) are written relative to the output root when they
lie inside it (:func:`portable`), so an output folder can be moved; :func:`resolve` turns them
back into paths.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from biofoot import __version__, progress
from biofoot.config import Table, safe_name
from biofoot.errors import BiofootError, ConfigError
from biofoot.io.atomic import write_json, write_text
from biofoot.io.digest import content_digest
from biofoot.io.outdir import check_out_dir, claim_dir, owned_dir

log = logging.getLogger(__name__)


@dataclass
class StageContext:
    """What a stage function gets.

    Attributes
    ----------
    name : str
        The stage name.
    case_file : Path
        The case file (relative paths in it are relative to its folder).
    out_root : Path
        ``out/<case>``: each stage's final folder is ``out_root / <stage>``.
    work : Path
        The temporary folder the stage writes into (becomes ``out_root / name``).
    upstream : dict
        Stage name -> final output folder of every stage that ran before this one.
    results : dict
        Stage name -> the summary dict each earlier stage returned.
    """

    name: str
    case_file: Path
    out_root: Path
    work: Path
    upstream: dict[str, Path] = field(default_factory=dict)
    results: dict[str, dict[str, Any]] = field(default_factory=dict)


StageFn = Callable[[StageContext, Table], dict[str, Any]]


@dataclass(frozen=True)
class StageSchema:
    """What the runner checks of a stage's options before the first stage runs.

    Attributes
    ----------
    params : dict
        Option -> :class:`biofoot.guards.Param` of every numeric option (unit and ranges).
    other : tuple of str
        The stage's other (string, boolean, path) options.
    precheck : callable, optional
        ``precheck(options: Table)`` checks referenced files (material sets, seed files).
    inputs : callable, optional
        ``inputs(options: dict) -> list of Path``: files the stage reads that no option
        names (a default material set); their content enters the stage's key.
    """

    params: dict[str, Any]
    other: tuple[str, ...] = ()
    precheck: Callable[[Table], None] | None = None
    inputs: Callable[[dict[str, Any]], list[Path]] | None = None


def _input_digests(options: dict[str, Any], base: Path, extra: tuple = ()) -> dict[str, str]:
    """Content digest of every existing file or folder an option names (or ``extra`` lists)."""
    out = {}
    for k, v in sorted(options.items()):
        if isinstance(v, str) and v and "\0" not in v:
            p = Path(v).expanduser()
            p = p if p.is_absolute() else base / p
            try:
                exists = p.exists()
            except (OSError, ValueError):
                exists = False
            if exists:
                out[k] = content_digest(p)
    for p in extra:
        out[f"<{Path(p).name}>"] = content_digest(p)
    return out


def portable(summary: Any, out_root: Path) -> Any:
    """``summary`` with the paths under :data:`PATH_KEYS` that lie inside ``out_root`` made
    relative to it (others stay absolute)."""
    root = Path(out_root).resolve()
    if isinstance(summary, list):
        return [portable(v, out_root) for v in summary]
    if not isinstance(summary, dict):
        return summary
    out = {}
    for k, v in summary.items():
        if k in PATH_KEYS and isinstance(v, str) and v:
            p = Path(v).resolve()
            v = str(p.relative_to(root)) if p.is_relative_to(root) else str(p)
        out[k] = portable(v, out_root)
    return out


def resolve(path: str | Path, out_root: Path) -> Path:
    """A path from a stage summary: relative ones are relative to the output root."""
    p = Path(path)
    return p if p.is_absolute() else Path(out_root) / p


class _Rewrite(logging.Filter):
    """Replace the temporary folder of a running stage by its final folder in log records."""

    def __init__(self, old: str, new: str):
        super().__init__()
        self.old, self.new = old, new

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        if self.old in msg:
            record.msg, record.args = msg.replace(self.old, self.new), None
        return True


@contextmanager
def _final_paths(work: Path, final: Path) -> Iterator[None]:
    """While a stage runs: log lines name ``final`` instead of ``work``; an exception's message
    too (its type is kept)."""
    f = _Rewrite(str(work), str(final))
    handlers = list(logging.getLogger().handlers)
    for h in handlers:
        h.addFilter(f)
    try:
        yield
    except Exception as exc:
        if exc.args and any(isinstance(a, str) and str(work) in a for a in exc.args):
            exc.args = tuple(
                a.replace(str(work), str(final)) if isinstance(a, str) else a for a in exc.args
            )
        raise
    finally:
        for h in handlers:
            h.removeFilter(f)


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-1 of the biofoot package's own files (sources and package data, by relative path).

    Part of every stage's key: a stage made by other code (an update of the package that kept
    its version number) is run again, not reused.
    """
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha1()
    for f in sorted(root.rglob("*")):
        if not f.is_file() or "__pycache__" in f.parts or f.suffix in (".pyc", ".pyo"):
            continue
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def _key(
    name: str, options: dict[str, Any], upstream_keys: list[str], inputs: dict[str, str]
) -> str:
    blob = json.dumps(
        {
            "stage": name,
            "options": options,
            "inputs": inputs,
            "upstream": upstream_keys,
            "version": __version__,
            "code": code_fingerprint(),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _is_run_output(registry: dict) -> Callable[[Path], bool]:
    """A run output made before output markers existed: case.toml and stage folders only."""

    def legacy(path: Path) -> bool:
        names = {p.name for p in path.iterdir() if not p.name.startswith(".")}
        return "case.toml" in names and names <= {"case.toml", "summary.json", *registry}

    return legacy


def _is_stage_output(stage: str) -> Callable[[Path], bool]:
    def legacy(path: Path) -> bool:
        try:
            return json.loads((path / "stage.json").read_text()).get("stage") == stage
        except (OSError, ValueError, AttributeError):
            return False

    return legacy


def precheck(
    case_file: Path, order: list[str], options: dict[str, dict[str, Any]], schemas: dict
) -> None:
    """Check every stage's options before any stage runs (ConfigError naming file and key)."""
    for stage in order:
        schema = schemas.get(stage)
        if schema is None:
            continue
        where = f"{case_file} [stages.{stage}]"
        from biofoot.guards import check_params

        check_params(options.get(stage, {}), schema.params, where, other=schema.other)
        if schema.precheck is not None:
            schema.precheck(Table(dict(options.get(stage, {})), where=where, base=case_file.parent))


def load_case(
    case_file: str | Path,
    overrides: dict[str, dict[str, Any]] | None = None,
    stages: dict[str, StageFn] | None = None,
) -> tuple[str, list[str], dict[str, dict[str, Any]]]:
    """Read and check a case file and every stage's options, running nothing.

    Returns
    -------
    name : str
        The case name (a plain folder name).
    order : list of str
        The stages to run, in order.
    options : dict
        Stage -> its options with the overrides applied, all checked (:func:`precheck`).
    """
    from biofoot.pipeline.stages import SCHEMAS, STAGES

    registry = STAGES if stages is None else stages
    case_file = Path(case_file)
    top = Table.from_file(case_file)
    case = top.table("case")
    name = safe_name(case.string("name"), f"{case.where}: key 'name'")
    case.string("description", "")
    order = case.raw("stages", list(registry))
    if not isinstance(order, list) or not all(isinstance(s, str) for s in order):
        raise ConfigError(f"{case.where}: key 'stages' must be a list of stage names")
    unknown = [s for s in order if s not in registry]
    if unknown:
        raise ConfigError(
            f"{case.where}: unknown stage(s) {', '.join(unknown)}; known: {', '.join(registry)}"
        )
    case.done()
    opts_all = top.table("stages", {})
    for s in opts_all.keys():
        if s not in registry:
            raise ConfigError(f"{opts_all.where}: options for unknown stage '{s}'")
    top.done()
    overrides = overrides or {}
    for s in overrides:
        if s not in order:
            raise ConfigError(
                f"--set: stage '{s}' is not in this case's stages ({', '.join(order)})"
            )

    all_opts = {}
    for stage in order:
        o = opts_all.data.get(stage, {})
        if not isinstance(o, dict):
            raise ConfigError(f"{opts_all.where}: 'stages.{stage}' must be a table")
        all_opts[stage] = {**o, **overrides.get(stage, {})}
    precheck(case_file, order, all_opts, SCHEMAS if stages is None else {})
    return name, order, all_opts


def run_case(
    case_file: str | Path,
    out: str | Path | None = None,
    *,
    force: bool = False,
    overrides: dict[str, dict[str, Any]] | None = None,
    stages: dict[str, StageFn] | None = None,
    until: str | None = None,
) -> dict[str, dict[str, Any]]:
    """Run every stage of a case that is not already up to date.

    Parameters
    ----------
    case_file : path
        The case TOML.
    out : path, optional
        Output root; default ``out/<case.name>`` relative to the current folder.
    force : bool
        Re-run every stage even if up to date.
    overrides : dict, optional
        ``{stage: {option: value}}`` replacing options of the case file (CLI ``--set``).
    stages : dict, optional
        Stage registry; default :data:`biofoot.pipeline.stages.STAGES`.
    until : str, optional
        Stop after this stage (CLI ``--until``); later stages are left as they are.

    Returns
    -------
    dict
        Stage name -> summary returned by the stage (or read back from ``stage.json``).
    """
    from biofoot.pipeline.stages import SCHEMAS, STAGES

    registry = STAGES if stages is None else stages
    case_file = Path(case_file)
    name, order, all_opts = load_case(case_file, overrides, stages)
    if until is not None:
        if until not in order:
            raise ConfigError(
                f"--until: stage '{until}' is not in this case's stages ({', '.join(order)})"
            )
        order = order[: order.index(until) + 1]

    out_root = Path(out) if out is not None else Path("out") / name
    legacy = _is_run_output(registry)
    check_out_dir(out_root, "run", force=force, legacy=legacy)
    claim_dir(out_root, "run", ["case.toml", "summary.json", *order], force=force, legacy=legacy)
    if case_file.resolve() != (out_root / "case.toml").resolve():
        write_text(out_root / "case.toml", case_file.read_text(encoding="utf-8"))

    upstream: dict[str, Path] = {}
    results: dict[str, dict[str, Any]] = {}
    keys: list[str] = []
    for i, stage in enumerate(order, start=1):
        options = dict(all_opts[stage])
        schema = SCHEMAS.get(stage) if stages is None else None
        extra = schema.inputs(options) if schema is not None and schema.inputs else ()
        key = _key(stage, options, keys, _input_digests(options, case_file.parent, extra))
        final = out_root / stage
        record = final / "stage.json"
        if not force and record.is_file():
            try:
                prev = json.loads(record.read_text())
            except json.JSONDecodeError:
                prev = {}
            if prev.get("key") == key:
                log.info("[%d/%d] %s: up to date, reusing %s", i, len(order), stage, final)
                summary = _absolute(prev.get("summary", {}), out_root)
                upstream[stage], results[stage] = final, summary
                keys.append(key)
                continue
        log.info("[%d/%d] %s: running", i, len(order), stage)
        if final.is_symlink():
            # a stage linked in from elsewhere (a sweep's shared base/<stage>): the new result
            # goes into a folder of this case's own; the link goes, its target is never touched
            log.info("%s: a link to %s; replaced by this case's own folder", final, final.resolve())
            final.unlink()
        t0 = time.perf_counter()
        table = Table(options, where=f"{case_file} [stages.{stage}]", base=case_file.parent)
        try:
            with (
                owned_dir(
                    final, f"run:{stage}", force=force, legacy=_is_stage_output(stage)
                ) as work,
                _final_paths(work, final),
            ):
                ctx = StageContext(stage, case_file, out_root, work, dict(upstream), dict(results))
                with progress.heartbeat(f"[{i}/{len(order)}] {stage}"):
                    summary = registry[stage](ctx, table) or {}
                table.done()
                elapsed = time.perf_counter() - t0
                write_json(
                    work / "stage.json",
                    {
                        "stage": stage,
                        "key": key,
                        "version": __version__,
                        "seconds": round(elapsed, 3),
                        "summary": portable(summary, out_root),
                    },
                )
        except BiofootError:
            raise
        except Exception as exc:  # a bug or a broken installation: stays an internal error
            exc.add_note(f"in stage '{stage}'")
            raise
        log.info("[%d/%d] %s: done in %.1f s -> %s", i, len(order), stage, elapsed, final)
        upstream[stage], results[stage] = final, summary
        keys.append(key)
    write_json(
        out_root / "summary.json",
        {"case": name, "version": __version__, "stages": portable(results, out_root)},
    )
    return results


def _absolute(summary: Any, out_root: Path) -> Any:
    """Stage summary read back from ``stage.json``: the known path keys made absolute again
    (relative to the output root, wherever it is now)."""
    if isinstance(summary, dict):
        return {
            k: str(resolve(v, out_root).resolve())
            if k in PATH_KEYS and isinstance(v, str) and v
            else _absolute(v, out_root)
            for k, v in summary.items()
        }
    return summary


#: Keys of stage summaries that hold paths (see :func:`portable`).
PATH_KEYS = ("dicom_dir",)

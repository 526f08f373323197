"""Running a case file stage by stage, re-using what is up to date.

Case file (TOML)::

    [case]
    name = "demo"                  # output folder out/<name> unless --out is given
    description = "..."            # optional
    stages = ["ct", "read"]        # optional: which stages, in order (default: all)

    [stages.ct]                    # options of one stage (see each stage's docstring)
    source = "phantom"

A stage's key is a hash of its options, the keys of the stages before it and the biofoot
version; ``<out>/<stage>/stage.json`` records it, and a stage whose key is unchanged is reused.
Every output folder is written to a temporary sibling and moved into place only when the stage
succeeds, so a failed stage leaves earlier results intact. The case file itself is copied to
``<out>/case.toml``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from biofoot import __version__
from biofoot.config import Table
from biofoot.errors import BiofootError, ConfigError, StageError
from biofoot.io.atomic import atomic_dir, write_json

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


def _key(name: str, options: dict[str, Any], upstream_keys: list[str]) -> str:
    blob = json.dumps(
        {"stage": name, "options": options, "upstream": upstream_keys, "version": __version__},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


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
        Stop after this stage (the stages after it are not run).

    Returns
    -------
    dict
        Stage name -> summary returned by the stage (or read back from ``stage.json``).
    """
    from biofoot.pipeline.stages import STAGES

    registry = STAGES if stages is None else stages
    case_file = Path(case_file)
    top = Table.from_file(case_file)
    case = top.table("case")
    name = case.string("name")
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
    if until is not None:
        if until not in order:
            raise ConfigError(f"until: stage '{until}' is not in this case's stages")
        order = order[: order.index(until) + 1]
    overrides = overrides or {}
    for s in overrides:
        if s not in order:
            raise ConfigError(
                f"--set: stage '{s}' is not in this case's stages ({', '.join(order)})"
            )

    out_root = Path(out) if out is not None else Path("out") / name
    out_root.mkdir(parents=True, exist_ok=True)
    if case_file.resolve() != (out_root / "case.toml").resolve():
        shutil.copyfile(case_file, out_root / "case.toml")

    upstream: dict[str, Path] = {}
    results: dict[str, dict[str, Any]] = {}
    keys: list[str] = []
    for i, stage in enumerate(order, start=1):
        options = dict(opts_all.data.get(stage, {}))
        options.update(overrides.get(stage, {}))
        key = _key(stage, options, keys)
        final = out_root / stage
        record = final / "stage.json"
        if not force and record.is_file():
            try:
                prev = json.loads(record.read_text())
            except json.JSONDecodeError:
                prev = {}
            if prev.get("key") == key:
                log.info("[%d/%d] %s: up to date, reusing %s", i, len(order), stage, final)
                upstream[stage], results[stage] = final, prev.get("summary", {})
                keys.append(key)
                continue
        log.info("[%d/%d] %s: running", i, len(order), stage)
        t0 = time.perf_counter()
        table = Table(options, where=f"{case_file} [stages.{stage}]", base=case_file.parent)
        try:
            with atomic_dir(final) as work:
                ctx = StageContext(stage, case_file, out_root, work, dict(upstream), dict(results))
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
                        "summary": summary,
                    },
                )
        except BiofootError:
            raise
        except Exception as exc:
            raise StageError(f"stage '{stage}' failed: {type(exc).__name__}: {exc}") from exc
        log.info("[%d/%d] %s: done in %.1f s -> %s", i, len(order), stage, elapsed, final)
        upstream[stage], results[stage] = final, summary
        keys.append(key)
    write_json(out_root / "summary.json", {"case": name, "version": __version__, "stages": results})
    return results

"""Running a sweep on Dask: one ordinary case folder per run, a table and plots at the end.

Layout of ``--out DIR``::

    DIR/base/<stage>/          stages before the first varied one, run once
    DIR/runs/run_000/          an ordinary case folder (case.toml, <stage>/, run.json)
    DIR/table.parquet, table.csv, sweep.json, outputs_vs_parameters.png, tornado.png

The stages before the first stage any parameter acts on are run once into ``DIR/base`` and
linked into every run folder, where the pipeline runner finds them up to date. Runs that differ
only in load-only solve options (:data:`biofoot.sweep.spec.LOAD_ONLY`) form one task solved
with one factorisation (:func:`biofoot.model.run.solve_foot_many`); every other run is a task of
its own. A run that fails is recorded with its error (``run.json``) and the others go on; a
run whose ``run.json`` says ``ok`` for the same values is skipped when the sweep is run again.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
import tomllib
from pathlib import Path
from typing import Any

from biofoot.config import Table
from biofoot.errors import BiofootError, ConfigError, InputError
from biofoot.io.atomic import write_json, write_text
from biofoot.sweep.spec import Run, Sweep

log = logging.getLogger(__name__)

#: Memory a worker needs for a foot solve: a base plus a share per DOF (MB), from the peak RSS
#: of the direct (PARDISO) solve of the 54k-DOF phantom model (1.6 GB incl. the base).
#: What a sweep writes into its output folder (claimed as a ``sweep`` output).
SWEEP_ENTRIES = [
    "base",
    "runs",
    "sweep.json",
    "table.csv",
    "table.parquet",
    "outputs_vs_parameters.png",
    "tornado.png",
]
WORKER_BASE_MB = 500.0
WORKER_MB_PER_DOF = 0.02
#: TET10 nodes per linear-mesh node and element (edges of a tet mesh: ~1.24 per element).
EDGES_PER_TET = 1.24


def estimate_worker_mb(mesh_summary: dict) -> float:
    """Memory (MB) one worker needs to solve the model of a mesh stage's summary."""
    nodes, elements = mesh_summary.get("nodes", 0), mesh_summary.get("elements", 0)
    dofs = 3 * (nodes + EDGES_PER_TET * elements)
    return WORKER_BASE_MB + WORKER_MB_PER_DOF * dofs


def machine_memory_mb() -> float:
    """Physical memory of this machine, MB (8192 where the platform does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    except (ValueError, OSError):  # not on every platform
        return 8192.0


def machine_workers(n_tasks: int, threads: int, worker_mb: float) -> int:
    """Workers for this machine: ``threads x workers <= cores`` and memory for each."""
    cores = os.cpu_count() or 1
    by_mem = int(0.8 * machine_memory_mb() // max(worker_mb, 1.0))
    return max(1, min(cores // max(threads, 1), by_mem, n_tasks))


def _stage_order(case: Path) -> tuple[list[str], dict]:
    from biofoot.pipeline.stages import STAGES

    data = tomllib.loads(case.read_text())
    order = data.get("case", {}).get("stages", list(STAGES))
    return list(order), data.get("stages", {})


def _materials_base(case: Path, solve_opts: dict) -> Path:
    from biofoot.model.run import DEFAULT_MATERIALS

    m = solve_opts.get("materials")
    if m is None:
        return DEFAULT_MATERIALS
    p = Path(m)
    return p if p.is_absolute() else case.parent / p


def _overrides(run: Run, params: list[tuple[str, str]], run_dir: Path, mat_base: Path) -> dict:
    """Stage overrides for one run; a changed material set is written to the run folder."""
    from biofoot.model.case import to_toml

    ov: dict[str, dict[str, Any]] = {}
    mats = None
    for name, target in params:
        parts = target.split(".")
        if parts[0] == "stages":
            ov.setdefault(parts[1], {})[parts[2]] = run.values[name]
        else:
            if mats is None:
                mats = tomllib.loads(mat_base.read_text())
            table = mats.get("materials", {}).get(parts[1])
            if table is None:
                raise ConfigError(f"{mat_base}: no material {parts[1]!r} (target {target!r})")
            table[parts[2]] = run.values[name]
    if mats is not None:
        path = write_text(run_dir / "materials.toml", to_toml(mats))
        ov.setdefault("solve", {})["materials"] = str(path.resolve())
    return ov


def _link_base(run_dir: Path, base: Path | None, prefix: list[str]) -> None:
    """Make ``run_dir`` a case output folder (claimed for ``biofoot run``, so the runner takes
    the links as its own entries) with the base stages linked in (symlinks to ``base``; a
    stage re-run in the run replaces its link by a folder, the base is never written)."""
    from biofoot.io.outdir import claim_dir

    claim_dir(run_dir, "run", ["case.toml", "summary.json", *prefix])
    for st in prefix:
        link = run_dir / st
        if link.is_symlink() and not link.exists():  # dangling: the base was moved
            link.unlink()
        if not link.exists():
            link.symlink_to((base / st).resolve(), target_is_directory=True)


def _get(d: dict, path: str):
    stage, *keys = path.split(".")
    v: Any = d.get(stage, {})
    for k in keys:
        if not isinstance(v, dict) or k not in v:
            return None
        v = v[k]
    return v


def _record(run: Run, status: str, t0: float, results=None, outputs=None, error=None) -> dict:
    rec = {"run": run.id, "values": run.values, "status": status, "error": error}
    rec["outputs"] = {k: _get(results or {}, v) for k, v in (outputs or {}).items()}
    rec["seconds"] = round(time.perf_counter() - t0, 2)
    return rec


def _precomputed_solve(src: Path, summary: dict):
    """A ``solve`` stage that checks its options and copies an already computed solve."""
    from biofoot.model.case import LoadCase

    def stage(ctx, opt: Table) -> dict:
        opt.path("materials", None, must_exist=True)
        LoadCase.from_table(opt)
        for f in sorted(src.iterdir()):
            shutil.copy2(f, ctx.work / f.name)
        return summary

    return stage


def _load_only_solves(job: dict, runs: list[Run], ovs: list[dict]) -> dict[str, Any]:
    """Solve the runs of a load-only group together; returns run id -> solve stage function."""
    from biofoot.model.case import LoadCase
    from biofoot.model.run import DEFAULT_MATERIALS, solve_foot_many

    case = Path(job["case"])
    mesh_dir = Path(job["base"]) / "mesh"
    base_opts = job["solve_options"]
    loads, outs, mats = [], [], {}
    for run, ov in zip(runs, ovs, strict=True):
        t = Table(base_opts | ov.get("solve", {}), f"{case} [stages.solve]", case.parent)
        mp = Path(t.path("materials", None, must_exist=True) or DEFAULT_MATERIALS)
        mats.setdefault(mp.read_text(), mp)  # each run has its own copy: compare contents
        loads.append(LoadCase.from_table(t))
        o = Path(job["out"]) / "runs" / run.id / ".solve_many"
        shutil.rmtree(o, ignore_errors=True)
        o.mkdir(parents=True)
        outs.append(o)
    if len(mats) != 1:
        raise InputError("a load-only group must share its material set")
    frs = solve_foot_many(
        mesh_dir, outs, loads, names=[r.id for r in runs], materials=next(iter(mats.values()))
    )
    return {
        r.id: _precomputed_solve(o, {k: fr.summary[k] for k in ("pressure", "measures", "solver")})
        for r, o, fr in zip(runs, outs, frs, strict=True)
    }


def run_group(job: dict) -> list[dict]:
    """Run one task's runs (on a Dask worker); returns their records (also in run.json).

    ``job`` holds plain values only (it travels to the worker): ``case``, ``out``, ``base``,
    ``prefix``, ``runs`` [(id, values)], ``params`` [(name, target)], ``outputs``,
    ``solve_options``, ``materials``, ``load_only``, ``threads``.
    """
    from biofoot.pipeline.runner import run_case
    from biofoot.pipeline.stages import STAGES

    try:
        from threadpoolctl import threadpool_limits

        limits = threadpool_limits(limits=job["threads"])
    except ImportError:  # optional
        limits = None
    case, out = Path(job["case"]), Path(job["out"])
    base = Path(job["base"]) if job["base"] else None
    runs = [Run(i, v) for i, v in job["runs"]]
    todo, ovs, records = [], [], {}
    for run in runs:
        t0 = time.perf_counter()
        run_dir = out / "runs" / run.id
        run_dir.mkdir(parents=True, exist_ok=True)
        try:
            _link_base(run_dir, base, job["prefix"])
            ovs.append(_overrides(run, job["params"], run_dir, Path(job["materials"])))
            todo.append(run)
        except BiofootError as exc:
            records[run.id] = _record(run, "failed", t0, error=str(exc))
    solves: dict[str, Any] = {}
    if job["load_only"] and len(todo) > 1:
        try:
            solves = _load_only_solves(job, todo, ovs)
        except Exception as exc:  # the group falls back to one solve per run
            log.warning("load-only group solve failed (%s); solving the runs one by one", exc)
    for run, ov in zip(todo, ovs, strict=True):
        t0 = time.perf_counter()
        reg = STAGES | ({"solve": solves[run.id]} if run.id in solves else {})
        try:
            res = run_case(case, out / "runs" / run.id, overrides=ov, stages=reg)
            records[run.id] = _record(run, "ok", t0, res, job["outputs"])
        except Exception as exc:  # recorded; the other runs go on
            records[run.id] = _record(run, "failed", t0, error=f"{type(exc).__name__}: {exc}")
            log.warning("run %s %s failed: %s", run.id, run.values, exc)
        shutil.rmtree(out / "runs" / run.id / ".solve_many", ignore_errors=True)
    for run in runs:
        write_json(out / "runs" / run.id / "run.json", records[run.id])
    if limits is not None:
        limits.restore_original_limits()
    return [records[r.id] for r in runs]


def _done(out: Path, run: Run) -> dict | None:
    p = out / "runs" / run.id / "run.json"
    if not p.is_file():
        return None
    rec = json.loads(p.read_text())
    return rec if rec.get("status") == "ok" and rec.get("values") == run.values else None


def plan_groups(sweep: Sweep, runs: list[Run]) -> list[tuple[list[Run], bool]]:
    """Tasks: (runs, load_only). Runs equal in every parameter that is not load-only form a
    load-only group when at least one load-only parameter varies."""
    lo = [p.name for p in sweep.parameters if p.load_only]
    if not lo:
        return [([r], False) for r in runs]
    rest = [p.name for p in sweep.parameters if not p.load_only]
    groups: dict[tuple, list[Run]] = {}
    for r in runs:
        groups.setdefault(tuple(json.dumps(r.values[n]) for n in rest), []).append(r)
    return [(g, True) for g in groups.values()]


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    threads: int = 1,
) -> dict:
    """Run every run of ``sweep`` not already done; write the table and plots.

    Parameters
    ----------
    sweep : Sweep
    out : path
        Output folder.
    scheduler : str, optional
        Address of a running Dask scheduler (e.g. ``tcp://host:8786``); its workers must see
        ``out`` and the case files at the same paths. Default: a LocalCluster on this machine.
    workers, threads : int
        LocalCluster workers (default: sized to the machine, see :func:`machine_workers`) and
        solver threads per worker.

    Returns
    -------
    dict
        The sweep summary (also ``sweep.json``): runs, failures with their parameters, files.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    from biofoot.io.outdir import claim_dir, read_marker
    from biofoot.pipeline.runner import run_case
    from biofoot.sweep.table import write_outputs

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    prev = read_marker(out)
    if prev is None or prev["command"] == "sweep":
        # what this call writes is a sweep output: `biofoot sweep` may re-run it (skipping the
        # runs done) without --force; the CLI has checked the folder before (force or not)
        claim_dir(out, "sweep", SWEEP_ENTRIES, force=True)
    t_start = time.perf_counter()
    order, stage_opts = _stage_order(sweep.case)
    first = min(order.index(p.stage) for p in sweep.parameters if p.stage in order)
    bad = [p.target for p in sweep.parameters if p.stage not in order]
    if bad:
        raise ConfigError(f"{sweep.path}: target(s) {bad} act on stages not in {sweep.case}")
    prefix = order[:first]
    base = out / "base"
    mesh_mb = WORKER_BASE_MB
    if prefix:
        log.info("sweep %s: base stages %s once into %s", sweep.name, prefix, base)
        res = run_case(sweep.case, base, until=prefix[-1])
        if "mesh" in res:
            mesh_mb = estimate_worker_mb(res["mesh"])
    runs = sweep.runs()
    done = {r.id: rec for r in runs if (rec := _done(out, r)) is not None}
    groups = [(g, lo) for g, lo in plan_groups(sweep, runs) if any(r.id not in done for r in g)]
    log.info(
        "sweep %s: %d runs, %d done before, %d task(s)",
        sweep.name,
        len(runs),
        len(done),
        len(groups),
    )
    common = {
        "case": str(sweep.case.resolve()),
        "out": str(out.resolve()),
        "base": str(base.resolve()) if prefix else None,
        "prefix": prefix,
        "params": [(p.name, p.target) for p in sweep.parameters],
        "outputs": sweep.outputs,
        "solve_options": stage_opts.get("solve", {}),
        "materials": str(_materials_base(sweep.case, stage_opts.get("solve", {})).resolve()),
        "threads": threads,
    }
    records = dict(done)
    cluster_info: dict[str, Any] = {}
    if groups:
        if scheduler:
            client = Client(scheduler)
            cluster = None
            cluster_info = {"scheduler": scheduler}
        else:
            n = workers or machine_workers(len(groups), threads, mesh_mb)
            env = {k: str(threads) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
            # the estimate decides how many workers fit; each gets at least its share of the
            # machine (the nanny restarts a worker past 95 % of its limit, killing its solve:
            # the contact demo peaks at ~4.4 GB, its estimate was 4.4 GB)
            worker_mb = max(mesh_mb, 0.8 * machine_memory_mb() / n)
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                memory_limit=f"{int(worker_mb)}MB",
                dashboard_address=None,
                # no dashboard, and the scheduler's HTTP server (/metrics) on a free port: the
                # default 8787 is taken by any other sweep or cluster on this machine (a warning,
                # and the port moves anyway)
                scheduler_kwargs={"dashboard_address": ":0"},
                env=env,
            )
            client = Client(cluster)
            cluster_info = {
                "local_workers": n,
                "threads": threads,
                "worker_mb": round(worker_mb),
                "estimate_mb": round(mesh_mb),
            }
        try:
            futures = [
                client.submit(
                    run_group,
                    common | {"runs": [(r.id, r.values) for r in g], "load_only": lo},
                    key=f"biofoot-{sweep.name}-{g[0].id}",
                    pure=False,
                )
                for g, lo in groups
            ]
            for fut in as_completed(futures):
                for rec in fut.result():
                    records[rec["run"]] = rec
                    log.info("run %s: %s", rec["run"], rec["status"])
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    ordered = [records[r.id] for r in runs]
    files = write_outputs(out, sweep, ordered)
    failed = [{"run": r["run"], "values": r["values"], "error": r["error"]} for r in ordered]
    failed = [f for f, r in zip(failed, ordered, strict=True) if r["status"] != "ok"]
    summary = {
        "sweep": sweep.name,
        "case": str(sweep.case),
        "design": sweep.design,
        "runs": len(runs),
        "ok": sum(r["status"] == "ok" for r in ordered),
        "skipped_done": len(done),
        "failed": failed,
        "cluster": cluster_info,
        "files": files,
        "seconds": round(time.perf_counter() - t_start, 2),
    }
    write_json(out / "sweep.json", summary)
    return summary

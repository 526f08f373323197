"""``biofoot sweep``: the 3 x 3 sweep on a LocalCluster with 2 workers with one bad run reported
by its parameters, re-run skipping, load-only runs sharing one factorisation, sweep-file errors.

The default suite sweeps the tests' few-thousand-tet foot (``tests/data/sweep_foot.toml``); the
heavy tests (``-m heavy``) sweep the small foot of ``tests/data/small_foot.toml``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from biofoot.errors import ConfigError
from biofoot.sweep import read_sweep, run_sweep
from biofoot.sweep.spec import LOAD_ONLY

DATA = Path(__file__).parent / "data"
#: insole E x soft-tissue E (MPa), every combination; soft-tissue nu 0.45, but 0.5 (not a valid
#: isotropic Poisson ratio) in the combination insole 0.6 / soft tissue 0.225 (``run_006``).
INSOLE_E, SOFT_E = (0.15, 0.3, 0.6), (0.225, 0.45, 0.9)
BAD = {"insole_E_MPa": 0.6, "soft_tissue_E_MPa": 0.225, "soft_tissue_nu": 0.5}


@pytest.fixture(scope="module")
def sweep_bad_3x3(tmp_path_factory):
    """The 3 x 3 sweep (insole modulus x soft-tissue modulus) of the tests' small foot on a
    LocalCluster with 2 workers, from scratch (the base stages run once in ``base/``), one
    combination with soft-tissue nu = 0.5: the outputs of cases/demo_sweep.toml."""
    d = tmp_path_factory.mktemp("sweep_small")
    combos = [(i, s) for i in INSOLE_E for s in SOFT_E]
    nu = [
        BAD["soft_tissue_nu"] if (i, s) == (BAD["insole_E_MPa"], BAD["soft_tissue_E_MPa"]) else 0.45
        for i, s in combos
    ]
    text = (Path(__file__).parents[1] / "cases" / "demo_sweep.toml").read_text()
    text = text.replace('case = "demo.toml"', f'case = "{DATA / "sweep_foot.toml"}"')
    text = text.replace('design = "grid"', 'design = "zip"')
    text = text.replace("values = [0.15, 0.3, 0.6]", f"values = {[i for i, _ in combos]}")
    text = text.replace("values = [0.225, 0.45, 0.9]", f"values = {[s for _, s in combos]}")
    text = text.replace(
        "[outputs]",
        f'[[parameter]]\nname = "soft_tissue_nu"\ntarget = "materials.soft_tissue.nu"\n'
        f"values = {nu}\n\n[outputs]",
    )
    (d / "sweep.toml").write_text(text)
    sw = read_sweep(d / "sweep.toml")
    out = d / "out"
    return sw, out, run_sweep(sw, out, workers=2)


def test_3x3_sweep_with_a_bad_run_table_plots_and_physics(sweep_bad_3x3):
    """Eight runs finish, the bad one is reported by its parameters with its error; the table
    (Parquet and CSV) and both plots are written; every run is an ordinary case folder with the
    base stages linked in; stiffer soft tissue or insole -> smaller displacement."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    _, out, s = sweep_bad_3x3
    assert s["runs"] == 9 and s["ok"] == 8 and s["cluster"]["local_workers"] == 2, s
    assert [f["run"] for f in s["failed"]] == ["run_006"] and s["failed"][0]["values"] == BAD
    err = s["failed"][0]["error"]
    assert "nu" in err and "0.5" in err, err
    t = pq.read_table(out / "table.parquet").to_pydict()
    c = pcsv.read_csv(out / "table.csv").to_pydict()
    assert t["run"] == c["run"] == [f"run_{i:03d}" for i in range(9)]
    assert t["status"] == ["ok"] * 6 + ["failed"] + ["ok"] * 2
    assert t["error"][6] == err and t["max_displacement_mm"][6] is None
    for f in ("outputs_vs_parameters.png", "tornado.png"):
        assert (out / f).stat().st_size > 10_000
    for r in t["run"]:
        run = out / "runs" / r
        for st in ("ct", "read", "segment", "mesh"):
            assert (run / st).is_symlink() and (run / st).resolve() == (out / "base" / st)
        rec = json.loads((run / "run.json").read_text())
        assert rec["status"] == t["status"][int(r[4:])]
        assert (run / "solve" / "result.vtu").is_file() == (rec["status"] == "ok")
    mesh = json.loads((out / "base" / "mesh" / "stage.json").read_text())["summary"]
    assert mesh["size_mm"] == {"bone_edge": 12.0, "skin_edge": 20.0, "max_size": 25.0}
    assert mesh["elements"] < 12_000  # tests/data/small_foot.toml: 17,314
    ins = np.array(t["insole_E_MPa"]).reshape(3, 3)
    soft = np.array(t["soft_tissue_E_MPa"]).reshape(3, 3)
    assert np.all(ins == np.array(INSOLE_E)[:, None]) and np.all(soft == np.array(SOFT_E))
    umax = np.array([np.nan if v is None else v for v in t["max_displacement_mm"]]).reshape(3, 3)
    # along soft tissue (rows) and insole (columns); NaN (the bad run) compares False: skipped
    for d in (np.diff(umax, axis=1), np.diff(umax, axis=0)):
        assert np.all(d[np.isfinite(d)] < 0), umax
    assert np.isfinite(umax).sum() == 8
    area = np.array([v for v in t["contact_area_mm2"] if v is not None])
    assert np.all(area > 1000)
    force = json.loads((out / "runs" / "run_004" / "solve" / "summary.json").read_text())
    assert force["pressure"]["contact_force_N"] == pytest.approx(350.0, rel=1e-6)


def test_3x3_rerun_skips_done_runs_and_reports_the_bad_one(sweep_bad_3x3):
    """``biofoot sweep`` again: the eight done runs are skipped, the failed one is tried again
    and printed with its parameter values and error."""
    sw, out, _ = sweep_bad_3x3
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "biofoot.cli.main",
            "sweep",
            str(sw.path),
            "--out",
            str(out),
            "--workers",
            "1",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "8 of 9 runs ok (8 already done)" in r.stdout, r.stdout
    assert f"failed run_006 {BAD}: " in r.stdout and "nu" in r.stdout, r.stdout
    assert json.loads((out / "sweep.json").read_text())["skipped_done"] == 8


@pytest.mark.heavy
def test_3x3_sweep_table_plots_and_physics(sweep_3x3):
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    _, out, summary = sweep_3x3
    assert summary["runs"] == 9 and summary["ok"] == 9, summary["failed"]
    assert summary["cluster"]["local_workers"] == 2
    t = pq.read_table(out / "table.parquet").to_pydict()
    c = pcsv.read_csv(out / "table.csv").to_pydict()
    assert t["run"] == c["run"] == [f"run_{i:03d}" for i in range(9)]
    for f in ("outputs_vs_parameters.png", "tornado.png"):
        assert (out / f).stat().st_size > 10_000
    # every run is an ordinary case folder with the base stages linked in
    for r in t["run"]:
        assert (out / "runs" / r / "solve" / "result.vtu").is_file()
        assert (out / "runs" / r / "mesh").resolve() == (out / "base" / "mesh").resolve()
    ins = np.array(t["insole_E_MPa"]).reshape(3, 3)
    soft = np.array(t["soft_tissue_E_MPa"]).reshape(3, 3)
    umax = np.array(t["max_displacement_mm"]).reshape(3, 3)
    area = np.array(t["contact_area_mm2"]).reshape(3, 3)
    assert np.all(ins[:, :1] == ins) and np.all(soft[:1] == soft)
    # stiffer soft tissue -> smaller displacement; stiffer insole -> smaller displacement
    assert np.all(np.diff(umax, axis=1) < 0) and np.all(np.diff(umax, axis=0) < 0), umax
    assert np.all(area > 1000)
    # the base combination equals the plain case run
    base = json.loads((out / "runs" / "run_004" / "solve" / "summary.json").read_text())
    assert base["load"]["ground_reaction_N"] == 350.0
    assert t["peak_pressure_kPa"][4] == pytest.approx(
        base["pressure"]["peak_pressure_kPa"], rel=1e-9
    )


@pytest.mark.heavy
def test_rerun_skips_done_runs(sweep_3x3, tmp_path):
    sw, out, _ = sweep_3x3
    r = subprocess.run(
        [sys.executable, "-m", "biofoot.cli.main", "sweep", str(sw.path), "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "9 of 9 runs ok (9 already done)" in r.stdout
    assert json.loads((out / "sweep.json").read_text())["skipped_done"] == 9


@pytest.mark.heavy
def test_bad_run_reported_and_load_only_runs_share_a_factorisation(sweep_3x3, tmp_path):
    import shutil

    sw, out3, _ = sweep_3x3
    (tmp_path / "bad.toml").write_text(
        f"""[sweep]
name = "bad"
case = "{sw.case}"
[[parameter]]
name = "ground_reaction_N"
target = "stages.solve.ground_reaction_N"
values = [300.0, 400.0]
[[parameter]]
name = "soft_nu"
target = "materials.soft_tissue.nu"
values = [0.45, 0.5]
[outputs]
contact_force_N = "solve.pressure.contact_force_N"
"""
    )
    out = tmp_path / "out"
    shutil.copytree(out3 / "base", out / "base", symlinks=True)
    s = run_sweep(read_sweep(tmp_path / "bad.toml"), out, workers=2)
    assert s["ok"] == 2 and len(s["failed"]) == 2
    assert {f["values"]["soft_nu"] for f in s["failed"]} == {0.5}
    assert all("nu" in f["error"] and "0.5" in f["error"] for f in s["failed"])
    for run in ("run_000", "run_002"):  # nu 0.45 at 300 and 400 N, solved together
        rec = json.loads((out / "runs" / run / "run.json").read_text())
        assert rec["status"] == "ok"
        solve = json.loads((out / "runs" / run / "solve" / "summary.json").read_text())
        assert solve["solver"]["name"] in ("pardiso", "superlu")
        force = rec["outputs"]["contact_force_N"]
        assert force == pytest.approx(rec["values"]["ground_reaction_N"])


def test_sweep_file_errors(tmp_path):
    assert "ground_reaction_N" in LOAD_ONLY
    case = tmp_path / "c.toml"
    case.write_text('[case]\nname = "c"\n')
    bad = {
        "design 'lhs' needs 'min' and 'max'": 'design = "lhs"\n[[parameter]]\nname = "a"\n'
        'target = "stages.solve.ground_reaction_N"\nvalues = [1.0]\n',
        "expected 'materials.<material>.<key>'": '[[parameter]]\nname = "a"\ntarget = "x.y"\n'
        "values = [1]\n",
        "unknown key": '[[parameter]]\nname = "a"\ntarget = "materials.bone.E"\n'
        "values = [1]\nvalue = 3\n",
    }
    for msg, body in bad.items():
        head, _, rest = body.partition("[[parameter]]")
        p = tmp_path / "s.toml"
        p.write_text(f'[sweep]\ncase = "c.toml"\n{head}[[parameter]]{rest}')
        with pytest.raises(ConfigError, match=msg):
            read_sweep(p)
    p.write_text(
        '[sweep]\ncase = "c.toml"\ndesign = "lhs"\nsamples = 5\n[[parameter]]\nname = "a"\n'
        'target = "stages.solve.ground_reaction_N"\nmin = 100.0\nmax = 600.0\n'
    )
    runs = read_sweep(p).runs()
    v = np.sort([r.values["a"] for r in runs])
    # one sample in each fifth of the range (Latin hypercube)
    assert np.array_equal(np.floor((v - 100) / 100), np.arange(5))


def _stage_a(ctx, opt):
    seed = opt.number("seed", 0, integer=True)
    (ctx.work / "data.txt").write_text(f"seed {seed}\n")
    return {"seed": seed}


def _stage_b(ctx, opt):
    text = (ctx.upstream["a"] / "data.txt").read_text()
    (ctx.work / "b.txt").write_text(text.upper())
    return {}


def test_a_run_re_running_a_linked_base_stage_never_touches_the_base(tmp_path):
    """A run folder links the sweep's base stages; re-running one of them in the run (other
    options, or --force) writes the run's own folder and leaves the shared base as it was."""
    from biofoot.pipeline.runner import run_case
    from biofoot.sweep.engine import _link_base

    reg = {"a": _stage_a, "b": _stage_b}
    case = tmp_path / "c.toml"
    case.write_text('[case]\nname = "c"\nstages = ["a", "b"]\n')
    base = tmp_path / "out" / "base"
    run_case(case, base, stages=reg, until="a")
    before = {p.name: p.read_bytes() for p in (base / "a").iterdir()}
    for i, (ov, force) in enumerate([({"a": {"seed": 1}}, False), (None, True)]):
        run = tmp_path / "out" / "runs" / f"run_{i:03d}"
        run.mkdir(parents=True)
        _link_base(run, base, ["a"])
        run_case(case, run, stages=reg, overrides=ov, force=force)
        assert {p.name: p.read_bytes() for p in (base / "a").iterdir()} == before
        assert not (run / "a").is_symlink() and (run / "a" / "stage.json").is_file()
        seed = 1 if ov else 0
        assert (run / "a" / "data.txt").read_text() == f"seed {seed}\n"
        assert (run / "b" / "b.txt").read_text() == f"SEED {seed}\n"
    # an up-to-date linked stage is reused through the link
    run = tmp_path / "out" / "runs" / "run_009"
    run.mkdir()
    _link_base(run, base, ["a"])
    run_case(case, run, stages=reg)
    assert (run / "a").is_symlink() and (run / "b" / "b.txt").read_text() == "SEED 0\n"


def test_small_sweep_on_a_local_cluster_links_the_base_and_skips_when_re_run(tmp_path):
    """A 2 x 1 grid on two Dask workers over the cheap stages (phantom CT at 3 mm, read,
    truth segmentation): the base stages run once and are linked into ordinary run folders,
    the table holds each run's own summary value, and a re-run skips both runs."""
    import pyarrow.parquet as pq

    case = tmp_path / "c.toml"
    case.write_text(
        '[case]\nname = "c"\nstages = ["ct", "read", "segment"]\n'
        '[stages.ct]\nsource = "phantom"\nspacing = 3.0\n[stages.segment]\nmethod = "truth"\n'
    )
    (tmp_path / "s.toml").write_text(
        '[sweep]\ncase = "c.toml"\n[[parameter]]\nname = "skin_faces"\n'
        'target = "stages.segment.skin_faces"\nvalues = [2000, 4000]\n[[parameter]]\n'
        'name = "gap"\ntarget = "stages.segment.joint_gap_voxels"\nvalues = [1]\n'
        '[outputs]\nbones = "ct.n_bones"\n'
    )
    sw = read_sweep(tmp_path / "s.toml")
    out = tmp_path / "out"
    s = run_sweep(sw, out, workers=2)
    assert s["ok"] == 2 and not s["failed"] and s["cluster"]["local_workers"] == 2, s
    t = pq.read_table(out / "table.parquet").to_pydict()
    assert t["run"] == ["run_000", "run_001"] and t["skin_faces"] == [2000, 4000]
    assert t["bones"] == [14, 14]
    for r in t["run"]:
        run = out / "runs" / r
        for st in ("ct", "read"):
            assert (run / st).is_symlink() and (run / st).resolve() == (out / "base" / st)
        assert (run / "segment" / "skin.stl").is_file() and not (run / "segment").is_symlink()
    faces = [
        len(__import__("trimesh").load(out / "runs" / r / "segment" / "skin.stl").faces)
        for r in t["run"]
    ]
    assert faces[0] < faces[1], faces  # each run has its own option
    again = run_sweep(sw, out, workers=2)
    assert again["skipped_done"] == 2 and again["ok"] == 2


@pytest.mark.heavy
def test_load_only_sweep_solves_its_runs_with_one_factorisation(small_foot, tmp_path):
    """Two runs differing only in the ground reaction: one task, one factorisation (the solve
    reports the direct solver, not the case's p-multigrid CG), each an ordinary case folder
    whose contact force balances its own load (benchmarks/sweep_load_cases.py times ten)."""
    import shutil

    (tmp_path / "s.toml").write_text(
        f'[sweep]\ncase = "{Path(__file__).parent / "data" / "small_foot.toml"}"\n'
        "[[parameter]]\n"
        'name = "ground_reaction_N"\ntarget = "stages.solve.ground_reaction_N"\n'
        'values = [300.0, 450.0]\n[outputs]\nforce = "solve.pressure.contact_force_N"\n'
    )
    out = tmp_path / "out"
    for st in ("ct", "read", "segment", "mesh"):
        shutil.copytree(small_foot / st, out / "base" / st)
    shutil.copy2(small_foot / ".biofoot-output.json", out / "base")
    s = run_sweep(read_sweep(tmp_path / "s.toml"), out, workers=1)
    assert s["ok"] == 2, s["failed"]
    for run, load in (("run_000", 300.0), ("run_001", 450.0)):
        rec = json.loads((out / "runs" / run / "run.json").read_text())
        solve = json.loads((out / "runs" / run / "solve" / "summary.json").read_text())
        assert solve["solver"]["name"] in ("pardiso", "superlu")
        assert (out / "runs" / run / "solve" / "result.vtu").is_file()
        assert rec["outputs"]["force"] == pytest.approx(load, rel=1e-6)

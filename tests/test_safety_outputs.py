"""Outputs are never destroyed, caches see content, temp folders never stay (issue 18)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from biofoot.cli.main import main
from biofoot.errors import ConfigError, InputError
from biofoot.io.outdir import MARKER, TMP_PREFIX, check_out_dir, owned_dir

ROOT = Path(__file__).resolve().parents[1]
FE_BLOCK = ROOT / "cases" / "fe_block.toml"


def _unrelated(folder: Path) -> dict[str, bytes]:
    folder.mkdir(parents=True, exist_ok=True)
    files = {"notes.txt": b"my notes\n", "sub/data.bin": bytes(range(256))}
    for name, data in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    return files


def _survived(folder: Path, files: dict[str, bytes]) -> None:
    for name, data in files.items():
        assert (folder / name).read_bytes() == data, name


def _no_temp(folder: Path) -> None:
    left = [p for p in folder.rglob("*") if p.name.startswith((TMP_PREFIX, "."))]
    assert [p for p in left if p.name != MARKER] == []


def _commands(tmp: Path, out: Path) -> dict[str, list[str]]:
    stl = tmp / "in" / "talus.stl"
    return {
        "phantom": ["phantom", str(out)],
        "segment": ["segment", str(tmp / "in"), "--out", str(out)],
        "rebuild": ["rebuild", str(stl), "--out", str(out)],
        "capsules": ["capsules", str(tmp / "in"), "--out", str(out)],
        "model": ["model", str(tmp / "in"), "--out", str(out)],
        "solve": ["solve", str(FE_BLOCK), "--out", str(out)],
        "run": ["run", str(FE_BLOCK.with_name("demo.toml")), "--out", str(out)],
        "scan fpp": [
            "scan",
            "fpp",
            str(ROOT / "examples/scans/opencv_slmono.toml"),
            "--out",
            str(out),
        ],
        "scan patterns": ["scan", "patterns", str(out), "--size", "8", "4"],
        "scan silhouette": [
            "scan",
            "silhouette",
            str(ROOT / "examples/scans/middlebury_dino.toml"),
            "--out",
            str(out),
        ],
        "scan stereo": ["scan", "stereo", str(tmp / "in" / "stereo.toml"), "--out", str(out)],
        "scan mirrors": ["scan", "mirrors", str(tmp / "in" / "mirrors.toml"), "--out", str(out)],
        "scan laser": ["scan", "laser", str(tmp / "in" / "laser.toml"), "--out", str(out)],
        "scan compare": ["scan", "compare", str(stl), str(stl), "--out", str(out)],
        "fit measure": ["fit", "measure", str(stl), "--out", str(out)],
        "fit": ["fit", str(stl), str(stl), "--out", str(out)],
        "validate": ["validate", str(tmp / "in"), "--out", str(out)],
        "sweep": ["sweep", str(ROOT / "cases/demo_sweep.toml"), "--out", str(out)],
    }


def test_every_command_refuses_a_folder_of_unrelated_files(tmp_path, capsys):
    """Every command's --out at a folder holding other files: refused, the files survive."""
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "talus.stl").write_bytes(b"solid x\nendsolid x\n")
    out = tmp_path / "out"
    files = _unrelated(out)
    for name, argv in _commands(tmp_path, out).items():
        assert main(argv) == 1, name
        err = capsys.readouterr().err
        assert "not write" in err and "--force" in err, (name, err)
        _survived(out, files)
        assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "sub"], name


def test_every_command_refuses_a_file_as_out(tmp_path, capsys):
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "talus.stl").write_bytes(b"solid x\nendsolid x\n")
    out = tmp_path / "result"
    out.write_bytes(b"precious")
    for name, argv in _commands(tmp_path, out).items():
        assert main(argv) == 1, name
        assert "is not a folder" in capsys.readouterr().err, name
        assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "result"]  # no .result.old-*


def test_export_refuses_a_folder_or_a_foreign_file(tmp_path, capsys):
    """``export --out`` names a deck file: a folder, or a file biofoot did not export, is
    refused before the model is read; the file survives."""
    (tmp_path / "deck").mkdir()
    assert main(["export", str(FE_BLOCK), "--format", "inp", "--out", str(tmp_path / "deck")]) == 1
    assert "is a folder" in capsys.readouterr().err
    foreign = tmp_path / "notes.inp"
    foreign.write_bytes(b"precious")
    assert main(["export", str(FE_BLOCK), "--format", "inp", "--out", str(foreign)]) == 1
    assert "not a biofoot export" in capsys.readouterr().err
    assert foreign.read_bytes() == b"precious"


def _tiny_block(tmp: Path) -> Path:
    text = FE_BLOCK.read_text().replace("divisions = [8, 8, 8]", "divisions = [3, 3, 3]")
    text = text.replace('name = "auto"', 'name = "direct"').replace(
        "../models", str(ROOT / "models")
    )
    (tmp / "tiny.toml").write_text(text)
    return tmp / "tiny.toml"


def test_solve_force_replaces_only_its_files(tmp_path):
    out = tmp_path / "out"
    files = _unrelated(out)
    case = _tiny_block(tmp_path)
    assert main(["solve", str(case), "--out", str(out), "--force", "-q"]) == 0
    _survived(out, files)
    assert (out / "result.vtu").is_file() and (out / "summary.json").is_file()
    assert json.loads((out / MARKER).read_text())["command"] == "solve"
    # a second solve needs no --force (its own output) and the unrelated files still survive
    assert main(["solve", str(case), "--out", str(out), "-q"]) == 0
    _survived(out, files)
    _no_temp(out)


def test_solve_default_out_does_not_wipe_a_pipeline_stage(tmp_path, monkeypatch):
    """``solve out/demo/solve/fe_case.toml`` used to default to that folder and wipe it."""
    monkeypatch.chdir(tmp_path)
    stage = tmp_path / "out" / "fe_block" / "solve"
    stage.mkdir(parents=True)
    (stage / "stage.json").write_text('{"stage": "solve", "key": "k"}')
    (stage / "pressure.npz").write_bytes(b"records")
    case = stage / "fe_case.toml"
    case.write_text(FE_BLOCK.read_text().replace("../models", str(ROOT / "models")))
    with pytest.raises(InputError, match="biofoot did not write"):
        from biofoot.fem import run_case

        run_case(case)
    assert (stage / "pressure.npz").read_bytes() == b"records"


def test_owned_dir_policy(tmp_path):
    out = tmp_path / "o"
    files = _unrelated(out)
    with pytest.raises(InputError):
        check_out_dir(out, "segment")
    with owned_dir(out, "segment", force=True) as tmp:
        (tmp / "a.stl").write_text("a")
        (tmp / "b.stl").write_text("b")
    with owned_dir(out, "segment", stale="remove") as tmp:  # its own output: no --force
        (tmp / "a.stl").write_text("a2")
    assert (out / "a.stl").read_text() == "a2" and not (out / "b.stl").exists()  # no stale mix
    with owned_dir(out, "segment", stale="keep") as tmp:
        (tmp / "c.stl").write_text("c")
    assert (out / "a.stl").exists() and (out / "c.stl").exists()
    _survived(out, files)
    # a failure moves nothing and leaves no temp folder
    with pytest.raises(RuntimeError), owned_dir(out, "segment") as tmp:
        (tmp / "a.stl").write_text("broken")
        raise RuntimeError("stage failed")
    assert (out / "a.stl").read_text() == "a2"
    _no_temp(out)
    # a new folder that a failed run created is removed again
    new = tmp_path / "new"
    with pytest.raises(RuntimeError), owned_dir(new, "segment"):
        raise RuntimeError("x")
    assert not new.exists()


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077])
def test_outputs_honour_the_umask(tmp_path, mask):
    from biofoot.io.atomic import atomic_dir, write_text

    old = os.umask(mask)
    try:
        write_text(tmp_path / "f.txt", "x")
        with owned_dir(tmp_path / "o", "t") as tmp:
            (tmp / "sub").mkdir()
            (tmp / "sub" / "g.txt").write_text("y")
        with atomic_dir(tmp_path / "d") as tmp:
            (tmp / "h.txt").write_text("z")
    finally:
        os.umask(old)
    for p, full in [
        (tmp_path / "f.txt", 0o666),
        (tmp_path / "o" / "sub", 0o777),
        (tmp_path / "o" / "sub" / "g.txt", 0o666),
        (tmp_path / "d", 0o777),
    ]:
        assert stat.S_IMODE(p.stat().st_mode) == full & ~mask, p


def test_atomic_dir_failed_commit_leaves_no_temp(tmp_path):
    """The commit itself failing (a folder where the output goes) leaves no temp folder."""
    from biofoot.io.atomic import atomic_dir

    target = tmp_path / "t"
    target.write_text("a file")
    with pytest.raises(InputError, match="not a folder"), atomic_dir(target):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t"]


def test_rebuild_failure_keeps_earlier_records(tmp_path):
    """A failing rebuild into a folder with results merges, never truncates deviation.json."""
    out = tmp_path / "out"
    out.mkdir()
    earlier = {"talus": {"within_0.3mm": 0.998, "files": {"step": "talus.step"}}}
    (out / "deviation.json").write_text(json.dumps({"bones": earlier}))
    (out / MARKER).write_text(json.dumps({"command": "rebuild", "files": ["deviation.json"]}))
    flat = tmp_path / "calcaneus.stl"
    import trimesh

    box = trimesh.creation.box((40.0, 30.0, 10.0))
    v = box.vertices.copy()
    v[:, 2] = 0.0  # a flat STL: zero volume
    trimesh.Trimesh(v, box.faces, process=False).export(flat)
    assert main(["rebuild", str(flat), "--out", str(out), "-q"]) == 1
    rec = json.loads((out / "deviation.json").read_text())["bones"]
    assert rec["talus"] == earlier["talus"]
    assert "flat" in rec["calcaneus"]["error"] and "no volume" in rec["calcaneus"]["error"]
    _no_temp(out)


def test_case_name_cannot_leave_the_output_root(tmp_path, monkeypatch):
    from biofoot.pipeline.runner import run_case

    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text('[case]\nname = "../../escape"\nstages = ["ct"]\n')
    with pytest.raises(ConfigError, match="plain name"):
        run_case(tmp_path / "c.toml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]
    fe = tmp_path / "fe.toml"
    fe.write_text(FE_BLOCK.read_text().replace('name = "fe_block"', 'name = "../x"'))
    from biofoot.fem.case import read_case

    with pytest.raises(ConfigError, match="plain name"):
        read_case(fe)


def _material_stage(ctx, opt):
    """A stage whose result is the E it reads from a material file (real material parser)."""
    from biofoot.fem.materials import load_material_set

    mats = load_material_set(opt.path("materials", must_exist=True))
    (ctx.work / "E.txt").write_text(str(mats["soft_tissue"].E))
    return {"E": mats["soft_tissue"].E}


def test_editing_a_referenced_material_file_reruns_the_stage(tmp_path):
    from biofoot.pipeline.runner import run_case

    mat = tmp_path / "mat.toml"
    mat.write_text("[materials.soft_tissue]\nE = 0.45\nnu = 0.45\n")
    case = tmp_path / "c.toml"
    case.write_text('[case]\nname = "m"\n[stages.solve]\nmaterials = "mat.toml"\n')
    reg = {"solve": _material_stage}
    out = tmp_path / "out"
    assert run_case(case, out, stages=reg)["solve"]["E"] == 0.45
    t0 = (out / "solve" / "stage.json").stat().st_mtime_ns
    assert run_case(case, out, stages=reg)["solve"]["E"] == 0.45  # reused
    assert (out / "solve" / "stage.json").stat().st_mtime_ns == t0
    mat.write_text("[materials.soft_tissue]\nE = 0.045\nnu = 0.45\n")  # same path, new content
    assert run_case(case, out, stages=reg)["solve"]["E"] == 0.045
    assert (out / "solve" / "E.txt").read_text() == "0.045"


def test_changed_dicom_files_at_the_same_path_rerun_the_ct_stage(tmp_path):
    from biofoot.imaging.dicom import write_ct
    from biofoot.imaging.volume import Volume
    from biofoot.pipeline.runner import run_case

    aff = np.array([[0, 0, 0.8, 0], [0, 0.8, 0, 0], [1.5, 0, 0, 0], [0, 0, 0, 1.0]])
    ct = tmp_path / "ct"
    write_ct(Volume(np.full((3, 8, 8), 100, np.int16), (1.5, 0.8, 0.8), aff), ct, uid_seed="a")
    case = tmp_path / "c.toml"
    case.write_text(
        '[case]\nname = "d"\nstages = ["ct", "read"]\n[stages.ct]\nsource = "dicom"\npath = "ct"\n'
    )
    out = tmp_path / "out"
    assert run_case(case, out)["read"]["hu_max"] == 100
    write_ct(Volume(np.full((3, 8, 8), 700, np.int16), (1.5, 0.8, 0.8), aff), ct, uid_seed="a")
    assert run_case(case, out)["read"]["hu_max"] == 700


def test_option_errors_come_before_the_first_stage(tmp_path):
    """An unknown key or an absurd value in a late stage is reported before any stage runs."""
    from biofoot.pipeline.runner import run_case

    out = tmp_path / "out"
    base = '[case]\nname = "e"\n[stages.ct]\nspacing = 2.0\n'
    for extra, match in [
        ("[stages.solve]\nground_reaction = 350\n", r"\[stages\.solve\]: unknown key.*ground"),
        ("[stages.mesh]\ninsole_thickness = 999999999\n", r"insole_thickness' must be in \(0"),
        ("[stages.solve]\nmaterials = 'nowhere.toml'\n", r"nowhere\.toml does not exist"),
    ]:
        (tmp_path / "c.toml").write_text(base + extra)
        with pytest.raises(ConfigError, match=match):
            run_case(tmp_path / "c.toml", out)
        assert not out.exists()


def test_plausible_range_warns(caplog):
    from biofoot.guards import check_params
    from biofoot.pipeline.stages.mesh import PARAMS

    check_params({"insole_thickness": 60.0}, PARAMS, "c.toml [stages.mesh]")
    assert "plausible range 1..50 mm" in caplog.text


def test_fe_box_too_big_is_refused_with_its_estimate(tmp_path):
    from biofoot.fem import run_case

    case = tmp_path / "big.toml"
    text = FE_BLOCK.read_text().replace("divisions = [8, 8, 8]", "divisions = [400, 400, 400]")
    case.write_text(text.replace("../models", str(ROOT / "models")))
    with pytest.raises(InputError, match=r"needs about \d+.* GB of memory \(estimate\)"):
        run_case(case, tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_random_bytes_case_and_manifest_are_clean_errors(tmp_path):
    junk = bytes(np.random.default_rng(3).integers(0, 256, 400, dtype=np.uint8))
    (tmp_path / "c.toml").write_bytes(junk)
    from biofoot.config import load_toml

    with pytest.raises(ConfigError, match="not a TOML text file"):
        load_toml(tmp_path / "c.toml")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "biofoot.cli.main",
            "scan",
            "fpp",
            str(tmp_path / "c.toml"),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert r.returncode == 1 and "not a TOML text file" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_random_bytes_vtu_is_a_clean_error(tmp_path):
    from biofoot.fem.mesh import load_mesh

    p = tmp_path / "m.vtu"
    p.write_bytes(b"<VTKFile" + bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"m\.vtu"):
        load_mesh(p)

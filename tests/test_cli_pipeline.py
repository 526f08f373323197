"""The biofoot command line and the case pipeline (stages, reuse, failures)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from biofoot import __version__
from biofoot.cli.main import _commands, build_parser, main
from biofoot.errors import ConfigError
from biofoot.pipeline.runner import run_case


def test_version_and_help_for_every_subcommand(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert __version__ in capsys.readouterr().out
    for name in _commands():
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "-v, --verbose" in capsys.readouterr().out


def test_console_script_error_is_one_line_without_traceback(tmp_path):
    exe = [sys.executable, "-m", "biofoot.cli.main"]
    r = subprocess.run([*exe, "info", str(tmp_path / "nope")], capture_output=True, text=True)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [
        f"biofoot info: error: {tmp_path / 'nope'}: no such file or folder"
    ]
    r = subprocess.run([*exe, "-v", "info", str(tmp_path / "nope")], capture_output=True, text=True)
    assert r.returncode == 1 and "Traceback" in r.stderr


@pytest.mark.realdata
def test_info_on_vhf(vhf_dir, capsys):
    assert main(["-q", "info", str(vhf_dir)]) == 0
    out = capsys.readouterr().out
    assert "200 x 512 x 512" in out and "-1024 .. 1747" in out and "z 0.0..199.0" in out


def test_phantom_command_writes_dicom_and_truth(tmp_path, capsys):
    assert main(["-q", "phantom", str(tmp_path / "ph"), "--spacing", "2"]) == 0
    truth = json.loads((tmp_path / "ph" / "truth.json").read_text())
    assert len(truth["bones"]) == 14
    assert main(["-q", "info", str(tmp_path / "ph" / "dicom"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["spacing_mm"] == [2.0, 2.0, 2.0]


def _case(tmp_path, body: str):
    p = tmp_path / "case.toml"
    p.write_text(body)
    return p


def test_demo_case_runs_then_reuses_stages(tmp_path, caplog):
    import logging

    caplog.set_level(logging.INFO)
    case = _case(
        tmp_path, '[case]\nname = "t"\nstages = ["ct", "read"]\n[stages.ct]\nspacing = 2.0\n'
    )
    out = tmp_path / "out"
    res = run_case(case, out)
    assert res["read"]["shape"] == [87, 131, 56]
    assert (out / "read" / "slices.png").stat().st_size > 10_000
    assert (out / "case.toml").read_text() == case.read_text()
    mtime = (out / "ct" / "stage.json").stat().st_mtime_ns
    caplog.clear()
    run_case(case, out)
    assert (out / "ct" / "stage.json").stat().st_mtime_ns == mtime
    assert "up to date" in caplog.text
    run_case(case, out, overrides={"ct": {"seed": 3}})  # changed option: re-run
    assert (out / "ct" / "stage.json").stat().st_mtime_ns != mtime


def test_other_code_reruns_a_stage(tmp_path, monkeypatch):
    """A stage made by other biofoot code (same version number) is run again, not reused."""
    from biofoot.pipeline import runner

    case = _case(tmp_path, '[case]\nname = "t"\nstages = ["ct"]\n[stages.ct]\nspacing = 2.0\n')
    out = tmp_path / "out"
    run_case(case, out)
    key = json.loads((out / "ct" / "stage.json").read_text())["key"]
    assert len(runner.code_fingerprint()) == 40
    monkeypatch.setattr(runner, "code_fingerprint", lambda: "0" * 40)
    run_case(case, out)
    assert json.loads((out / "ct" / "stage.json").read_text())["key"] != key


def test_failed_stage_leaves_earlier_outputs_intact(tmp_path):
    case = _case(
        tmp_path, '[case]\nname = "t"\nstages = ["ct", "read"]\n[stages.ct]\nspacing = 2.0\n'
    )
    out = tmp_path / "out"
    run_case(case, out)
    before = (out / "read" / "summary.json").read_text()

    def broken(ctx, opt):
        (ctx.work / "partial.txt").write_text("x")
        raise RuntimeError("disk on fire")

    from biofoot.pipeline.stages import STAGES

    reg = dict(STAGES, read=broken)
    with pytest.raises(RuntimeError, match="disk on fire") as e:  # a bug stays a bug
        run_case(case, out, stages=reg, force=True)
    assert e.value.__notes__ == ["in stage 'read'"]
    assert (out / "read" / "summary.json").read_text() == before
    assert not (out / "read" / "partial.txt").exists()


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ('[case]\nname = "t"\ncolour = 1\n', r"\[case\]: unknown key\(s\) 'colour'"),
        ('[case]\nname = "t"\nstages = ["ct", "mesh2"]\n', r"unknown stage\(s\) mesh2"),
        ('[case]\nname = "t"\n[stages.ct]\nsede = 1\n', r"\[stages\.ct\]: unknown key\(s\) 'sede'"),
        (
            '[case]\nname = "t"\n[stages.ct]\nsource = "dicom"\npath = "nowhere"\n',
            r"key 'path'.*nowhere does not exist",
        ),
        ('[case]\nname = "t"\n[stages.ct]\nspacing = 9\n', r"'spacing' must be in 0\.2\.\.3 mm"),
        (  # refused before the first stage (it used to stop at the mesh stage, minutes in)
            '[case]\nname = "t"\n[stages.mesh]\nsupport = "contact"\ncontact_depth = 6.0\n',
            r"\[stages\.mesh\]: contact_depth applies to support = .bonded. only",
        ),
    ],
)
def test_bad_case_files(tmp_path, body, match):
    with pytest.raises(ConfigError, match=match):
        run_case(_case(tmp_path, body), tmp_path / "out")


def test_cli_set_override_parsing():
    from biofoot.cli.commands.run import parse_set

    assert parse_set(["ct.seed=3", "ct.path=/data/ct", "ct.spacing=0.5"]) == {
        "ct": {"seed": 3, "path": "/data/ct", "spacing": 0.5}
    }
    with pytest.raises(ConfigError, match=r"expected STAGE\.KEY=VALUE"):
        parse_set(["seed=3"])
    assert build_parser().parse_args(["run", "x.toml", "--set", "a.b=1"]).set == ["a.b=1"]

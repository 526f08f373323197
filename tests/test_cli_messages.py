"""The command line's contract: -v/-q and help everywhere, one exit code per kind of failure,
one-line messages that name CLI flags and final folders (never temp folders or Python API
spellings)."""

from __future__ import annotations

import argparse
import logging
import subprocess
import sys

import pytest

from biofoot.cli.main import EXIT_CODES, build_parser, main
from biofoot.errors import InputError


def _parsers(p: argparse.ArgumentParser, path=()):
    yield path, p
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _parsers(sub, (*path, name))


def test_every_subcommand_takes_v_and_q_and_every_option_has_help():
    for path, p in _parsers(build_parser()):
        opts = {s for a in p._actions for s in a.option_strings}
        assert {"-v", "-q", "--verbose", "--quiet"} <= opts, path
        for a in p._actions:
            if isinstance(a, argparse._HelpAction | argparse._SubParsersAction):
                continue
            assert a.help and a.help != argparse.SUPPRESS, (path, a.dest)


def test_exit_codes_are_distinct_and_documented(capsys):
    assert sorted(EXIT_CODES) == [0, 1, 2, 3, 130]
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "exit codes:" in out and "  3  internal error" in out


def test_exit_0_with_v_after_a_nested_subcommand(tmp_path, capsys):
    args = ["scan", "patterns", str(tmp_path), "-v", "--size", "32", "16", "--counts", "1"]
    assert main([*args, "--steps", "3"]) == 0
    assert len(list(tmp_path.glob("fringe_*.png"))) == 3


def test_exit_1_user_error_names_the_file(tmp_path, capsys):
    assert main(["-q", "info", str(tmp_path / "nope")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"biofoot info: error: {tmp_path / 'nope'}: no such file or folder"]


def test_exit_2_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["info", "--no-such-option", "x"])
    assert e.value.code == 2
    assert "unrecognized arguments: --no-such-option" in capsys.readouterr().err


def _one_stage_case(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text('[case]\nname = "t"\nstages = ["ct"]\n')
    return case


def test_exit_3_internal_error_inside_a_stage_stays_internal(tmp_path, monkeypatch, capsys):
    from biofoot.pipeline import stages

    def broken(ctx, opt):
        raise ModuleNotFoundError("No module named 'gmsh'")

    monkeypatch.setitem(stages.STAGES, "ct", broken)
    assert main(["-q", "run", str(_one_stage_case(tmp_path)), "--out", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "biofoot run: error: internal error: ModuleNotFoundError: No module named 'gmsh' "
        "(in stage 'ct') (run with -v for the traceback)"
    ]


def test_stage_errors_and_log_lines_name_the_final_folder(
    tmp_path, monkeypatch, capsys, bad_spellings
):
    from biofoot.pipeline import stages

    def failing(ctx, opt):
        logging.getLogger("biofoot.test").warning("wrote %s", ctx.work / "fe_case.toml")
        raise InputError(f"{ctx.work / 'fe_case.toml'}: key 'x' must be > 0")

    monkeypatch.setitem(stages.STAGES, "ct", failing)
    out = tmp_path / "o"
    assert main(["run", str(_one_stage_case(tmp_path)), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    final = out / "ct" / "fe_case.toml"
    assert f"biofoot run: warning: wrote {final}" in err
    assert f"biofoot run: error: {final}: key 'x' must be > 0" in err
    assert bad_spellings(err) == []


def test_python_warnings_are_one_line_in_the_error_format(tmp_path, monkeypatch, capsys):
    import warnings

    from biofoot.pipeline import stages

    def warns(ctx, opt):
        warnings.warn("extents 0.02 suggest metres (--units mm keeps them)", stacklevel=2)
        return {}

    monkeypatch.setitem(stages.STAGES, "ct", warns)
    assert main(["run", str(_one_stage_case(tmp_path)), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    warn = [ln for ln in err.splitlines() if "suggest metres" in ln]
    assert warn == ["biofoot run: warning: extents 0.02 suggest metres (--units mm keeps them)"]
    assert "warnings.warn" not in err and "UserWarning" not in err


@pytest.mark.parametrize(
    "argv",
    [
        ["info", "{tmp}/missing"],
        ["solve", "{tmp}/missing.toml"],
        ["scan", "fpp", "{tmp}/missing.toml", "--out", "{tmp}/o"],
        ["run", "{tmp}/missing.toml"],
    ],
)
def test_messages_name_no_temp_path_or_api_spelling(tmp_path, argv, capsys, bad_spellings):
    assert main(["-q", *(a.format(tmp=tmp_path) for a in argv)]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"biofoot {argv[0]}"), lines
    assert bad_spellings(lines[0]) == []


def test_console_script_error_is_one_line(tmp_path):
    cmd = [sys.executable, "-m", "biofoot.cli.main", "scan", "fpp", "-q", str(tmp_path / "m")]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 1
    assert r.stderr.startswith("biofoot scan fpp: error: ") and r.stderr.count("\n") == 1


def test_the_spelling_check_catches_what_the_issue_saw(bad_spellings):
    assert bad_spellings("x (pass allow_non_ct=True to read it anyway)")
    assert bad_spellings("choose one with series=<index or UID>")
    assert bad_spellings("/home/u/out/demo/.solve.srvm2esc/fe_case.toml: bad")
    assert not bad_spellings("choose one with --series INDEX|UID")

"""Shared fixtures: the real data in ../shared/data (skipped when absent) and the phantom."""

from __future__ import annotations

import logging
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
VHF = SHARED / "ct" / "vhf-feet"


#: The modules of a minute or more, run first so that the pytest-xdist workers of `make test`
#: (one module at a time each) do not end with one long module running alone.
SLOW_FIRST = (
    "test_sweep",
    "test_demo",
    "test_validate",
    "test_segment_phantom",
    "test_segment_realdata",
    "test_model_foot",
    "test_segment_errors",
    "test_segment_corpus",
    "test_segment_calibrate",
    "test_phantom",
    "test_geometry_rebuild",
    "test_fit",
)


def pytest_collection_modifyitems(session, config, items):
    """Put the slow modules first; the rest keep their order (a stable sort)."""
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.stem, len(rank)))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED


@pytest.fixture(scope="session")
def vhf_dir(shared_data: Path) -> Path:
    if not VHF.is_dir():
        pytest.skip("VHF feet CT not present")
    return VHF


@pytest.fixture(scope="session")
def phantom():
    from biofoot.imaging import make_phantom

    return make_phantom(seed=0)


@pytest.fixture(scope="session")
def phantom_dicom(phantom, tmp_path_factory) -> Path:
    from biofoot.imaging import write_ct

    out = tmp_path_factory.mktemp("phantom") / "dicom"
    write_ct(phantom.volume, out, uid_seed="test-phantom")
    return out


#: What no CLI message may contain: a temporary stage folder (``.solve.srvm2esc``), a tempfile
#: folder, or a Python keyword-argument spelling (``allow_non_ct=True``, ``series=<...>``).
BAD_MESSAGE = re.compile(
    r"/\.[A-Za-z0-9_]+\.[A-Za-z0-9_]{8}(/|\b)|/tmp/tmp[A-Za-z0-9_]{8}"
    r"|\b[a-z_]+=(True|False|<|'|\")"
)
#: Every error and warning line the CLI printed during the test session.
CLI_MESSAGES: list[str] = []


def _bad(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if BAD_MESSAGE.search(ln)]


@pytest.fixture(scope="session")
def bad_spellings():
    """The message check: lines of a text that name temp folders or Python API spellings."""
    return _bad


@pytest.fixture(scope="session", autouse=True)
def _record_cli_messages():
    """Record every error and warning line the CLI prints, for :func:`pytest_sessionfinish`."""
    import biofoot.cli.main as cli

    error, fmt = cli._error, cli._Formatter.format

    def record_error(command, text):
        CLI_MESSAGES.append(f"biofoot {command}: error: {text}")
        error(command, text)

    def record_format(self, record):
        out = fmt(self, record)
        if record.levelno >= logging.WARNING:
            CLI_MESSAGES.append(out)
        return out

    cli._error, cli._Formatter.format = record_error, record_format
    yield
    cli._error, cli._Formatter.format = error, fmt


WORKER_BAD: list[str] = []


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """pytest-xdist, on the controller: collect the bad CLI lines a worker found."""
    WORKER_BAD.extend(getattr(node, "workeroutput", {}).get("bad_cli_messages", []))


def pytest_sessionfinish(session, exitstatus):
    """Fail the run when any CLI message of the whole suite names a temp folder or a Python
    API spelling instead of a CLI flag (issue 19). Under pytest-xdist each worker hands its
    lines to the controller, which decides."""
    bad = [b for m in CLI_MESSAGES for b in _bad(m)]
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:
        workeroutput["bad_cli_messages"] = bad
        return
    bad += WORKER_BAD
    if bad:
        sys.stderr.write("\nCLI messages naming temp folders or API spellings:\n")
        sys.stderr.write("".join(f"  {b}\n" for b in bad))
        session.exitstatus = 1


@pytest.fixture(scope="session")
def small_foot(tmp_path_factory) -> Path:
    """The smallest solved foot case (tests/data/small_foot.toml), built once per session:
    phantom at 2 mm, truth labels, tiny mesh, standing on a soft insole."""
    from biofoot.pipeline.runner import run_case

    out = tmp_path_factory.mktemp("small_foot")
    run_case(ROOT / "tests" / "data" / "small_foot.toml", out)
    return out


@pytest.fixture(scope="session")
def sweep_3x3(small_foot, tmp_path_factory):
    """The 3 x 3 sweep (insole modulus x soft-tissue modulus) of the small foot on a
    LocalCluster with 2 workers; the base stages are taken from ``small_foot``."""
    import shutil

    from biofoot.sweep import read_sweep, run_sweep

    d = tmp_path_factory.mktemp("sweep")
    text = (ROOT / "cases" / "demo_sweep.toml").read_text()
    text = text.replace('case = "demo.toml"', f'case = "{ROOT / "tests/data/small_foot.toml"}"')
    (d / "sweep.toml").write_text(text)
    out = d / "out"
    for st in ("ct", "read", "segment", "mesh"):
        shutil.copytree(small_foot / st, out / "base" / st)
    shutil.copy2(small_foot / ".biofoot-output.json", out / "base")  # a run output: reusable
    sw = read_sweep(d / "sweep.toml")
    return sw, out, run_sweep(sw, out, workers=2)

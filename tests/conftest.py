"""Shared fixtures: the real data in ../shared/data (skipped when absent) and the phantom."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
VHF = SHARED / "ct" / "vhf-feet"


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
    sw = read_sweep(d / "sweep.toml")
    return sw, out, run_sweep(sw, out, workers=2)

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

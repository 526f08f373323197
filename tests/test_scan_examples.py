"""The scan examples run and compute their number."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_example_virtual_planes():
    worst = _load("scan_virtual_planes").main()
    assert worst <= 0.02  # mm, the thesis acceptance on the mean height error


@pytest.mark.realdata
def test_example_slmaster(shared_data):
    if not (shared_data / "fringe" / "slmaster-binocular").is_dir():
        pytest.skip("slmaster-binocular data not present")
    assert _load("scan_slmaster").main() <= 0.2

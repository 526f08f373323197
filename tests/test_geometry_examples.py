"""The rebuild example is a script, and the script is a test."""

from __future__ import annotations

import importlib.util
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_example_rebuild_phantom():
    spec = importlib.util.spec_from_file_location(
        "rebuild_phantom", EXAMPLES / "rebuild_phantom.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main() >= 0.97

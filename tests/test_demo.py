"""``make demo``'s case file end to end (phantom CT -> ... -> report), and a failing re-run.

The segmentation stage uses the phantom truth labels here (``segment.method = "truth"``) so the
test does not depend on the segmentation's speed; ``make demo`` itself runs the real one.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from biofoot.errors import InputError
from biofoot.pipeline.runner import run_case

DEMO = Path(__file__).resolve().parents[1] / "cases" / "demo.toml"


@pytest.mark.slow
def test_demo_case_runs_to_a_report_and_a_failed_rerun_keeps_it(tmp_path):
    out = tmp_path / "demo"
    res = run_case(DEMO, out, overrides={"segment": {"method": "truth"}})
    assert list(res) == ["ct", "read", "segment", "rebuild", "mesh", "solve", "report"]
    html = (out / "report" / "report.html").read_text()
    for png in (
        "plantar_pressure.png",
        "displacement_x.png",
        "displacement_z.png",
        "von_mises_bones.png",
    ):
        assert f"src='{png}'" in html
        assert (out / "report" / png).stat().st_size > 10_000
    s = json.loads((out / "report" / "summary.json").read_text())
    assert abs(s["pressure"]["contact_force_N"] - 350.0) < 0.005 * 350.0
    assert 50 <= s["pressure"]["peak_pressure_kPa"] <= 500
    assert re.search(r"stage segment: method .{1,6}truth", html)  # the fallback is reported
    before = (out / "solve" / "summary.json").read_text()
    with pytest.raises(InputError, match="mesh fails quality thresholds"):
        run_case(
            DEMO,
            out,
            overrides={"segment": {"method": "truth"}, "mesh": {"min_dihedral_deg": 59.0}},
        )
    assert (out / "solve" / "summary.json").read_text() == before
    assert (out / "segment" / "bones.json").is_file()

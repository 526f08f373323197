"""``make demo``'s case file end to end (phantom CT -> ... -> report), and a failing re-run.

The segmentation stage uses the phantom truth labels here (``segment.method = "truth"``) so the
test does not depend on the segmentation's speed, and the mesh is the "tiny" preset (the
demo's contact solve on the "coarse" mesh takes minutes; its figures are in docs/foot_model.md);
``make demo`` itself runs the real segmentation on the coarse mesh. The physics of the demo
case is the same: elastic bones, unilateral contact with a separate soft insole.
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
    fast = {"segment": {"method": "truth"}, "mesh": {"preset": "tiny"}}
    res = run_case(DEMO, out, overrides=fast)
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
    assert 50 <= s["pressure"]["peak_pressure_kPa"] <= 800
    # the demo stands in unilateral contact on elastic bones: the footprint is a result
    c = s["contact"]["plantar"]
    assert c["active_set_iterations"] >= 2  # the active set moved from its start and settled
    assert c["min_pressure_kPa"] >= -1.0  # no tensile contact pressure
    assert c["max_penetration_inactive_mm"] <= 0.05
    assert abs(c["normal_force_N"] - 350.0) <= 0.005 * 350.0  # contact forces = the load
    assert 15e2 <= c["area_mm2"] <= 150e2  # 15-150 cm^2: a standing foot on a soft insole
    assert s["solver"]["residual"] <= 1e-8
    assert s["pressure"]["footprint_islands"] >= 1
    assert re.search(r"stage segment: method .{1,6}truth", html)  # the fallback is reported
    # the stage's fe_case.toml reads from where it landed (its mesh path was once relative to
    # the stage's temporary folder, so `biofoot export out/demo/solve/fe_case.toml` failed)
    from biofoot import fem

    model = fem.build_model(fem.read_case(out / "solve" / "fe_case.toml"))
    assert model.mesh.n_elements == s["solver"]["elements"]
    before = (out / "solve" / "summary.json").read_text()
    with pytest.raises(InputError, match="mesh fails quality thresholds"):
        run_case(
            DEMO,
            out,
            overrides={**fast, "mesh": {"preset": "tiny", "min_dihedral_deg": 59.0}},
        )
    assert (out / "solve" / "summary.json").read_text() == before
    assert (out / "segment" / "bones.json").is_file()

"""``biofoot scan compare``: ICP recovers a known pose, the statistics and dimensions of a
noisy copy match the reference, a scaled copy shows its scale, and re-posed re-scans give
the repeatability."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from biofoot.cli.main import main
from biofoot.errors import InputError
from biofoot.scan import compare
from biofoot.scan.cloud import PointCloud, write_ply
from biofoot.scan.virtual.views import foot_solid

NOISE_MM = 0.2


def _scan(solid, seed, scale=1.0):
    """Surface samples of ``solid`` with normal noise, scaled, then re-posed."""
    import trimesh

    rng = np.random.default_rng(seed)
    p, _ = trimesh.sample.sample_surface(solid, 3000, seed=seed)
    p = p * scale + rng.normal(0, NOISE_MM, p.shape)
    R = Rotation.from_euler("xyz", rng.uniform(-8, 8, 3), degrees=True).as_matrix()
    return p @ R.T + rng.uniform(-20, 20, 3)


@pytest.fixture(scope="module")
def solid():
    return foot_solid(size=(250.0, 95.0, 70.0), subdivisions=4)


def test_noisy_copy_matches_reference(solid, tmp_path):
    ref = tmp_path / "ref.stl"
    solid.export(ref)
    write_ply(tmp_path / "copy.ply", PointCloud(_scan(solid, 1)))
    write_ply(tmp_path / "big.ply", PointCloud(_scan(solid, 2, scale=1.02)))
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "scan",
                "compare",
                str(ref),
                str(tmp_path / "copy.ply"),
                str(tmp_path / "big.ply"),
                "--out",
                str(out),
                "--rescans",
            ]
        )
        == 0
    )
    res = json.loads((out / "compare.json").read_text())
    lengths = [res["scans"][k]["length_mm"] for k in ("copy", "big")]
    assert abs(res["repeatability"]["length_mm"]["std"] - np.std(lengths, ddof=1)) < 1e-9
    assert "| re-scans |" in (out / "compare.md").read_text()
    r, big, dims = res["scans"]["copy"], res["scans"]["big"], res["reference_dimensions"]
    assert abs(r["mean_mm"]) < 0.05 and abs(r["std_mm"] - NOISE_MM) < 0.05
    assert r["within_0.5_mm_pct"] > 97 and r["within_2_mm_pct"] == 100
    assert abs(r["length_mm"] - dims["length_mm"]) < 1.0
    assert abs(r["ball_girth_mm"] - dims["ball_girth_mm"]) < 2.0
    assert abs(big["length_mm"] / dims["length_mm"] - 1.02) < 0.005
    assert big["mean_mm"] > 0.5  # a larger scan lies outside the reference
    for f in ("compare.md", "histogram.png", "copy_distance.png", "big_distance.png"):
        assert (out / f).is_file()


def test_repeatability_of_five_reposed_rescans(solid):
    smp = compare.reference_samples(solid, 50_000)
    rows = [compare.compare_one(_scan(solid, 10 + k), solid, samples=smp)[0] for k in range(5)]
    rep = compare.repeatability(rows)
    # length is an extent: 3000 noisy samples land within ~1 mm of the tips (thesis re-scans
    # of a real foot: 257.7 +/- 0.8 mm)
    assert rep["length_mm"]["std"] < 1.0 and abs(rep["length_mm"]["mean"] - 250.0) < 2.0
    assert rep["ball_girth_mm"]["std"] < 1.5 and rep["length_mm"]["n"] == 5
    # the comparison table in thesis form: mean +- std of each dimension over the re-scans
    dims = compare.dimensions(np.asarray(solid.vertices), compare.foot_frame(solid.vertices))
    text = compare.table(dims, {"virtual": rows[0]}, repeat={"virtual": rep})
    L = rep["length_mm"]
    assert f"| {L['mean']:.1f} ± {L['std']:.2f} |" in text and "re-scans" in text
    gap = dict(rows[0], ball_girth_mm=float("nan"))  # a scan without a ball section
    assert compare.repeatability([gap, gap])["ball_girth_mm"]["n"] == 0


def test_reference_without_faces_is_refused(tmp_path):
    write_ply(tmp_path / "pts.ply", PointCloud(np.random.default_rng(0).normal(size=(50, 3))))
    with pytest.raises(InputError, match=r"pts\.ply: the reference must be a mesh"):
        compare.run(tmp_path / "pts.ply", [tmp_path / "pts.ply"], tmp_path / "o")


def test_partial_cloud_girth_is_of_the_reference_section_or_none(solid):
    """A partial scan is cut at the reference's ball section, and a section that does not
    close around the foot (one side, the upper half) gives no girth, not a chord-closed arc."""
    import trimesh

    p, _ = trimesh.sample.sample_surface(solid, 20000, seed=3)
    frame = compare.foot_frame(np.asarray(solid.vertices))
    ref = compare.dimensions(np.asarray(solid.vertices), frame)
    q = (p - frame[0]) @ frame[1].T
    # the heel's 40 mm missing: the section at 0.7 of its own length would sit 12 mm forward
    toes = p[q[:, 0] > q[:, 0].min() + 40]
    own = compare.dimensions(toes, frame)
    at_ref = compare.dimensions(toes, frame, ball_at=ref["ball_at_mm"])
    assert abs(at_ref["ball_girth_mm"] - ref["ball_girth_mm"]) < 2.0, at_ref
    assert abs(own["ball_girth_mm"] - ref["ball_girth_mm"]) > 5.0, own
    for part in (p[q[:, 2] > 0], p[q[:, 1] > 0]):  # upper half, one side
        d = compare.dimensions(part, frame, ball_at=ref["ball_at_mm"])
        assert np.isnan(d["ball_girth_mm"]), d
    assert compare.section_gap_deg(q[np.abs(q[:, 0] - ref["ball_at_mm"]) < 1.5][:, 1:]) < 20

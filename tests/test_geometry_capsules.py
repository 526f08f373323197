"""Joint capsules between facing bone surfaces: an analytic two-sphere joint and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from biofoot.errors import InputError
from biofoot.geometry.capsules import capsule_between, inside_grid, joint_name, make_capsules

R, GAP, MAX_GAP = 10.0, 2.0, 3.0


def two_spheres():
    a = trimesh.creation.icosphere(subdivisions=5, radius=R).apply_translation((-R - GAP / 2, 0, 0))
    b = trimesh.creation.icosphere(subdivisions=5, radius=R).apply_translation((R + GAP / 2, 0, 0))
    return a, b


def exact_capsule_volume() -> float:
    """Outside both spheres with d_A + d_B <= MAX_GAP: a prolate ellipsoid (foci at the
    centres, |x - c_A| + |x - c_B| <= 2 R + MAX_GAP) minus the spheres; by slices along x."""
    a = R + MAX_GAP / 2
    c = R + GAP / 2
    b2 = a * a - c * c
    x = np.linspace(-a, a, 200_001)
    rho_e = b2 * (1 - x**2 / a**2)
    rho_s = np.maximum(R**2 - (np.abs(x) - c) ** 2, 0.0)
    return float(np.trapezoid(np.pi * np.maximum(rho_e - rho_s, 0.0), x))


@pytest.fixture(scope="module")
def sphere_capsule():
    a, b = two_spheres()
    return capsule_between(a, b, name="test", bones=("a", "b"), max_gap=MAX_GAP, pitch=0.25)


def test_capsule_volume_matches_the_analytic_region(sphere_capsule):
    # polygonal spheres lie slightly inside the true ones: a bias under 1 %
    exact = exact_capsule_volume()
    assert sphere_capsule.volume_mm3 == pytest.approx(exact, rel=0.02)
    assert sphere_capsule.mesh.is_watertight


def test_capsule_width_and_no_overlap(sphere_capsule):
    t = sphere_capsule.thickness_mm
    assert t["min"] == pytest.approx(GAP, abs=0.05)
    assert t["max"] <= MAX_GAP + 0.05
    assert abs(sphere_capsule.overlap_mm3) < 1e-6
    assert sphere_capsule.contact_area_mm2["a"] > 10


def test_far_bones_have_no_capsule():
    a, b = two_spheres()
    b = b.copy().apply_translation((10.0, 0, 0))
    assert capsule_between(a, b, name="x", bones=("a", "b"), max_gap=3.0, pitch=0.5) is None


def test_wide_main_joint_is_filled_beyond_its_closest_approach():
    """Two 'bones' of a main joint 5 mm apart (wider than max_gap = 3): the capsule is filled
    to 3 mm beyond their 5 mm closest approach and still overlaps neither; a non-main pair
    that far apart gets none, and one farther than WIDE_GAP_MM neither."""
    from biofoot.geometry.capsules import WIDE_GAP_MM

    a, b = two_spheres()
    b5 = b.copy().apply_translation((3.0, 0, 0))  # 5 mm gap
    caps = make_capsules({"lateral_cuneiform": a, "metatarsal_3": b5}, max_gap=3.0, pitch=0.4)
    cap = caps["tarsometatarsal_3"]
    assert cap.max_gap_mm == pytest.approx(5.0 + 3.0, abs=0.05)
    assert cap.thickness_mm["min"] == pytest.approx(5.0, abs=0.2)
    assert abs(cap.overlap_mm3) < 1e-6 and cap.mesh.is_watertight
    assert make_capsules({"x": a, "y": b5}, joints="all", max_gap=3.0, pitch=0.4) == {}
    far = b.copy().apply_translation((WIDE_GAP_MM, 0, 0))
    assert make_capsules({"lateral_cuneiform": a, "metatarsal_3": far}, max_gap=3.0) == {}


def test_inside_grid_of_a_sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=5.0)
    ax = np.arange(-6, 6.01, 0.5)
    inside = inside_grid(s, [ax, ax, ax])
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1)
    r = np.linalg.norm(g, axis=-1)
    assert np.all(inside[r < 4.9]) and not np.any(inside[r > 5.01])


def test_joint_names_and_bad_options():
    assert joint_name("calcaneus", "talus") == "subtalar"
    assert joint_name("cuboid", "metatarsal_5") == "tarsometatarsal_5"
    assert joint_name("a", "b") == "a__b"
    with pytest.raises(InputError, match="joints must be"):
        make_capsules({}, joints="some")
    with pytest.raises(InputError, match="must be > 0"):
        make_capsules({}, max_gap=0)


def test_cli_capsules(tmp_path):
    from biofoot.cli.main import main

    a, b = two_spheres()
    bones = tmp_path / "bones"
    bones.mkdir()
    a.export(bones / "talus.stl")
    b.export(bones / "calcaneus.stl")
    out = tmp_path / "caps"
    assert main(["-q", "capsules", str(bones), "--out", str(out), "--pitch", "0.4"]) == 0
    rep = json.loads((out / "capsules.json").read_text())
    assert set(rep["capsules"]) == {"subtalar"}
    assert rep["capsules"]["subtalar"]["volume_mm3"] > 0
    assert trimesh.load(out / "subtalar.stl").is_watertight
    assert main(["-q", "capsules", str(tmp_path / "nothing"), "--out", str(out)]) != 0

"""FPP follow-ups: manifests that used to run and give silently wrong clouds are refused with
the key named; projector distortion is honoured by the procam triangulation."""

import numpy as np
import pytest

from biofoot.errors import ConfigError, InputError
from biofoot.scan.camera import Camera, intrinsics, look_at
from biofoot.scan.fpp.manifest import load_manifest
from biofoot.scan.fpp.pipeline import _check_principal, triangulate_distorted

BASE = """method = "procam"
[pattern]
projector_size = [1280, 800]
{pattern}
[images]
camera = "*.png"
[calibration]
file = "calibration.yml"
{keys}
"""


def _manifest(tmp_path, pattern="counts = [1, 8, 64]", keys=""):
    (tmp_path / "a.png").write_bytes(b"")
    p = tmp_path / "m.toml"
    p.write_text(BASE.format(pattern=pattern, keys=keys))
    return p


def test_misspelt_calibration_role_is_refused(tmp_path):
    p = _manifest(tmp_path, keys='keys = { proj_k = "P" }')
    with pytest.raises(ConfigError, match=r"\[calibration.keys\]: unknown role\(s\) 'proj_k'"):
        load_manifest(p)
    assert load_manifest(_manifest(tmp_path, keys='keys = { proj_K = "P" }')).keys


def test_gray_bits_that_cannot_encode_the_periods_are_refused(tmp_path):
    pat = 'counts = [64]\nunwrap = "complementary-gray"\ngray_bits = {}'
    with pytest.raises(ConfigError, match=r"gray_bits = 6 \(5 period bits.*encode 32 periods"):
        load_manifest(_manifest(tmp_path, pat.format(6)))
    assert load_manifest(_manifest(tmp_path, pat.format(7))).pattern.gray_bits == 7


def test_fine_to_coarse_order_names_the_key_and_order(tmp_path):
    with pytest.raises(ConfigError, match=r"key 'counts' must run coarse to fine"):
        load_manifest(_manifest(tmp_path, "counts = [64, 8, 1]"))
    with pytest.raises(ConfigError, match=r"key 'periods_px' must run coarse to fine"):
        load_manifest(_manifest(tmp_path, "periods_px = [20, 160, 1280]"))


def test_principal_point_outside_the_image_is_refused():
    cam = Camera(intrinsics(1280, 800, 40.0), (1280, 800))
    _check_principal(cam, (1280, 800), "cal.yml key 'proj_int'", "projector_size")
    with pytest.raises(InputError, match=r"cal.yml key 'proj_int': principal point \(639.5, "):
        _check_principal(cam, (600, 480), "cal.yml key 'proj_int'", "projector_size")


def test_projector_distortion_is_honoured():
    """Points seen through a distorting projector: triangulating the distorted column as a
    plane is off by millimetres at the field edge; the iteration recovers them."""
    from biofoot.scan.camera import triangulate_column

    cam = Camera(intrinsics(320, 240, 40.0), (320, 240))
    R, t = look_at((300.0, 0.0, 0.0), (0.0, 0.0, 1000.0), up=(0, -1, 0))
    proj = Camera(intrinsics(1280, 800, 40.0), (1280, 800), R, t, dist=(-0.15, 0.05, 0, 0, 0))
    rng = np.random.default_rng(0)
    X = np.column_stack(
        [rng.uniform(-250, 250, 200), rng.uniform(-150, 150, 200), rng.uniform(900, 1100, 200)]
    )
    uv, _ = cam.project(X)
    up, _ = proj.project(X)
    plain = triangulate_column(cam, proj, uv, up[:, 0])
    fixed = triangulate_distorted(cam, proj, uv, up[:, 0], "u")
    assert np.abs(plain - X).max() > 1.0
    assert np.abs(fixed - X).max() < 1e-3

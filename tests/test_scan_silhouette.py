"""Shape from silhouette: the Middlebury dino (published bounding box), a virtual ring
around a foot-sized solid (the hull contains the truth), and bad input."""

import json

import cv2
import numpy as np
import pytest

from biofoot.cli.main import main
from biofoot.errors import InputError
from biofoot.scan.silhouette import pipeline
from biofoot.scan.silhouette.exact import inside_silhouettes
from biofoot.scan.virtual import views

DINO_BBOX = np.array([[-0.061897, -0.018874, -0.057845], [0.010897, 0.068227, 0.015495]]) * 1000


@pytest.fixture(scope="module")
def dino(shared_data):
    from tests.conftest import ROOT

    if not (shared_data / "multiview" / "middlebury-dino").is_dir():
        pytest.skip("middlebury-dino not present")
    m = pipeline.load(ROOT / "examples/scans/middlebury_dino.toml")
    # the shipped example, at 2 mm instead of its 1 mm to keep the test short
    return m, *pipeline.reconstruct(m, voxel=2.0)


@pytest.mark.realdata
def test_dino_hull_matches_published_bbox(dino):
    m, masks, _, mesh, _ = dino
    # x and z within 1 mm of the published tight box (y: the ring of views leaves the
    # dino's feet outside several images, where nothing is carved)
    d = mesh.bounds - DINO_BBOX
    assert np.abs(d)[:, [0, 2]].max() <= 1.0, d
    assert mesh.is_watertight and len(m.views) == len(masks) == 16


@pytest.mark.realdata
def test_dino_hull_contains_every_bbox_point_inside_all_silhouettes(dino):
    """Points of the published box inside every silhouette (nearest pixel, views that see
    them) are inside the hull: its trilinear field is >= 0 up to a quarter voxel (the
    interpolant of a minimum of cones sags between samples at thin features)."""
    from scipy.ndimage import map_coordinates

    m, masks, hull, _, _ = dino
    axes = [np.linspace(*DINO_BBOX[:, i], 24) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = inside_silhouettes(m.views, masks, g)
    f = map_coordinates(hull.field, ((g[inside] - hull.origin) / hull.voxel).T, order=1)
    assert inside.sum() > 3000
    assert f.min() >= -hull.voxel / 4, np.sort(f)[:5]


@pytest.mark.realdata
def test_dino_example_as_shipped_contains_every_inside_point_within_1mm_of_the_box(dino):
    """Issue 15's acceptance on the example as shipped (``examples/scans/middlebury_dino.toml``:
    0.5 mm lattice, containment-exact 0.25 mm cells; ~30 s CPU): every point of a 60 000-point
    draw in the published box that is inside all silhouettes (nearest pixel, views that see
    it) is inside the watertight mesh, and the mesh's box is within 1 mm of the published one
    in x and z (measured +0.26..+0.88, -0.97..+0.28 mm; docs/scan.md)."""
    from biofoot.scan.silhouette.exact import contains

    m, masks, _, _, _ = dino
    _, hull, mesh, _ = pipeline.reconstruct(m)
    assert mesh.is_watertight and hull.voxel == 0.5
    g = DINO_BBOX[0] + np.random.default_rng(7).random((60000, 3)) * np.ptp(DINO_BBOX, 0)
    inside = inside_silhouettes(m.views, masks, g)
    assert inside.sum() > 10000
    out = ~contains(mesh, g[inside])
    assert not out.any(), g[inside][out][:5]
    d = mesh.bounds - DINO_BBOX
    assert np.abs(d)[:, [0, 2]].max() <= 1.0, d


def test_exact_voxel_must_divide_the_voxel_by_a_power_of_two(ring_data, tmp_path):
    from biofoot.errors import ConfigError

    folder = ring_data[2]
    text = (folder / "manifest.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("levels = 3", "levels = 3\nexact_voxel_mm = 1.1"))
    msg = r"\[hull\]: key 'exact_voxel_mm' must be > 0 mm with voxel_mm \(3.0\)"
    with pytest.raises(ConfigError, match=msg):
        pipeline.load(bad, root=folder)


def test_virtual_ring_exact_hull_contains_every_truth_vertex(ring_data):
    """Rendered silhouettes of a known solid: every point just inside it (its vertices
    pulled 3 % towards the centre) whose nearest pixel is in every silhouette (nearly all)
    is inside the exact hull, with no tolerance."""
    from biofoot.scan.silhouette.exact import contains

    solid, _, _, manifest = ring_data
    m = pipeline.load(manifest)
    masks, _, mesh, _ = pipeline.reconstruct(m, voxel=3.0, exact=1.5)
    assert mesh.is_watertight
    c = solid.vertices.mean(0)
    p = c + 0.97 * (solid.vertices - c)
    inside = inside_silhouettes(m.views, masks, p)
    assert inside.mean() > 0.9, inside.mean()
    assert contains(mesh, p[inside]).all()
    # never smaller than the solid; +17.7 % measured (1.5 mm cells on 150 x 200 px views)
    assert 0 <= mesh.volume / solid.volume - 1 < 0.20, mesh.volume / solid.volume


def _dino_root():
    from tests.conftest import SHARED

    return SHARED / "multiview" / "middlebury-dino"


@pytest.fixture(scope="module")
def ring_data(tmp_path_factory):
    solid = views.foot_solid(subdivisions=3)
    cams = views.ring(8, size=(200, 150), fov_deg=32.0)
    cams += views.ring(4, size=(200, 150), fov_deg=32.0, height=-250.0, start_deg=45.0)
    folder = tmp_path_factory.mktemp("ring")
    manifest = views.write_silhouette_dataset(folder, solid, cams, voxel=3.0)
    return solid, cams, folder, manifest


def test_virtual_ring_hull_contains_truth_volume_error(ring_data, tmp_path):
    import trimesh

    solid, _, _, manifest = ring_data
    assert main(["scan", "silhouette", str(manifest), "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    for f in ("points.ply", "mesh.ply", "mesh.stl", "views.png", "masks/view_00.png"):
        assert (tmp_path / f).is_file(), f
    hull = trimesh.load(tmp_path / "mesh.ply")
    # every vertex of the true solid is inside (or within half a voxel of) the hull
    d = trimesh.proximity.signed_distance(hull, solid.vertices)
    assert d.min() >= -1.5, d.min()
    err = s["volume_mm3"] / solid.volume - 1
    assert 0 <= err < 0.10, err  # a hull is never smaller; 12 views of a convex solid: tight


def test_view_with_no_silhouette_names_the_file(ring_data, tmp_path):
    folder = ring_data[2]
    import shutil

    dst = tmp_path / "d"
    shutil.copytree(folder, dst)
    cv2.imwrite(str(dst / "images" / "view_03.png"), np.zeros((150, 200), np.uint8))
    with pytest.raises(InputError, match=r"view_03\.png: no silhouette"):
        pipeline.run(dst / "manifest.toml", tmp_path / "out")


def test_calibration_for_another_image_size_names_the_file(ring_data, tmp_path):
    _, cams, folder, _ = ring_data
    import shutil

    dst = tmp_path / "d"
    shutil.copytree(folder, dst)
    from biofoot.scan.camera import Camera

    c = cams[5]
    views.write_camera(
        dst / "calib" / "view_05.yml", Camera(c.K * [[2], [2], [1]], (400, 300), c.R, c.t)
    )
    with pytest.raises(InputError, match=r"view_05\.yml: calibration is for 400 x 300 px"):
        pipeline.run(dst / "manifest.toml", tmp_path / "out")

"""Virtual-scanner acceptance: Du-Wang planes, sphere, phantom skin, gamma, shadows."""

import numpy as np
import pytest

from biofoot.scan import virtual
from biofoot.scan.camera import triangulate_column
from biofoot.scan.fpp import calib_height, phase, unwrap
from biofoot.scan.fpp.decode import decode
from biofoot.scan.fpp.manifest import Pattern
from biofoot.scan.virtual import rig, synth

SIZE = (320, 240)
COUNTS = synth.THESIS_COUNTS
THESIS_PLANES = (0.0, 23.3, 30.4, 51.4, 60.6)  # mm, thesis reference planes
CAL_PLANES = (-8.0, 10.0, 20.0, 40.0, 47.0, 70.0)  # mm, other planes for the calibration
NOISY = virtual.Lighting(noise=1.0)  # 1 grey level read noise, 8-bit, gamma 2.4


@pytest.fixture(scope="module")
def rig320():
    return rig.thesis_rig(SIZE)


def _abs_phase(images, steps=4):
    n = len(COUNTS)
    wr = [phase.nstep_phase(images[i * steps : (i + 1) * steps]) for i in range(n)]
    return unwrap.hierarchical([w.phase for w in wr], list(COUNTS))


def _plane_phase(cam, proj, h, seed):
    scene = [virtual.Plane((0.0, 0.0, h))]
    imgs, truth = synth.capture(scene, cam, proj, light=NOISY, seed=seed)
    return _abs_phase(imgs), truth.lit


def test_du_wang_on_thesis_planes(rig320):
    cam, proj = rig320
    cal = [_plane_phase(cam, proj, h, i) for i, h in enumerate(CAL_PLANES)]
    model = calib_height.fit_du_wang([c[0] for c in cal], list(CAL_PLANES), [c[1] for c in cal])
    assert model.coefficients().shape == (23,)
    hm = calib_height.HeightMap(model, cam)
    for k, h in enumerate(THESIS_PLANES):
        ph, lit = _plane_phase(cam, proj, h, 100 + k)
        z = model.height(ph)
        err = z[lit] - h
        assert abs(err.mean()) <= 0.02, (h, err.mean())
        assert err.std() <= 0.05, (h, err.std())
        assert np.allclose(hm.height(ph)[lit], z[lit], atol=1e-3)
        # x, y from the camera: the ray of each pixel meets the plane at the fitted height
        pts = calib_height.xy_from_height(cam, z)
        assert np.allclose(pts[..., 2][lit], z[lit])


def _depth_rms(scene, cam, proj, min_modulation=10.0):
    imgs, truth = synth.capture(scene, cam, proj, light=NOISY, seed=3)
    pat = Pattern(proj.size, steps=4, counts=COUNTS)
    d = decode(imgs, pat, min_modulation=min_modulation)
    pts = triangulate_column(cam, proj, cam.pixel_grid(), d.projector_coord(pat).ravel())
    _, z = cam.project(pts)
    z = z.reshape(truth.depth.shape)
    m = d.mask
    assert not (m & ~truth.lit).any()  # shadows and misses are masked (no fringes there)
    err = z[m] - truth.depth[m]
    return float(np.sqrt(np.mean(err**2))), int(m.sum()), truth


def test_sphere_depth_rms(rig320):
    cam, proj = rig320
    scene = [virtual.Plane((0.0, 0.0, 0.0)), virtual.Sphere((0.0, 0.0, 40.0), 50.0)]
    rms, n, truth = _depth_rms(scene, cam, proj)
    assert rms <= 0.2 and n > 0.8 * truth.lit.size
    assert (~truth.lit).sum() > 500  # the sphere casts a projector shadow on the plane


@pytest.mark.slow
def test_phantom_skin_depth_rms(phantom):
    from biofoot.imaging.surfaces import mask_surface

    mesh = mask_surface(phantom.skin, phantom.volume.affine, target_faces=20000)
    lo, hi = mesh.bounds
    c = (lo + hi) / 2
    cam, proj = rig.thesis_rig(SIZE, target=(c[0], c[1], lo[2]))
    scene = [virtual.Plane((0.0, 0.0, lo[2])), virtual.Mesh(mesh)]
    rms, _, truth = _depth_rms(scene, cam, proj)
    on_foot = np.isfinite(truth.depth) & (truth.points[..., 2] > lo[2] + 1.0)
    assert on_foot.sum() > 10000
    assert rms <= 0.2, rms


def test_gamma_round_trip_flattens_phase_error(rig320):
    cam, proj = rig320
    scene = [virtual.Plane((0.0, 0.0, 0.0))]
    clean = virtual.Lighting(noise=0.0, gamma=2.4)
    errs = {}
    for g in (1.0, 2.4):  # patterns pre-corrected for gamma g, projector gamma 2.4
        imgs, truth = synth.capture(scene, cam, proj, counts=(36.0,), steps=3, light=clean, gamma=g)
        wp = phase.nstep_phase(imgs)
        true = 2 * np.pi * 36 * truth.proj_uv[..., 0] / proj.size[0]
        errs[g] = np.std(np.angle(np.exp(1j * (wp.phase - true))))
    assert errs[1.0] > 0.05  # uncorrected: harmonics ripple the 3-step phase
    assert errs[2.4] < 0.01
    assert errs[2.4] < errs[1.0] / 10

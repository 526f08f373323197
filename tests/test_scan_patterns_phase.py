"""Patterns, wrapped phase (N-step, FTP) and unwrapping against exact synthetic truth."""

import numpy as np
import pytest

from biofoot.errors import InputError
from biofoot.scan.fpp import patterns, phase, unwrap

W, H = 512, 8  # a thin projector: enough to test phases along x


def _truth(k, width=W):
    x = np.arange(width, dtype=float)[None, :].repeat(H, 0)
    return np.mod(2 * np.pi * k * x / width, 2 * np.pi)


def _circ(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a, float) - b))))


def test_gamma_precorrection_inverts_projector_gamma():
    pats = patterns.fringe_patterns(W, H, [8], 4, gamma=2.4)
    emitted = (pats.astype(float) / 255) ** 2.4
    x = np.arange(W)
    expect = 0.5 + 0.5 * np.cos(2 * np.pi * 8 * x / W)
    assert np.max(np.abs(emitted[0, 0] - expect)) < 0.01  # 8-bit quantisation only


@pytest.mark.parametrize("steps", [3, 4, 12])
@pytest.mark.parametrize("origin", [0.0, -np.pi, 1.0])
def test_nstep_recovers_phase_and_removes_origin(steps, origin):
    pats = patterns.fringe_patterns(W, H, [16], steps, gamma=1.0, origin=origin)
    wp = phase.nstep_phase(pats, origin=origin)
    assert np.max(_circ(wp.phase, _truth(16))) < 0.02
    assert np.median(wp.modulation) == pytest.approx(127.5, rel=0.01)


def test_shift_sign_matters():
    pats = patterns.fringe_patterns(W, H, [16], 4, gamma=1.0, shift_sign=-1)
    good = phase.nstep_phase(pats, shift_sign=-1).phase
    bad = phase.nstep_phase(pats, shift_sign=1).phase
    assert np.max(_circ(good, _truth(16))) < 0.02
    assert np.median(_circ(bad, _truth(16))) > 0.5


def test_ftp_on_clean_fringes():
    img = patterns.single_fringes(W, 64, [40], gamma=1.0)[0]
    wp = phase.ftp_phase(img, 40)
    err = _circ(wp.phase, np.mod(2 * np.pi * 40 * np.arange(W) / W, 2 * np.pi)[None, :])
    assert np.max(err[8:-8, 32:-32]) < 0.02


def test_ftp_decimated_matches_full():
    img = patterns.single_fringes(W, 256, [40], gamma=1.0)[0]
    full = phase.ftp_phase(img, 40).phase
    dec = phase.ftp_phase(img, 40, decimate=4).phase
    assert np.max(_circ(full, dec)[16:-16, 32:-32]) < 0.02


def test_hierarchical_with_thesis_counts_and_origin():
    counts = [1, 3, 9, 36, 72]
    pats = patterns.fringe_patterns(W * 2, H, counts, 4, gamma=1.0, origin=-np.pi)
    wr = [phase.nstep_phase(pats[4 * i : 4 * i + 4], origin=-np.pi).phase for i in range(5)]
    big = unwrap.hierarchical(wr, counts)
    x = np.arange(W * 2)[None, :]
    assert np.max(np.abs(big - 2 * np.pi * 72 * x / (2 * W))) < 0.05
    # ignoring the origin breaks it: a constant offset times a ratio is not a multiple of 2 pi
    raw = [phase.nstep_phase(pats[4 * i : 4 * i + 4]).phase for i in range(5)]
    bad = unwrap.hierarchical(raw, counts)
    assert np.mean(np.abs(bad - 2 * np.pi * 72 * x / (2 * W)) > 1) > 0.1


def test_heterodyne_three_frequency():
    width = 1280
    counts = [59, 64, 70]  # periods 21.7, 20, 18.3 px; the beat spans the projector once
    x = np.arange(width, dtype=float)[None, :]
    rng = np.random.default_rng(0)
    wr = [
        np.mod(2 * np.pi * k * x / width + rng.normal(0, 0.01, x.shape), 2 * np.pi)
        for k in counts[::-1]
    ]
    periods = tuple(width / k for k in counts[::-1])
    big = unwrap.heterodyne3(tuple(wr), periods)
    # the beat of beats (70 - 2*64 + 59 = 1 fringe) wraps at both field edges under noise
    err = np.abs(big - 2 * np.pi * 70 * x / width)[:, 32 : width - 32]
    assert np.max(err) < 0.1


def test_complementary_gray_code_unwrap():
    width, period = 1920, 30.0  # SLMaster layout: 64 periods, 6 + 1 Gray bits
    pats = patterns.fringe_patterns(width, H, [width / period], 12, gamma=1.0)
    gray = patterns.gray_code_patterns(width, H, 7, period=period)
    wp = phase.nstep_phase(pats)
    big, ok = unwrap.gray_phase_shift(wp.phase, gray, wp.mean)
    x = np.arange(width)[None, :]
    assert ok.all()
    assert np.max(np.abs(big - 2 * np.pi * x / period)) < 0.05


def test_binary_gray_code_round_trip():
    gc = patterns.gray_code_patterns(1024, 4, 10, inverse=True)
    col, ok = unwrap.decode_gray(gc[0::2], inverse=gc[1::2], min_contrast=1)
    assert ok.all() and np.array_equal(col[0], np.arange(1024))


def test_spatial_fallback_unwraps_smooth_phase():
    yy, xx = np.mgrid[0:64, 0:64]
    true = 0.3 * xx + 0.1 * yy
    out = unwrap.spatial(np.mod(true, 2 * np.pi))
    assert np.max(np.abs((out - out[0, 0]) - (true - true[0, 0]))) < 1e-4


def test_bad_inputs():
    with pytest.raises(InputError, match="at least 3 images"):
        phase.nstep_phase(np.zeros((2, 4, 4)))
    with pytest.raises(InputError, match="steps must be an integer >= 3"):
        patterns.fringe_patterns(64, 8, [1], 2)
    with pytest.raises(InputError, match="coarsest pattern"):
        unwrap.hierarchical([np.zeros((2, 2))] * 2, [3, 9])
    with pytest.raises(InputError, match="must increase"):
        unwrap.hierarchical([np.zeros((2, 2))] * 2, [1, 1])
    with pytest.raises(InputError, match="carrier count"):
        phase.ftp_phase(np.zeros((8, 8)), 10)


def test_fast_ftp_plan_unwraps_on_coarse_grid():
    from biofoot.scan.fpp.ftpfast import FtpPlan

    counts = [1.0, 4.0, 16.0, 32.0]
    imgs = patterns.single_fringes(512, 256, counts, gamma=1.0)
    big, mod = FtpPlan((256, 512), decimate=4).absolute_phase(imgs, counts)
    x = np.arange(512)[None, :]
    err = np.abs(big - 2 * np.pi * 32 * x / 512)[16:-16, 48:-48]
    assert np.max(err) < 0.1
    assert np.median(mod) == pytest.approx(127.5, rel=0.1)


@pytest.mark.parametrize("unwrap_kind", ["heterodyne", "complementary-gray", "hierarchical"])
def test_decode_stack_for_each_unwrapping(unwrap_kind):
    from biofoot.scan.fpp.decode import decode
    from biofoot.scan.fpp.manifest import Pattern

    width = 1280
    if unwrap_kind == "heterodyne":
        counts, bits = (59.0, 64.0, 70.0), 0
    elif unwrap_kind == "complementary-gray":
        counts, bits = (64.0,), 7
    else:
        counts, bits = (1.0, 8.0, 64.0), 0
    imgs = patterns.fringe_patterns(width, H, counts, 4, gamma=1.0)
    if bits:
        imgs = np.concatenate([imgs, patterns.gray_code_patterns(width, H, bits, period=20.0)])
    pat = Pattern((width, H), steps=4, counts=counts, unwrap=unwrap_kind, gray_bits=bits)
    d = decode(imgs, pat)
    x = np.arange(width)[None, :]
    err = np.abs(d.projector_coord(pat) - x)[:, 32:-32]
    assert np.max(err) < 0.05  # projector px


def test_decode_ftp_stack():
    from biofoot.scan.fpp.decode import decode
    from biofoot.scan.fpp.manifest import Pattern

    counts = (1.0, 4.0, 16.0, 32.0)
    imgs = patterns.single_fringes(512, 128, counts, gamma=1.0)
    pat = Pattern((512, 128), kind="ftp", steps=1, counts=counts)
    d = decode(imgs, pat, saturation=256)  # the synthetic fringes reach 255 by design
    err = np.abs(d.projector_coord(pat) - np.arange(512)[None, :])[16:-16, 48:-48]
    assert np.max(err) < 0.5 and d.mask[16:-16, 48:-48].all()


def test_spatial_fallback_respects_mask():
    yy, xx = np.mgrid[0:64, 0:64]
    true = 0.3 * xx + 0.1 * yy
    mask = np.ones((64, 64), bool)
    mask[20:30, 20:30] = False
    out = unwrap.spatial(np.mod(true, 2 * np.pi), mask)
    assert np.isnan(out[25, 25])
    assert np.nanmax(np.abs((out - out[0, 0]) - (true - true[0, 0]))) < 1e-4

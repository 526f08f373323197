"""Atlas seeds (biofoot.imaging.segment.atlas): the similarity fit and seed mapping."""

from __future__ import annotations

import numpy as np

from biofoot.imaging.segment.atlas import fit, reference


def test_reference_has_14_seeds_near_its_surface():
    pts, seeds = reference()
    assert pts.shape == (4000, 3)
    assert len(seeds) == 14
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for p in seeds.values():
        assert np.all(p >= lo - 1) and np.all(p <= hi + 1)


def test_fit_recovers_a_known_similarity():
    ref, _ = reference()
    a = np.deg2rad(12.0)
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    target = 1.1 * ref @ rot.T + np.array([30.0, -20.0, 5.0])
    med, r, s, t = fit(ref, target)
    assert med < 0.5
    assert abs(s - 1.1) < 0.01
    x = s * ref @ r.T + t
    assert np.median(np.linalg.norm(x - target, axis=1)) < 0.5

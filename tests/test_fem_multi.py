"""Load cases of one model from one factorisation (biofoot.fem.multi) against one solve each."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from biofoot import fem
from biofoot.errors import InputError
from biofoot.fem.multi import solve_many

ROOT = Path(__file__).resolve().parents[1]


def test_solve_many_equals_separate_solves_with_tension_only_springs():
    base = fem.build_model(fem.read_case(ROOT / "cases" / "fe_block.toml"))
    n = 3 * base.mesh.n_nodes
    solid_x3 = base.f.copy()
    solid_x3[:n] *= 3.0  # the top pressure tripled, the tendon pull kept: another load shape
    loads = {"x1": base.f, "x0.5": 0.5 * base.f, "solid_x3": solid_x3}
    models = [fem.Model(**{**base.__dict__, "load": f, "name": k}) for k, f in loads.items()]
    many = solve_many(models)
    for m, r in zip(models[::2], many[::2], strict=True):  # x0.5: by linearity below
        one = fem.solve(m)  # the case's iterative solver, relative residual 1e-8
        scale = np.abs(one.displacement).max()
        assert np.abs(r.displacement - one.displacement).max() <= 1e-6 * scale
        assert r.spring_active == one.spring_active
        for k, v in one.reactions.items():
            assert np.allclose(r.reactions[k], v, atol=1e-6 * np.abs(v).max() + 1e-12)
        assert r.energy == pytest.approx(one.energy, rel=1e-6)
        assert np.allclose(r.stress, one.stress, atol=1e-6 * np.abs(one.stress).max())
        assert r.spring_forces["tendon"] == pytest.approx(one.spring_forces["tendon"], rel=1e-6)
    # linear in the load: half the load, half the displacement
    assert np.allclose(many[1].displacement, 0.5 * many[0].displacement, atol=1e-12)


def test_solve_many_refuses_models_that_differ_in_more_than_loads():
    base = fem.build_model(fem.read_case(ROOT / "cases" / "fe_block.toml"))
    other = fem.Model(**{**base.__dict__, "E": base.E * 2, "name": "stiffer"})
    with pytest.raises(InputError, match=r"'stiffer'.* differs from .* in more than its loads"):
        solve_many([base, other])

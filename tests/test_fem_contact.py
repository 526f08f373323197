"""Unilateral contact (biofoot.fem.contact): analytic pressure, the active set, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from biofoot import fem
from biofoot.fem.contact import ContactError, build_contact
from biofoot.fem.mesh import TetMesh, box_mesh
from biofoot.fem.model import Model, SolverOptions, Support, add_facet_traction, add_set_force
from biofoot.fem.sets import Selection, face_table, region_boundary


def _block(z0=0.0, div=(5, 5, 3), size=(20.0, 20.0, 10.0)):
    p, t = box_mesh(size, div, (-size[0] / 2, -size[1] / 2, z0))
    mesh = TetMesh.from_arrays(p, t, None, {"block": 0})
    ft = face_table(mesh)
    bnd = ft.faces[region_boundary(mesh, ft, None)]
    c = mesh.nodes[bnd[:, :3]]
    bottom = bnd[np.all(np.abs(c[..., 2] - z0) < 1e-9, axis=1)]
    top = bnd[np.all(np.abs(c[..., 2] - z0 - size[2]) < 1e-9, axis=1)]
    return mesh, bottom, top


def _model(mesh, f, contacts, supports=()):
    return Model(
        mesh,
        np.full(mesh.n_elements, 1.0),
        np.full(mesh.n_elements, 0.3),
        load=f,
        contacts=tuple(contacts),
        supports=tuple(supports),
        solver=SolverOptions("direct"),
    )


def _hold(mesh, top):
    """A weak sideways support of the top nodes (frictionless contact leaves x, y free)."""
    return Support("hold", np.unique(top), 1e-6 * np.diag([1.0, 1.0, 0.0]))


def test_frictionless_block_on_rigid_ground_carries_uniform_pressure():
    mesh, bottom, top = _block()
    f = np.zeros(3 * mesh.n_nodes)
    add_facet_traction(f, mesh.nodes, top, None, pressure=0.01)  # 10 kPa down
    con = build_contact("ground", mesh.nodes, bottom, (0, 0, 0), (0, 0, 1))
    s = fem.solve(_model(mesh, f, [con], [_hold(mesh, top)])).contact["ground"]
    # a frictionless base under a uniform pressure: exactly uniform contact pressure
    assert s["peak_pressure_kPa"] == pytest.approx(10.0, rel=1e-4)
    assert s["min_pressure_kPa"] == pytest.approx(10.0, rel=1e-4)
    assert s["normal_force_N"] == pytest.approx(4.0, rel=1e-9)
    assert s["area_mm2"] == pytest.approx(400.0, rel=1e-9)
    assert s["max_penetration_active_mm"] == pytest.approx(0.01 / 20.0, rel=1e-3)  # p / k


def _eccentric(pull: float):
    """A tall block pushed down near one edge (and pulled up at the other)."""
    mesh, bottom, _ = _block(z0=0.3, div=(6, 1, 3), size=(40.0, 10.0, 20.0))
    f = np.zeros(3 * mesh.n_nodes)
    on_top = np.abs(mesh.nodes[:, 2] - 20.3) < 1e-9
    push = Selection("push", np.flatnonzero(on_top & (mesh.nodes[:, 0] > 14.0)))
    add_set_force(f, mesh.nodes, push, np.array([0.0, 0.0, -2.0]))
    if pull:
        up = Selection("pull", np.flatnonzero(on_top & (mesh.nodes[:, 0] < -14.0)))
        add_set_force(f, mesh.nodes, up, np.array([0.0, 0.0, pull]))
    return mesh, bottom, f


def test_eccentric_load_lifts_part_of_the_base_and_the_active_set_converges():
    mesh, bottom, f = _eccentric(pull=0.0)
    con = build_contact("ground", mesh.nodes, bottom, (0, 0, 0), (0, 0, 1), tangential="stick")
    s = fem.solve(_model(mesh, f, [con])).contact["ground"]
    assert s["active_set_iterations"] > 1
    assert 0 < s["active_points"] < s["points"]  # the far side lifted off
    assert s["min_pressure_kPa"] >= -1.0  # no tension
    assert s["max_penetration_inactive_mm"] <= 0.05
    assert s["normal_force_N"] == pytest.approx(2.0, rel=5e-3)  # = the applied load
    # the block was placed on the ground (it started 0.3 mm above) and the centre of
    # pressure lies under the push (x > 14 mm) within the base
    assert 10.0 < s["centre_of_pressure_mm"][0] < 20.0
    # stick: the ties started on the whole base and followed the footprint as it lifted (an
    # outer loop), ending on the points in contact, which do not slip (penalty: microns)
    assert s["stick_updates"] >= 1 and s["stick_mismatch_points"] == 0
    assert s["max_slip_mm"] < 0.01


def test_a_body_that_never_reaches_the_support_is_refused():
    mesh, bottom, _ = _block(z0=3.0)
    with pytest.raises(ContactError, match=r"never reaches the support.*3\.00 mm.*max_gap"):
        build_contact("ground", mesh.nodes, bottom, (0, 0, 0), (0, 0, 1), max_gap=2.0)


def test_an_active_set_still_changing_after_max_iter_is_reported():
    mesh, bottom, f = _eccentric(pull=0.0)
    con = build_contact(
        "ground", mesh.nodes, bottom, (0, 0, 0), (0, 0, 1), tangential="stick", max_iter=1
    )
    with pytest.raises(ContactError, match="active set not converged after 1 iterations"):
        fem.solve(_model(mesh, f, [con]))


def test_block_on_a_deformable_insole_master_surface():
    # two stacked blocks, not sharing nodes: the upper one pressed onto the lower (fixed bottom)
    up, up_bottom, up_top = _block(z0=5.0, div=(4, 4, 2), size=(10.0, 10.0, 5.0))
    lo, lo_bottom, lo_top = _block(z0=0.0, div=(5, 5, 2), size=(14.0, 14.0, 5.0))
    n_up = up.n_nodes
    nodes = np.vstack([up.nodes, lo.nodes])
    el = np.vstack([up.elements, lo.elements + n_up])
    region = np.r_[np.zeros(up.n_elements, int), np.ones(lo.n_elements, int)]
    mesh = TetMesh(nodes, el, region, {"foot": 0, "insole": 1})
    f = np.zeros(3 * mesh.n_nodes)
    add_facet_traction(f, nodes, up_top, None, pressure=0.02)
    con = build_contact(
        "sole", nodes, up_bottom, (0, 0, 5.0), (0, 0, 1), master=lo_top + n_up, tangential="stick"
    )
    fixed = (3 * (np.unique(lo_bottom) + n_up)[:, None] + np.arange(3)).ravel()
    m = Model(
        mesh,
        np.full(mesh.n_elements, 1.0),
        np.full(mesh.n_elements, 0.3),
        fixed_dofs=np.sort(fixed),
        fixed_values=np.zeros(len(fixed)),
        load=f,
        contacts=(con,),
        solver=SolverOptions("direct"),
    )
    r = fem.solve(m)
    s = r.contact["sole"]
    assert s["normal_force_N"] == pytest.approx(2.0, rel=1e-6)  # 0.02 MPa x 100 mm^2
    assert s["max_slip_mm"] < 5e-3  # penalty stick: slip ~ shear stress / k, microns
    # the insole is compressed under the block: its top moves down
    top_nodes = np.unique(lo_top) + n_up
    assert r.displacement[top_nodes, 2].min() < -1e-3


def test_direct_solve_beyond_free_memory_is_refused_before_factorising(monkeypatch):
    from biofoot.fem.solvers import MemoryEstimateError, choose, direct_memory_bytes

    mesh, bottom, top = _block()
    f = np.zeros(3 * mesh.n_nodes)
    add_facet_traction(f, mesh.nodes, top, None, pressure=0.01)
    con = build_contact("ground", mesh.nodes, bottom, (0, 0, 0), (0, 0, 1))
    m = _model(mesh, f, [con], [_hold(mesh, top)])
    monkeypatch.setenv("BIOFOOT_MEMORY_MB", "0.5")
    with pytest.raises(MemoryEstimateError, match=r"needs about .* GB .* but 0\.0 GB are free"):
        fem.solve(m)
    # "auto" does not pick the direct route then
    assert choose("auto", 3 * mesh.n_nodes) == "amg"
    assert direct_memory_bytes(10**6, 8 * 10**7) > 1e11  # a real foot: far beyond any machine


def test_foot_support_option_is_checked():
    from biofoot.errors import ConfigError
    from biofoot.model.build import MeshOptions

    with pytest.raises(ConfigError, match=r"support must be one of.*'glued'"):
        MeshOptions(support="glued")


def test_line_search_step_minimises_the_penalty_energy_along_the_line():
    from biofoot.fem.contact import line_search
    from biofoot.fem.solve import stiffness

    mesh, bottom, f = _eccentric(pull=0.0)
    con = build_contact("ground", mesh.nodes, bottom, (0, 0, 0), (0, 0, 1))
    m = _model(mesh, f, [con])
    K = stiffness(m)
    rng = np.random.default_rng(0)
    x = 0.05 * rng.standard_normal(3 * mesh.n_nodes)
    x[2::3] -= 0.1  # some points penetrate, some are lifted
    r = K @ x - f  # gradient of the elastic part: a descent direction, scaled so that the
    d = -2.0 * r * (r @ r) / (r @ (K @ r))  # elastic minimum along it lies at t = 0.5

    def energy(t):
        u = x + t * d
        g = con.gaps(u)
        return (
            0.5 * u @ (K @ u)
            - f @ u
            + 0.5 * (con.stiffness * con.area * np.minimum(g, 0) ** 2).sum()
        )

    t = line_search(x, d, lambda v: K @ v, f, (con,))
    grid = np.linspace(0.0, 1.0, 2001)
    best = grid[np.argmin([energy(s) for s in grid])]
    assert 0.05 < t < 0.95  # the contact stops the step inside the line
    assert abs(t - best) <= 1e-3  # the grid's resolution
    assert energy(t) <= min(energy(0.0), energy(1.0))


def test_footprint_islands_counts_connected_contact_regions():
    from biofoot.post.pressure import PlantarPressure, footprint_islands

    # four triangles: 0-1 share an edge, 2 touches 1 at a corner, 3 is apart
    facets = np.array([[0, 1, 2], [1, 2, 3], [3, 4, 5], [7, 8, 9]])
    facets = np.hstack([facets, facets + 100])  # mid-edge node ids (unused)
    pp = PlantarPressure(
        facets, np.zeros((4, 3)), np.ones(4), np.array([0.01, 0.01, 0.01, 0.01]), np.zeros(4), 0.04
    )
    assert footprint_islands(pp) == 2
    # without facet 1 the corner-sharing chain 0-1-2 breaks: 0, 2 and 3 are apart
    p2 = np.array([0.01, 0.0, 0.01, 0.01])
    pp2 = PlantarPressure(facets, np.zeros((4, 3)), np.ones(4), p2, np.zeros(4), 0.03)
    assert footprint_islands(pp2) == 3
    assert footprint_islands(pp2, threshold_kPa=20.0) == 0


def test_solve_many_refuses_contact_models():
    from biofoot.errors import InputError
    from biofoot.fem.multi import solve_many

    mesh, bottom, top = _block()
    f = np.zeros(3 * mesh.n_nodes)
    add_facet_traction(f, mesh.nodes, top, None, pressure=0.01)
    con = build_contact("ground", mesh.nodes, bottom, (0, 0, 0), (0, 0, 1))
    m = _model(mesh, f, [con], [_hold(mesh, top)])
    with pytest.raises(InputError, match=r"contact .* not supported by solve_many"):
        solve_many([m, m])

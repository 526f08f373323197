"""FE scaling benchmark: box with a stiff inclusion (E 7300 in 0.5 MPa, nu 0.45).

Bottom face fixed, 0.01 MPa pressure on top; ~25k, ~100k, ~250k TET10 elements. For each size
the biofoot route (vectorised block assembly + p-multigrid PCG: Gauss-Seidel on the TET10 field,
smoothed aggregation with rigid-body near-nullspace on its linear (P1) Galerkin level) and,
on the smaller sizes, the stock route (scikit-fem ``asm`` + pyamg SA without near-nullspace)
run in fresh subprocesses so that peak RSS is per run.

Usage::

    .venv/bin/python benchmarks/fe_scaling.py                 # 25k, 100k, 250k; stock <= 100k
    .venv/bin/python benchmarks/fe_scaling.py --sizes 25000 --stock-max 25000
    .venv/bin/python benchmarks/fe_scaling.py --variants      # AMG variants on the contrast case
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

E_SOFT, E_BONE, NU = 0.5, 7300.0, 0.45  # MPa, MPa, -
PRESSURE = 0.01  # MPa on the top face
LENGTH = 100.0  # mm box side
RADIUS = 0.25 * LENGTH  # inclusion radius, mm
TOL = 1e-8
#: inclusion made of whole grid cells (face-connected, as from a conforming mesher); False tags
#: single tets by centroid, which leaves tets hanging on the inclusion by an edge (--tets)
WHOLE_CELLS = True


def _mesh(n_elements: int):
    from biofoot.fem.generate import box_for_elements, box_with_inclusion

    div = box_for_elements(n_elements)
    c = (0.5 * LENGTH,) * 3
    return box_with_inclusion((LENGTH,) * 3, div, (0.0, 0.0, 0.0), c, RADIUS, WHOLE_CELLS)


def _bc(mesh):
    z = mesh.nodes[:, 2]
    bottom = np.flatnonzero(z <= 1e-9)
    fixed = (3 * bottom[:, None] + np.arange(3)).ravel()
    return fixed


def _top_load(mesh, n_dofs):
    from biofoot.fem.model import add_facet_traction
    from biofoot.fem.sets import face_table, region_boundary

    ft = face_table(mesh)
    b = region_boundary(mesh, ft, None)
    fz = mesh.nodes[ft.faces[b, :3], 2]
    top = ft.faces[b[np.all(fz >= LENGTH - 1e-9, axis=1)]]
    f = np.zeros(n_dofs)
    add_facet_traction(f, mesh.nodes, top, None, pressure=PRESSURE)
    return f


#: AMG variants compared with --variants (overrides of biofoot.fem.solvers.AMG_OPTIONS)
VARIANTS = {
    "pmg": {},
    "sa": {},
    "sa-no-nullspace": {},
    "sa-theta0-jacobi": {"strength": ("symmetric", {"theta": 0.0}), "smooth": "jacobi"},
    "sa-theta0.1-jacobi": {"smooth": "jacobi"},
    "sa-evolution": {"strength": "evolution"},
}


def run_rigid(n_elements: int) -> dict:
    """The inclusion as a rigid body (master-slave reduction), through biofoot.fem.solve."""
    from biofoot.fem.model import Model, SolverOptions
    from biofoot.fem.solve import solve

    t0 = time.perf_counter()
    mesh = _mesh(n_elements)
    E = np.where(mesh.region == 2, E_BONE, E_SOFT)
    nu = np.full(mesh.n_elements, NU)
    fixed = _bc(mesh)
    f = _top_load(mesh, 3 * mesh.n_nodes)
    body = np.where(mesh.region == 2, 0, -1)
    model = Model(
        mesh, E, nu, fixed_dofs=fixed, fixed_values=np.zeros(len(fixed)), load=f,
        solver=SolverOptions("amg", TOL, 2000, True), rigid_body=body, rigid_names=("inclusion",),
    )  # fmt: skip
    t1 = time.perf_counter()
    c1 = time.process_time()
    res = solve(model)
    t2 = time.perf_counter()
    c2 = time.process_time()
    tm = res.times
    return {
        "route": "biofoot/rigid-inclusion",
        "elements": mesh.n_elements,
        "dofs": model.n_dofs,
        "mesh_s": t1 - t0,
        "assembly_s": tm["assembly"],
        "setup_s": tm["setup"],
        "iterations": res.info.iterations,
        "solve_s": tm["solve"],
        "asm_solve_s": t2 - t1 - tm["post"],
        "asm_solve_cpu_s": c2 - c1,
        "total_s": t2 - t0,
        "peak_rss_mb": res.peak_rss_mb,
        "max_uz": float(res.displacement[:, 2].min()),
    }


def run_ours(n_elements: int, variant: str = "sa") -> dict:
    import scipy.sparse as sp

    from biofoot.fem import solvers
    from biofoot.fem.assembly import assemble_stiffness
    from biofoot.fem.constraints import eliminate
    from biofoot.fem.model import SolverOptions
    from biofoot.fem.solve import peak_rss_mb
    from biofoot.fem.solvers import p1_transfer, rigid_modes, solve_pmg, solve_sa

    t0 = time.perf_counter()
    mesh = _mesh(n_elements)
    E = np.where(mesh.region == 2, E_BONE, E_SOFT)
    nu = np.full(mesh.n_elements, NU)
    t1 = time.perf_counter()
    c1 = time.process_time()
    K = assemble_stiffness(mesh.nodes, mesh.elements, E, nu)
    t2 = time.perf_counter()
    c2 = time.process_time()
    fixed = _bc(mesh)
    f = _top_load(mesh, K.shape[0])
    eliminate(K, fixed)
    f[fixed] = 0.0
    B = rigid_modes(mesh.nodes)
    opts = SolverOptions("amg", TOL, 2000, variant != "sa-no-nullspace")
    saved = dict(solvers.AMG_OPTIONS)
    solvers.AMG_OPTIONS.update(VARIANTS.get(variant, {}))
    try:
        if variant == "pmg":
            x, info = solve_pmg(K, f, B, opts, p1_transfer(mesh.elements, mesh.n_nodes), fixed)
        else:
            x, info = solve_sa(K, f, B, opts)
    finally:
        solvers.AMG_OPTIONS.clear()
        solvers.AMG_OPTIONS.update(saved)
    t3 = time.perf_counter()
    c3 = time.process_time()
    assert sp.issparse(K)
    return {
        "route": f"biofoot/{variant}",
        "elements": mesh.n_elements,
        "dofs": K.shape[0],
        "mesh_s": t1 - t0,
        "assembly_s": t2 - t1,
        "setup_s": info.setup_s,
        "iterations": info.iterations,
        "solve_s": info.solve_s,
        "asm_solve_s": (t2 - t1) + info.setup_s + info.solve_s,
        "asm_cpu_s": c2 - c1,
        "asm_solve_cpu_s": (c2 - c1) + (c3 - c2),
        "total_s": t3 - t0,
        "peak_rss_mb": peak_rss_mb(),
        "max_uz": float(x[2::3].min()),
    }


def run_stock(n_elements: int) -> dict:
    import pyamg
    from skfem import Basis, BilinearForm, ElementTetP2, ElementVector, MeshTet, asm, condense
    from skfem.helpers import ddot, div, sym_grad

    from biofoot.fem.assembly import lame
    from biofoot.fem.solve import peak_rss_mb

    t0 = time.perf_counter()
    tm = _mesh(n_elements)
    corners = np.unique(tm.elements[:, :4])
    remap = np.full(tm.n_nodes, -1)
    remap[corners] = np.arange(len(corners))
    m = MeshTet(tm.nodes[corners].T, remap[tm.elements[:, :4]].T)
    basis = Basis(m, ElementVector(ElementTetP2()))
    lam_e, mu_e = lame(np.where(tm.region == 2, E_BONE, E_SOFT), np.full(tm.n_elements, NU))
    nq = basis.X.shape[1]
    t1 = time.perf_counter()
    c1 = time.process_time()

    @BilinearForm
    def elasticity(u, v, w):
        return w.lam * div(u) * div(v) + 2.0 * w.mu * ddot(sym_grad(u), sym_grad(v))

    K = asm(
        elasticity, basis, lam=np.repeat(lam_e[:, None], nq, 1), mu=np.repeat(mu_e[:, None], nq, 1)
    )
    t2 = time.perf_counter()
    c2 = time.process_time()
    bottom = basis.get_dofs(lambda x: x[2] <= 1e-9).all()
    top = m.facets_satisfying(lambda x: x[2] >= LENGTH - 1e-9, boundaries_only=True)
    from skfem import FacetBasis, LinearForm

    fb = FacetBasis(m, ElementVector(ElementTetP2()), facets=top)

    @LinearForm
    def press(v, w):
        return -PRESSURE * (v[0] * w.n[0] + v[1] * w.n[1] + v[2] * w.n[2])

    f = asm(press, fb)
    A, b = condense(K, f, D=bottom, expand=False)
    ts = time.perf_counter()
    cs = time.process_time()
    ml = pyamg.smoothed_aggregation_solver(A.tocsr())
    t3 = time.perf_counter()
    res: list[float] = []
    ml.solve(b, tol=TOL, maxiter=2000, accel="cg", residuals=res)
    t4 = time.perf_counter()
    c4 = time.process_time()
    return {
        "route": "stock skfem+pyamg",
        "elements": tm.n_elements,
        "dofs": K.shape[0],
        "mesh_s": t1 - t0,
        "assembly_s": t2 - t1,
        "setup_s": t3 - ts,
        "iterations": len(res) - 1,
        "solve_s": t4 - t3,
        "asm_solve_s": (t2 - t1) + (t3 - ts) + (t4 - t3),
        "asm_cpu_s": c2 - c1,
        "asm_solve_cpu_s": (c2 - c1) + (c4 - cs),
        "total_s": t4 - t0,
        "peak_rss_mb": peak_rss_mb(),
    }


def _sub(args: list[str]) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, *args], capture_output=True, text=True, check=False
    )
    if out.returncode != 0:
        return {"route": " ".join(args), "error": out.stderr.strip().splitlines()[-1:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


COLS = (
    "route",
    "elements",
    "dofs",
    "mesh_s",
    "assembly_s",
    "setup_s",
    "iterations",
    "solve_s",
    "asm_solve_s",
    "asm_solve_cpu_s",
    "total_s",
    "peak_rss_mb",
)


def _table(rows: list[dict]) -> str:
    lines = [" | ".join(f"{c:>12}" for c in COLS)]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['route']}: failed {r['error']}")
            continue
        cells = []
        for c in COLS:
            v = r.get(c, "")
            cells.append(f"{v:>12.1f}" if isinstance(v, float) else f"{v!s:>12}")
        lines.append(" | ".join(cells))
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[25_000, 100_000, 250_000])
    p.add_argument("--stock-max", type=int, default=100_000)
    p.add_argument("--variants", action="store_true", help="compare AMG variants")
    p.add_argument(
        "--tets", action="store_true", help="tag single tets by centroid (edge-hanging tets)"
    )
    p.add_argument("--one", nargs=2, metavar=("ROUTE", "N"), help=argparse.SUPPRESS)
    a = p.parse_args()
    global WHOLE_CELLS
    WHOLE_CELLS = not a.tets
    if a.one:
        route, n = a.one[0], int(a.one[1])
        if route == "stock":
            r = run_stock(n)
        elif route == "rigid":
            r = run_rigid(n)
        else:
            r = run_ours(n, route)
        print(json.dumps(r))
        return 0
    rows = []
    for n in a.sizes:
        routes = [*VARIANTS, "rigid"] if a.variants else ["pmg"]
        routes += ["stock"] if n <= a.stock_max else []
        for route in routes:
            r = _sub(["--one", route, str(n), *(["--tets"] if a.tets else [])])
            rows.append(r)
            print(_table([r]).splitlines()[-1], flush=True)
    print("\n" + _table(rows))
    ours = {r["elements"]: r for r in rows if r.get("route") == "biofoot/pmg"}
    for r in rows:
        if r.get("route", "").startswith("stock") and r.get("elements") in ours:
            o = ours[r["elements"]]
            print(
                f"{r['elements']} elements: biofoot is {r['assembly_s'] / o['assembly_s']:.1f}x "
                f"faster in assembly, {r['asm_solve_s'] / o['asm_solve_s']:.1f}x in assembly+solve "
                f"(wall), {r['asm_solve_cpu_s'] / o['asm_solve_cpu_s']:.1f}x (CPU time); "
                f"assembly {o['elements'] / o['assembly_s']:.0f} vs "
                f"{r['elements'] / r['assembly_s']:.0f} elements/s"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

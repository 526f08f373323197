"""Linear solvers for the reduced stiffness system, chosen by name from :data:`SOLVERS`.

Each solver is ``f(A, b, B, opts) -> (x, SolveInfo)`` with ``A`` symmetric positive definite
(BSR or CSR), ``b`` (N,) and ``B`` (N, 6) the rigid-body modes (near-nullspace for AMG).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from biofoot.errors import StageError
from biofoot.fem.model import SolverOptions

log = logging.getLogger(__name__)

#: "auto" uses the sparse direct solver up to this many DOFs (SuperLU fill-in grows fast in 3D)
DIRECT_MAX_DOFS = 8_000


#: pyamg smoothed-aggregation settings, chosen by measurement on the stiffness-contrast box
#: (benchmarks/fe_scaling.py --variants): a strength threshold of 0.1 keeps aggregates from
#: spanning the TET10 node graph (theta 0 gave 2 levels and ~3x the iterations) and
#: energy-minimising prolongation smoothing preserves the rigid-body modes across the
#: bone / soft-tissue interface
AMG_OPTIONS = {
    "symmetry": "hermitian",
    "strength": ("symmetric", {"theta": 0.1}),
    "smooth": "energy",
    "max_coarse": 1000,
    "coarse_solver": "splu",
    "keep": False,
}


@dataclass(frozen=True)
class SolveInfo:
    """What a linear solve did: iterations, final relative residual, setup and solve time (s)."""

    solver: str
    iterations: int
    residual: float
    setup_s: float
    solve_s: float
    levels: int = 0


def rigid_modes(points: np.ndarray, center: np.ndarray | None = None) -> np.ndarray:
    """The six rigid-body modes (3n, 6) of points (n, 3): translations x, y, z and rotations
    about x, y, z through ``center`` (default the mean), rotations scaled to ~1 mm."""
    c = points.mean(axis=0) if center is None else center
    r = points - c
    L = max(float(np.sqrt((r**2).sum(axis=1).mean())), 1e-300)
    n = len(points)
    B = np.zeros((n, 3, 6))
    B[:, 0, 0] = B[:, 1, 1] = B[:, 2, 2] = 1.0
    # rotation about x: (0, -z, y); about y: (z, 0, -x); about z: (-y, x, 0)
    B[:, 1, 3], B[:, 2, 3] = -r[:, 2] / L, r[:, 1] / L
    B[:, 0, 4], B[:, 2, 4] = r[:, 2] / L, -r[:, 0] / L
    B[:, 0, 5], B[:, 1, 5] = -r[:, 1] / L, r[:, 0] / L
    return B.reshape(3 * n, 6)


def _relres(A, x, b) -> float:
    nb = float(np.linalg.norm(b))
    return float(np.linalg.norm(b - A @ x)) / (nb if nb > 0 else 1.0)


def solve_direct(A, b, B, opts: SolverOptions) -> tuple[np.ndarray, SolveInfo]:
    """Sparse LU (SuperLU) on the CSC matrix."""
    t0 = time.perf_counter()
    lu = spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A")
    t1 = time.perf_counter()
    x = lu.solve(b)
    t2 = time.perf_counter()
    return x, SolveInfo("direct", 1, _relres(A, x, b), t1 - t0, t2 - t1)


def _one_blas_thread():
    """Context limiting BLAS to one thread: the AMG cycle does many tiny dense operations
    (norms, dots) for which multi-threaded BLAS only adds wake-up and contention cost
    (measured 2.7x slower cycles on a loaded 2-core machine)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def solve_amg(A, b, B, opts: SolverOptions) -> tuple[np.ndarray, SolveInfo]:
    """pyamg smoothed aggregation (rigid-body near-nullspace) as a CG preconditioner."""
    with _one_blas_thread():
        return _solve_amg(A, b, B, opts)


def _solve_amg(A, b, B, opts: SolverOptions) -> tuple[np.ndarray, SolveInfo]:
    import pyamg

    t0 = time.perf_counter()
    if not sp.isspmatrix_bsr(A) and not isinstance(A, sp.bsr_array):
        A = sp.bsr_matrix(A, blocksize=(3, 3))
    ml = pyamg.smoothed_aggregation_solver(A, B=B if opts.nullspace else None, **AMG_OPTIONS)
    t1 = time.perf_counter()
    res: list[float] = []
    x = ml.solve(b, tol=opts.tol, maxiter=opts.maxiter, accel="cg", residuals=res)
    t2 = time.perf_counter()
    it = max(len(res) - 1, 0)
    rr = _relres(A, x, b)
    log.info("amg: %d levels, %d iterations, residual %.2e", len(ml.levels), it, rr)
    if rr > 100 * opts.tol:
        raise StageError(
            f"amg did not converge: relative residual {rr:.2e} after {it} iterations "
            f"(tol {opts.tol:g}, maxiter {opts.maxiter}); raise maxiter or try solver 'direct'"
        )
    return x, SolveInfo("amg", it, rr, t1 - t0, t2 - t1, len(ml.levels))


def solve_cg(A, b, B, opts: SolverOptions) -> tuple[np.ndarray, SolveInfo]:
    """Jacobi-preconditioned conjugate gradients (a baseline)."""
    t0 = time.perf_counter()
    d = A.diagonal()
    M = spla.LinearOperator(A.shape, matvec=lambda v: v / d)
    count = [0]

    def cb(_):
        count[0] += 1

    x, info = spla.cg(A, b, rtol=opts.tol, maxiter=opts.maxiter, M=M, callback=cb)
    t1 = time.perf_counter()
    rr = _relres(A, x, b)
    if info != 0:
        raise StageError(
            f"cg did not converge: relative residual {rr:.2e} after {count[0]} iterations"
        )
    return x, SolveInfo("cg", count[0], rr, 0.0, t1 - t0)


SOLVERS = {"direct": solve_direct, "amg": solve_amg, "cg": solve_cg}


def choose(name: str, n_dofs: int) -> str:
    """Resolve ``"auto"`` to a registry name by problem size."""
    if name == "auto":
        return "direct" if n_dofs <= DIRECT_MAX_DOFS else "amg"
    return name

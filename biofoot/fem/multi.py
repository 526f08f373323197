"""Several load cases of one model from one factorisation: a multi-column right-hand side.

Load cases that differ only in their loads (same mesh, materials, springs, supports and
prescribed DOFs) share the stiffness matrix: it is assembled once, factorised once
(:func:`biofoot.fem.solvers.factorize`) and every load is a column of one right-hand side.
Tension-only springs can leave different springs active under different loads: columns are
grouped by their active set and each distinct set is factorised once per active-set pass.
Strains and stresses are recovered with the element gradients computed once for all columns.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from biofoot.errors import InputError
from biofoot.fem.assembly import BATCH, basis_at, gradients, lame, reference_basis
from biofoot.fem.constraints import check_constrained, constrain, prescribed_dofs
from biofoot.fem.model import Model
from biofoot.fem.post import TET10_REF_NODES, strain_stress
from biofoot.fem.solve import MAX_ACTIVE_SET_ITER, Result, peak_rss_mb, stiffness
from biofoot.fem.solvers import SolveInfo, solve_direct_many
from biofoot.fem.springs import spring_elongations, spring_matrix

log = logging.getLogger(__name__)


def _check_same(models: Sequence[Model]) -> None:
    """Raise unless every model differs from the first in its load only."""
    a = models[0]
    for i, b in enumerate(models[1:], start=1):
        same = (
            b.mesh.nodes.shape == a.mesh.nodes.shape
            and np.array_equal(b.mesh.elements, a.mesh.elements)
            and np.array_equal(b.mesh.nodes, a.mesh.nodes)
            and np.array_equal(b.E, a.E)
            and np.array_equal(b.nu, a.nu)
            and np.array_equal(b.fixed_dofs, a.fixed_dofs)
            and np.array_equal(b.fixed_values, a.fixed_values)
            and len(b.springs) == len(a.springs)
            and all(
                s.stiffness == t.stiffness
                and s.tension_only == t.tension_only
                and np.array_equal(s.a.nodes, t.a.nodes)
                and np.array_equal(s.b.nodes, t.b.nodes)
                for s, t in zip(a.springs, b.springs, strict=True)
            )
            and len(b.supports) == len(a.supports)
            and all(
                np.array_equal(s.nodes, t.nodes) and np.array_equal(s.matrix, t.matrix)
                for s, t in zip(a.supports, b.supports, strict=True)
            )
            and len(b.anchors) == len(a.anchors)
        )
        if not same:
            raise InputError(
                f"load case {i} ({b.name!r}) differs from {a.name!r} in more than its loads "
                "(mesh, materials, springs, supports or prescribed DOFs): solve it on its own"
            )
    if a.rigid_body is not None and np.any(a.rigid_body >= 0):
        raise InputError(f"{a.name!r}: rigid regions are not supported by solve_many")
    if any(m.contacts for m in models):
        raise InputError(
            f"{a.name!r}: contact ([[contact]]) is not supported by solve_many (each load has "
            "its own active set): solve each load case on its own"
        )


def recover_many(
    nodes: np.ndarray, elements: np.ndarray, U: np.ndarray, E: np.ndarray, nu: np.ndarray
) -> list[dict[str, np.ndarray]]:
    """:func:`biofoot.fem.post.recover` for ``k`` displacement fields ``U`` (k, n, 3) at once.

    The element gradients (the costly part) are computed once per element batch.
    """
    lam, mu = lame(E, nu)
    _, dNq, w = reference_basis()
    _, dNn = basis_at(TET10_REF_NODES)
    k, m, n = len(U), len(elements), len(nodes)
    el_eps, el_sig = np.zeros((k, m, 6)), np.zeros((k, m, 6))
    nod_eps, nod_sig = np.zeros((k, n, 6)), np.zeros((k, n, 6))
    count = np.zeros(n)
    energy = np.zeros(k)
    for s in range(0, m, BATCH):
        el = elements[s : s + BATCH]
        x = nodes[el]
        lm, mm = lam[s : s + BATCH, None], mu[s : s + BATCH, None]
        G, det = gradients(x, dNq)
        Gn, _ = gradients(x, dNn)
        vol = det * w
        idx = el.ravel()
        for j in range(k):
            ue = U[j][el]
            eq, sq = strain_stress(np.einsum("cqaj,cai->cqij", G, ue), lm, mm)
            el_eps[j, s : s + BATCH] = np.einsum("cqk,cq->ck", eq, vol) / vol.sum(1)[:, None]
            el_sig[j, s : s + BATCH] = np.einsum("cqk,cq->ck", sq, vol) / vol.sum(1)[:, None]
            energy[j] += 0.5 * float(np.einsum("cqk,cqk,cq->", sq, eq, vol))
            en, sn = strain_stress(np.einsum("cqaj,cai->cqij", Gn, ue), lm, mm)
            for c in range(6):
                nod_eps[j, :, c] += np.bincount(idx, en[..., c].ravel(), n)
                nod_sig[j, :, c] += np.bincount(idx, sn[..., c].ravel(), n)
        count += np.bincount(idx, minlength=n)
    cnt = np.maximum(count, 1)[:, None]
    return [
        {
            "element_strain": el_eps[j],
            "element_stress": el_sig[j],
            "strain": nod_eps[j] / cnt,
            "stress": nod_sig[j] / cnt,
            "energy": float(energy[j]),
        }
        for j in range(k)
    ]


def _solve_columns(A, F, fixed, uc, scale):
    """``A X = F`` with ``X[fixed] = uc`` for every column; returns X, info, reactions."""
    c = constrain(A, F, fixed, uc, scale)
    X, info = solve_direct_many(c.A, c.b)
    X[fixed] = uc[:, None]
    return X, info, c.reactions(X, F, fixed)


def solve_many(models: Sequence[Model]) -> list[Result]:
    """Solve load cases of one model together (one factorisation, multi-column RHS).

    Parameters
    ----------
    models : sequence of Model
        Identical but for their loads (``Model.load``, N per DOF).

    Returns
    -------
    list of Result
        One per model, as :func:`biofoot.fem.solve.solve` would return (direct solver).

    Raises
    ------
    InputError
        Models that differ in more than their loads, or with rigid regions.
    """
    models = list(models)
    if not models:
        return []
    _check_same(models)
    base = models[0]
    times = {}
    t = time.perf_counter()
    K = stiffness(base)
    times["assembly"] = time.perf_counter() - t
    n_dofs = base.n_dofs
    fixed, uc, scale = prescribed_dofs(base, K)
    check_constrained(Model(**{**base.__dict__, "fixed_dofs": fixed, "fixed_values": uc}), scale)
    F = np.stack([m.f for m in models], axis=1)  # (N, k)
    k = F.shape[1]
    S_sup = sum(s.sparse(n_dofs) for s in base.supports) if base.supports else None
    active = np.ones((k, len(base.springs)), bool)
    X = np.zeros((n_dofs, k))
    R = np.zeros((len(fixed), k))
    todo = np.ones(k, bool)
    times["setup"] = times["solve"] = 0.0
    infos: list[SolveInfo] = [None] * k  # type: ignore[list-item]
    iters = np.zeros(k, int)
    for _ in range(MAX_ACTIVE_SET_ITER):
        if not todo.any():
            break
        patterns = {tuple(active[j]) for j in np.flatnonzero(todo)}
        for pat in sorted(patterns):
            cols = np.flatnonzero(todo & np.all(active == np.array(pat, bool), axis=1))
            S = spring_matrix([s for s, a in zip(base.springs, pat, strict=True) if a], n_dofs)
            if S_sup is not None:
                S = S + S_sup
            A = sp.bsr_matrix(K + S.tobsr(blocksize=(3, 3)), blocksize=(3, 3))
            Xc, info, Rc = _solve_columns(A, F[:, cols], fixed, uc, scale)
            del A
            times["setup"] += info.setup_s
            times["solve"] += info.solve_s
            X[:, cols], R[:, cols] = Xc, Rc
            for j in cols:
                infos[j] = info
                iters[j] += 1
                elong = spring_elongations(base.springs, X[:, j])
                new = np.array(
                    [
                        e > 0 if s.tension_only else True
                        for s, e in zip(base.springs, elong, strict=True)
                    ],
                    bool,
                )
                if np.array_equal(new, active[j]) or not any(s.tension_only for s in base.springs):
                    todo[j] = False
                else:
                    active[j] = new
        log.info("solve_many: %d of %d load cases settled", int((~todo).sum()), k)
    t = time.perf_counter()
    n = base.mesh.n_nodes
    U = X[: 3 * n].T.reshape(k, n, 3)
    posts = recover_many(base.mesh.nodes, base.mesh.elements, U, base.E, base.nu)
    times["post"] = time.perf_counter() - t
    out = []
    for j, model in enumerate(models):
        x, u, r_fixed = X[:, j], U[j], R[:, j]
        reactions = {}
        for set_name, dofs in model.bc_dofs.items():
            r = np.zeros(3)
            np.add.at(r, dofs % 3, r_fixed[np.searchsorted(fixed, dofs)])
            reactions[set_name] = r
        for sup in model.supports:
            reactions[sup.name] = reactions.get(sup.name, np.zeros(3)) + sup.reaction(u)
        elong = spring_elongations(model.springs, x)
        act = active[j]
        e_spr = 0.5 * sum(
            s.stiffness * e**2 for s, e, a in zip(model.springs, elong, act, strict=True) if a
        )
        e_spr += 0.5 * sum(
            float(np.einsum("ni,ij,nj->", u[p.nodes], p.matrix, u[p.nodes])) for p in model.supports
        )
        out.append(
            Result(
                model,
                u,
                x[3 * n :].reshape(-1, 3),
                posts[j]["strain"],
                posts[j]["stress"],
                posts[j]["element_strain"],
                posts[j]["element_stress"],
                reactions,
                {
                    s.name: float(s.stiffness * e) if a else 0.0
                    for s, e, a in zip(model.springs, elong, act, strict=True)
                },
                {s.name: bool(a) for s, a in zip(model.springs, act, strict=True)},
                0.5 * float(x @ model.f + uc @ r_fixed),
                posts[j]["energy"] + e_spr,
                infos[j],
                {key: v / k for key, v in times.items()},
                peak_rss_mb(),
                int(iters[j]),
            )
        )
    return out

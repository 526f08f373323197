"""Solve a :class:`~biofoot.fem.model.Model`: assemble, constrain, solve, post-process."""

from __future__ import annotations

import logging
import resource
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from biofoot.fem.assembly import assemble_stiffness
from biofoot.fem.constraints import check_constrained, constrain, prescribed_dofs
from biofoot.fem.contact import ContactError, contact_summary, update_active
from biofoot.fem.model import Model
from biofoot.fem.post import principal, recover, von_mises
from biofoot.fem.rigid import reduced_modes, reduction
from biofoot.fem.solvers import SOLVERS, SolveInfo, choose, p1_transfer, rigid_modes
from biofoot.fem.springs import spring_elongations, spring_matrix

log = logging.getLogger(__name__)

#: maximum active-set iterations for tension-only springs
MAX_ACTIVE_SET_ITER = 20
#: the preconditioner of the previous active-set iteration is reused when fewer contact points
#: than this fraction of the active ones changed state (else it is rebuilt)
REUSE_MAX_CHANGE = 0.05
#: penalty (relative to the mean stiffness diagonal) holding prescribed DOFs on rigid nodes
RIGID_PENALTY = 1e8


@dataclass(frozen=True)
class Result:
    """Solution of a model (mm, N, MPa). Voigt order xx, yy, zz, yz, xz, xy."""

    model: Model
    displacement: np.ndarray  # (n, 3) mm
    anchor_displacement: np.ndarray  # (k, 3) mm
    strain: np.ndarray  # (n, 6) nodal average, engineering shear
    stress: np.ndarray  # (n, 6) MPa nodal average
    element_strain: np.ndarray  # (m, 6)
    element_stress: np.ndarray  # (m, 6) MPa
    reactions: dict[str, np.ndarray]  # set -> (3,) N (force on the model by the support)
    spring_forces: dict[str, float]  # N, > 0 in tension
    spring_active: dict[str, bool]
    energy: float  # u^T K u / 2, N mm
    energy_integrated: float  # integral of sigma:eps/2, N mm
    info: SolveInfo
    times: dict[str, float] = field(default_factory=dict)
    peak_rss_mb: float = 0.0
    active_set_iterations: int = 1
    reaction_total: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) N
    reaction_shared_dofs: dict[str, int] = field(default_factory=dict)
    contact: dict = field(default_factory=dict)  # name -> contact_summary(...)

    @property
    def von_mises(self) -> np.ndarray:
        return von_mises(self.stress)

    @property
    def principal(self) -> np.ndarray:
        return principal(self.stress)

    @property
    def element_von_mises(self) -> np.ndarray:
        return von_mises(self.element_stress)


def peak_rss_mb() -> float:
    """Peak resident memory of this process, MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _points(model: Model) -> np.ndarray:
    if not model.anchors:
        return model.mesh.nodes
    return np.vstack([model.mesh.nodes, np.stack([a.at for a in model.anchors])])


#: a region at least this many times stiffer than the softest one gets its own rigid modes
STIFF_RATIO = 100.0


def stiff_region_modes(model: Model, points: np.ndarray) -> np.ndarray:
    """Rigid-body modes (N, 6 k) of each stiff region (bones in soft tissue), zero elsewhere.

    Added to the global modes as the AMG near-nullspace: where a bone 7300 MPa sits in
    0.45 MPa tissue the low-energy modes of the system are piecewise rigid motions of the
    bones, which the global six modes do not span on aggregates crossing a bone's surface.
    """
    mesh = model.mesh
    cols = []
    soft = float(model.E.min())
    for rid in sorted(set(mesh.region_names.values())):
        sel = mesh.region == rid
        if not sel.any() or float(model.E[sel].min()) < STIFF_RATIO * soft:
            continue
        nodes = np.unique(mesh.elements[sel])
        Bk = np.zeros((len(points), 3, 6))
        Bk[nodes] = rigid_modes(points[nodes]).reshape(len(nodes), 3, 6)
        cols.append(Bk.reshape(-1, 6))
    return np.hstack(cols) if cols else np.zeros((3 * len(points), 0))


def stiffness(model: Model) -> sp.bsr_matrix:
    """Solid stiffness over all DOFs (anchors included as empty block rows), BSR 3x3.

    Elements of rigid regions are not assembled (their nodes follow the rigid bodies).
    """
    active = None if model.rigid_body is None else model.rigid_body < 0
    return assemble_stiffness(_points(model), model.mesh.elements, model.E, model.nu, active)


def set_reactions(
    bc_dofs: dict[str, np.ndarray], fixed: np.ndarray, r_fixed: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Reaction (3,) N per constrained set, each prescribed DOF counted once.

    A DOF in several sets (two fixed sets meeting at an edge, e.g. NAFEMS LE10's faces) belongs
    to the first set that constrains it (case order); the per-set reactions then sum to the
    total reaction, which balances the applied loads.

    Parameters
    ----------
    bc_dofs : dict
        set name -> constrained DOF ids (k,) of that set.
    fixed : (f,) int
        Sorted prescribed DOF ids.
    r_fixed : (f,) float
        Reaction at each prescribed DOF, N.

    Returns
    -------
    reactions : dict
        set name -> (3,) N.
    shared : dict
        set name -> number of its DOFs already counted under an earlier set (only sets with any).
    """
    taken = np.zeros(len(fixed), bool)
    reactions, shared = {}, {}
    for set_name, dofs in bc_dofs.items():
        pos = np.searchsorted(fixed, dofs)
        mine = ~taken[pos]
        taken[pos] = True
        reactions[set_name] = np.bincount(dofs[mine] % 3, r_fixed[pos[mine]], minlength=3)
        if not mine.all():
            shared[set_name] = int((~mine).sum())
    return reactions, shared


def _constrain_and_solve(
    A, f, fixed, uc, B, name, model, scale, transfer=None, cache=None, x0=None
):
    """Solve ``A x = f`` with ``x[fixed] = uc``; returns x, info and the reactions (fixed,)."""
    c = constrain(A, f, fixed, uc, scale)
    if name in ("amg", "pmg") and transfer is not None:
        x, info = SOLVERS[name](c.A, c.b, B, model.solver, transfer, fixed, cache, x0)
    else:
        x, info = SOLVERS[name](c.A, c.b, B, model.solver, transfer, fixed)
    x[fixed] = uc
    return x, info, c.reactions(x, f, fixed)


def solve(model: Model, solver: str | None = None) -> Result:
    """Solve the linear-elastic model; tension-only springs by an active-set iteration."""
    times = {}
    t = time.perf_counter()
    log.info("assembly: %d elements, %d DOFs", model.mesh.n_elements, model.n_dofs)
    K = stiffness(model)
    times["assembly"] = time.perf_counter() - t
    n_dofs = model.n_dofs
    fixed, uc, scale = prescribed_dofs(model, K)
    c_active = [c.initial_active() for c in model.contacts]
    Kc0 = sum(c.system(a, n_dofs)[0] for c, a in zip(model.contacts, c_active, strict=True))
    check_constrained(
        Model(**{**model.__dict__, "fixed_dofs": fixed, "fixed_values": uc}),
        scale,
        Kc0 if model.contacts else None,
    )
    points = _points(model)
    B = rigid_modes(points)
    if model.solver.region_modes and model.rigid_body is None:
        B = np.hstack([B, stiff_region_modes(model, points)])
    red = None
    if model.rigid_body is not None and np.any(model.rigid_body >= 0):
        red = reduction(points, model.mesh.elements, model.rigid_body, list(model.rigid_names))
        r = points - points.mean(axis=0)
        B = reduced_modes(red, B, points.mean(axis=0), float(np.sqrt((r**2).sum(1).mean())))
        on_slave = red.slave[fixed]
        col = np.full(n_dofs, -1, np.int64)
        col[red.keep] = red.keep_pos
        C = red.T[fixed[on_slave]]
        penalty = RIGID_PENALTY * scale
    name = choose(solver or model.solver.name, B.shape[0], K.nnz)
    log.info("solver %s: setting up (assembly took %.1f s)", name, times["assembly"])
    # TET10 without rigid reduction: the p-multigrid route has the linear field as coarse level
    transfer = None
    if red is None and model.mesh.elements.shape[1] == 10 and name in ("amg", "pmg"):
        transfer = p1_transfer(model.mesh.elements, len(points))
    active = np.ones(len(model.springs), bool)
    f = model.f
    info = None
    times["setup"] = times["solve"] = 0.0
    n_iter = 0
    S_supports = sum(sup.sparse(n_dofs) for sup in model.supports) if model.supports else None
    f0 = f
    max_iter = max(c.max_iter for c in model.contacts) if model.contacts else MAX_ACTIVE_SET_ITER
    seen: dict[bytes, int] = {}
    cache: dict = {}  # preconditioner kept across the active-set iterations
    x_prev = None
    for n_iter in range(1, max_iter + 1):
        S = spring_matrix([s for s, a in zip(model.springs, active, strict=True) if a], n_dofs)
        if S_supports is not None:
            S = S + S_supports
        f = f0
        for c, a in zip(model.contacts, c_active, strict=True):
            Kc, fc = c.system(a, n_dofs)
            S, f = S + Kc, f + fc
        # without springs K itself is constrained in place (no copy of the largest array)
        extra = model.springs or model.supports or model.contacts
        A = sp.bsr_matrix(K + S.tobsr(blocksize=(3, 3)), blocksize=(3, 3)) if extra else K
        if red is None:
            x, info, r_fixed = _constrain_and_solve(
                A, f, fixed, uc, B, name, model, scale, transfer, cache, x_prev
            )
            x_prev = x
        else:
            # reduced system; prescribed DOFs on rigid nodes by a penalty on their body
            Ar = (red.T.T @ (A @ red.T) + penalty * (C.T @ C)).tocsr()
            fr = red.T.T @ f + penalty * (C.T @ uc[on_slave])
            Ar = sp.bsr_matrix(Ar, blocksize=(3, 3))
            Ar.sort_indices()
            q, info, r_keep = _constrain_and_solve(
                Ar, fr, col[fixed[~on_slave]], uc[~on_slave], B, name, model, scale
            )
            x = red.T @ q
            r_fixed = np.zeros(len(fixed))
            r_fixed[~on_slave] = r_keep
            r_fixed[on_slave] = penalty * (uc[on_slave] - C @ q)
        times["setup"] += info.setup_s
        times["solve"] += info.solve_s
        elong = spring_elongations(model.springs, x)
        new = active.copy()
        for i, s in enumerate(model.springs):
            if s.tension_only:
                new[i] = elong[i] > 0
        c_new = [update_active(c, x, a) for c, a in zip(model.contacts, c_active, strict=True)]
        same = np.array_equal(new, active) and all(
            np.array_equal(a, b) for a, b in zip(c_new, c_active, strict=True)
        )
        if same or not (model.contacts or any(s.tension_only for s in model.springs)):
            break
        state = np.packbits(np.concatenate([new, *c_new])).tobytes()
        if state in seen:
            raise ContactError(
                f"active set cycles: the state of iteration {n_iter} repeats iteration "
                f"{seen[state]} (tension-only springs and contact points switch back and "
                "forth); try a smaller contact stiffness or stick contact"
            )
        seen[np.packbits(np.concatenate([active, *c_active])).tobytes()] = n_iter
        changed = sum(int((a != b).sum()) for a, b in zip(c_new, c_active, strict=True))
        if changed > REUSE_MAX_CHANGE * max(sum(int(a.sum()) for a in c_new), 1):
            cache.clear()  # a large change of the contact stiffness: a fresh hierarchy
        active, c_active = new, c_new
        log.info(
            "active set %d: %d springs, %s contact points active, re-solving",
            n_iter,
            int(active.sum()),
            "/".join(str(int(a.sum())) for a in c_active) or "no",
        )
        del A
    else:
        if model.contacts or any(s.tension_only for s in model.springs):
            raise ContactError(
                f"active set not converged after {max_iter} iterations (springs and contact "
                "points still switching)"
            )
    t = time.perf_counter()
    reactions, shared = set_reactions(model.bc_dofs, fixed, r_fixed)
    n = model.mesh.n_nodes
    u = x[: 3 * n].reshape(n, 3)
    total = np.bincount(fixed % 3, r_fixed, minlength=3)
    for sup in model.supports:
        r_sup = sup.reaction(u)
        reactions[sup.name] = reactions.get(sup.name, np.zeros(3)) + r_sup
        total = total + r_sup
    post = recover(model.mesh.nodes, model.mesh.elements, u, model.E, model.nu)
    # K x = f + r, so u^T K u / 2 = (u.f + u_c.r_c) / 2 without keeping K
    # elastic supports store energy too: u^T (K + S) u / 2 = (u.f + u_c.r_c) / 2
    energy = 0.5 * float(x @ f + uc @ r_fixed)
    e_springs = 0.5 * sum(
        s.stiffness * e**2 for s, e, a in zip(model.springs, elong, active, strict=True) if a
    )
    e_springs += 0.5 * sum(
        float(np.einsum("ni,ij,nj->", u[p.nodes], p.matrix, u[p.nodes])) for p in model.supports
    )
    times["post"] = time.perf_counter() - t
    contact = {
        c.name: contact_summary(c, x, a, n_iter)
        for c, a in zip(model.contacts, c_active, strict=True)
    }
    for c, a in zip(model.contacts, c_active, strict=True):
        g = c.gaps(x)[a]
        e_springs += 0.5 * float(c.stiffness * (c.area[a] * g**2).sum())
    forces = {
        s.name: float(s.stiffness * e) if a else 0.0
        for s, e, a in zip(model.springs, elong, active, strict=True)
    }
    return Result(
        model,
        u,
        x[3 * n :].reshape(-1, 3),
        post["strain"],
        post["stress"],
        post["element_strain"],
        post["element_stress"],
        reactions,
        forces,
        {s.name: bool(a) for s, a in zip(model.springs, active, strict=True)},
        energy,
        post["energy"] + e_springs,
        info,
        times,
        peak_rss_mb(),
        n_iter,
        total,
        shared,
        contact,
    )

"""Unilateral contact of a facet set with a flat support: a rigid plane or a flat facet set.

Gauss-point-to-surface penalty contact: at every quadrature point ``q`` of the slave facets
(degree-4 rule, 6 points per TET10 facet) the normal gap is ``g_q = g0_q + n . d_q``, with
``g0_q`` the initial height above the support plane and ``d_q = u_slave(q) - u_master(y_q)``
the relative displacement (``u_master = 0`` for a rigid plane; ``y_q`` the projection of the
point onto the master facets, interpolated with their quadratic basis). A point where the gap
closes (``g_q < 0``) carries the pressure ``p_q = -k g_q`` (``k`` MPa/mm), i.e. the energy
``k a_q g_q^2 / 2`` with ``a_q`` its area weight. ``tangential = "stick"`` also penalises the
tangential relative displacement at contact points (no slip), ``"frictionless"`` does not.
Which points are in contact is found by a semi-smooth Newton loop of linear solves: the
active set of the next step is the set of points whose gap is closed (:func:`update_active`),
and each step is damped by an exact line search on the (convex, piecewise quadratic) penalty
energy (:func:`line_search`). The contact pressure comes from the contact forces themselves,
and their sum balances the load.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from biofoot.errors import InputError

#: default penalty stiffness, MPa/mm: ~130x the soft tissue's E/h (0.45 MPa / 3 mm), so the
#: penetration at a 0.3 MPa peak is 0.015 mm (the penalty error, reported as
#: max_penetration_active_mm); 100 MPa/mm made CG need several times the iterations
PENALTY_MPA_PER_MM = 20.0
#: default largest initial gap (mm) between the lowest slave point and the support
MAX_GAP_MM = 2.0
#: points within this height (mm) above the lowest one start in contact
INITIAL_CONTACT_MM = 2.0
#: default limit of active-set iterations
MAX_ITER = 40
#: a point whose gap is within this of zero (mm) keeps its contact state (ties on round-off)
TIE_MM = 1e-9
#: bisection steps of the line search (step resolution 2^-40)
LINE_SEARCH_STEPS = 40
#: the full step is taken when the energy's slope there is below this fraction of its slope
#: at the start (a curvature condition: 0 would reject an exact step on round-off)
WOLFE_C2 = 1e-3
TANGENTIAL = ("frictionless", "stick")


class ContactError(InputError):
    """The contact cannot be set up or its active set does not converge (message says why)."""


@dataclass(frozen=True)
class Contact:
    """A discretised contact pair.

    Attributes
    ----------
    name : str
    nodes : (q, k) int
        Nodes of each quadrature point: the slave facet's 6, then the master facet's 6 (none
        for a rigid plane).
    weights : (q, k) float
        ``d_q = sum_j weights[q, j] * u[nodes[q, j]]`` (slave basis, minus master basis).
    area : (q,) float
        Area weight of each point, mm^2.
    gap0 : (q,) float
        Initial normal gap, mm (>= 0 above the support).
    points : (q, 3) float
        Point positions, mm.
    normal : (3,) float
        Unit normal of the support, pointing towards the slave body.
    stiffness : float
        Penalty, MPa/mm.
    tangential : str
        ``"frictionless"`` or ``"stick"``.
    max_iter : int
    """

    name: str
    nodes: np.ndarray
    weights: np.ndarray
    area: np.ndarray
    gap0: np.ndarray
    points: np.ndarray
    normal: np.ndarray
    stiffness: float
    tangential: str = "frictionless"
    max_iter: int = MAX_ITER
    facets: np.ndarray | None = None  # (f, 6) slave facets facing the support
    facet_of: np.ndarray | None = None  # (q,) index into facets of each point
    master_facets: np.ndarray | None = None  # (g, 6) master facets (None: rigid plane)
    #: the support plane's point as given, mm (``gap0 = (points - plane_point) . normal -
    #: offset``: the offset is the placement, read by the exporters)
    plane_point: np.ndarray | None = None

    def initial_active(self) -> np.ndarray:
        """Points (q,) bool of the facets with a point within :data:`INITIAL_CONTACT_MM` of
        the lowest one."""
        near = self.gap0 <= self.gap0.min() + INITIAL_CONTACT_MM
        if self.facet_of is None:
            return near
        nf = int(self.facet_of.max()) + 1
        return (np.bincount(self.facet_of, near.astype(float), nf) > 0)[self.facet_of]

    def gaps(self, u: np.ndarray) -> np.ndarray:
        """Normal gap (q,) mm for DOF vector ``u`` (negative: penetration)."""
        d = np.einsum("qk,qkc->qc", self.weights, u.reshape(-1, 3)[self.nodes])
        return self.gap0 + d @ self.normal

    def relative(self, u: np.ndarray) -> np.ndarray:
        """Relative displacement (q, 3) slave - master, mm."""
        return np.einsum("qk,qkc->qc", self.weights, u.reshape(-1, 3)[self.nodes])

    def system(
        self, active: np.ndarray, n_dofs: int, stuck: np.ndarray | None = None
    ) -> tuple[sp.csr_matrix, np.ndarray]:
        """Penalty stiffness (n_dofs, n_dofs) N/mm and load (n_dofs,) N of the active points.

        The normal penalty acts at the ``active`` points (q,) bool. With ``tangential =
        "stick"`` the tangential penalty (no slip from the unloaded state) acts at the
        ``stuck`` points (q,) bool (default: the active ones); ``stuck`` is ignored for a
        frictionless contact.
        """
        n = self.normal
        Nn = np.outer(n, n)
        K = sp.kron(self._point_matrix(active, n_dofs), sp.csr_matrix(Nn), format="csr")
        if self.tangential == "stick":
            st = active if stuck is None else stuck
            if st.any():
                K = K + sp.kron(
                    self._point_matrix(st, n_dofs), sp.csr_matrix(np.eye(3) - Nn), format="csr"
                )
        q = np.flatnonzero(active)
        nd, w, ka = self.nodes[q], self.weights[q], self.stiffness * self.area[q]
        f = np.zeros((n_dofs // 3, 3))
        load = -(ka * self.gap0[q])[:, None] * w  # (q, k)
        np.add.at(f, nd.ravel(), load.ravel()[:, None] * n[None, :])
        return K, f.ravel()

    def _point_matrix(self, sel: np.ndarray, n_dofs: int) -> sp.csr_matrix:
        """Nodal matrix (n_nodes, n_nodes) of ``sum_q k a_q w_q w_q^T`` over the points ``sel``."""
        q = np.flatnonzero(sel)
        nd, w, ka = self.nodes[q], self.weights[q], self.stiffness * self.area[q]
        n_nodes = n_dofs // 3
        k = nd.shape[1]
        rows = np.repeat(nd, k, axis=1).ravel()
        cols = np.tile(nd, (1, k)).ravel()
        vals = (ka[:, None, None] * w[:, :, None] * w[:, None, :]).ravel()
        return sp.csr_matrix((vals, (rows, cols)), shape=(n_nodes, n_nodes))

    def pressure(self, u: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Contact pressure (q,) MPa at the points (compression positive, 0 where inactive)."""
        return np.where(active, -self.stiffness * self.gaps(u), 0.0)


def update_active(contact: Contact, u: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The next active set (q,) bool of a semi-smooth Newton step: the points whose gap is
    closed at ``u`` (``g < 0``), point by point.

    This is the generalised Newton step of the penalty energy ``k a g_-^2 / 2`` (see
    :func:`line_search`): at convergence every active point is in compression and no
    inactive point penetrates. A point within :data:`TIE_MM` of zero keeps its state (exact
    ties would otherwise switch back and forth on round-off).
    """
    g = contact.gaps(u)
    return (g < -TIE_MM) | (active & (g < TIE_MM))


def line_search(
    x: np.ndarray,
    d: np.ndarray,
    matvec,
    f: np.ndarray,
    contacts: tuple,
    springs: tuple = (),
    stuck: list | None = None,
) -> float:
    """Step length ``t`` in (0, 1] minimising the energy along ``x + t d``.

        The energy of the penalty contact problem is convex and piecewise quadratic:
        ``J(x) = x.A x / 2 - f.x + sum_q k a_q min(g_q, 0)^2 / 2 + sum_s k_s max(e_s, 0)^2 / 2``
        (``A`` the stiffness without contact and without the tension-only springs ``springs``,
        which enter through their elongation ``e_s``). Its derivative along ``d`` is piecewise
        linear and increasing: the full Newton step is taken when ``J'(1) <= c |J'(0)|``
    (:data:`WOLFE_C2`: the full step is within round-off or the inexact solve of the minimum, or
    before it), else the root
        of ``J'`` in (0, 1) is found by bisection. Damping the steps this way makes the active
        set loop a globally convergent (semi-smooth) Newton method: the full undamped loop
        oscillated on the phantom foot (hundreds of points in and out per iteration).

        Parameters
        ----------
        x, d : (N,) float
            Current DOF vector and Newton direction, mm (``d`` zero at prescribed DOFs).
        matvec : callable
            ``matvec(v)`` = ``A v`` (N), N.
        f : (N,) float
            Applied loads, N.
        contacts : tuple of Contact
        springs : tuple of Spring
            Tension-only springs.
    """
    from biofoot.fem.springs import spring_elongations

    Ad = matvec(d)
    r0 = float(d @ matvec(x) - d @ f)
    dad = float(d @ Ad)
    parts = []
    for i, c in enumerate(contacts):
        g0 = c.gaps(x)
        parts.append((c.stiffness * c.area, g0, c.gaps(d) - c.gap0))
        if c.tangential == "stick" and stuck is not None and stuck[i].any():
            q = stuck[i]
            n = c.normal
            t0, dt = c.relative(x)[q], c.relative(d)[q]
            t0, dt = t0 - np.outer(t0 @ n, n), dt - np.outer(dt @ n, n)
            ka = c.stiffness * c.area[q]
            r0 += float((ka * (t0 * dt).sum(1)).sum())
            dad += float((ka * (dt * dt).sum(1)).sum())
    if springs:
        e0 = spring_elongations(springs, x)
        de = spring_elongations(springs, d)
        ks = np.array([s.stiffness for s in springs])

    def slope(t: float) -> float:
        v = r0 + t * dad
        for ka, g0, dg in parts:
            v += float((ka * np.minimum(g0 + t * dg, 0.0) * dg).sum())
        if springs:
            v += float((ks * np.maximum(e0 + t * de, 0.0) * de).sum())
        return v

    s0 = slope(0.0)
    if s0 >= 0.0 or slope(1.0) <= -WOLFE_C2 * s0:
        return 1.0  # no descent left (converged) or the full step is (near) the minimum
    lo, hi = 0.0, 1.0
    for _ in range(LINE_SEARCH_STEPS):
        mid = 0.5 * (lo + hi)
        if slope(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return max(0.5 * (lo + hi), 1e-6)


def p2_triangle_basis(lam: np.ndarray) -> np.ndarray:
    """Quadratic triangle basis (k, 6) at barycentric coordinates (k, 3): corners a, b, c,
    then the mid-edge nodes of ab, bc, ca (the facet order of :mod:`biofoot.fem.sets`)."""
    a, b, c = lam[:, 0], lam[:, 1], lam[:, 2]
    return np.stack(
        [a * (2 * a - 1), b * (2 * b - 1), c * (2 * c - 1), 4 * a * b, 4 * b * c, 4 * c * a], 1
    )


def build_contact(
    name: str,
    nodes: np.ndarray,
    slave: np.ndarray,
    point: np.ndarray,
    normal: np.ndarray,
    *,
    master: np.ndarray | None = None,
    stiffness: float = PENALTY_MPA_PER_MM,
    tangential: str = "frictionless",
    max_gap: float = MAX_GAP_MM,
    max_height: float | None = None,
    max_iter: int = MAX_ITER,
    place: bool = True,
) -> Contact:
    """Discretise a slave facet set (f, 6) against a plane or a flat master facet set.

    Parameters
    ----------
    nodes : (n, 3) float
        Mesh nodes, mm.
    slave : (f, 6) int
        Slave facets (outward normals); only those facing the support are kept.
    point, normal : (3,) float
        The support plane (the master's top face when ``master`` is given); ``normal`` points
        towards the slave body.
    master : (g, 6) int, optional
        Flat facets of the support body lying in the plane; None for a rigid plane.
    max_gap : float
        The lowest slave point must be within this distance of the plane, mm.
    max_height : float, optional
        Slave points higher than this above the plane are left out (mm; default all).
    place : bool
        Place the body on the support: the gaps are measured from the lowest slave point (the
        body is moved rigidly along the normal until it touches, by at most ``max_gap``).

    Raises
    ------
    ContactError
        The body never reaches the support (gap > max_gap), the slave lies below it, or a
        slave point projects outside the master.
    """
    from biofoot.fem.sets import facet_quadrature

    if tangential not in TANGENTIAL:
        raise ContactError(f"contact {name!r}: tangential must be one of {TANGENTIAL}")
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    p0 = np.asarray(point, float)
    N, nA = facet_quadrature(nodes, slave)  # (nq, 6), (f, nq, 3)
    facing = (nA.sum(axis=1) @ n) < 0  # outward normal against the support normal
    slave, nA = slave[facing], nA[facing]
    if len(slave) == 0:
        raise ContactError(f"contact {name!r}: no slave facet faces the support")
    x = np.einsum("qa,fai->fqi", N, nodes[slave])  # (f, nq, 3)
    gap = (x - p0) @ n
    low = float(gap.min())
    if low > max_gap:
        raise ContactError(
            f"contact {name!r}: the body never reaches the support: its lowest point is "
            f"{low:.2f} mm above it, more than max_gap = {max_gap} mm"
        )
    if low < -max_gap:
        raise ContactError(
            f"contact {name!r}: the body starts {-low:.2f} mm below the support "
            f"(more than max_gap = {max_gap} mm): place it on the support"
        )
    if place:
        gap = gap - low
    keep = np.ones(gap.shape, bool) if max_height is None else gap <= max_height
    f_idx, q_idx = np.nonzero(keep)
    pts = x[f_idx, q_idx]
    area = np.linalg.norm(nA[f_idx, q_idx], axis=-1)
    sn, sw = slave[f_idx], N[q_idx]
    if master is None:
        cnodes, cw = sn, sw
    else:
        mn, mw = _project(nodes, master, pts - np.outer(gap[f_idx, q_idx], n), name)
        cnodes, cw = np.hstack([sn, mn]), np.hstack([sw, -mw])
    return Contact(
        name,
        cnodes.astype(np.int64),
        cw,
        area,
        gap[f_idx, q_idx],
        pts,
        n,
        float(stiffness),
        tangential,
        int(max_iter),
        slave,
        f_idx,
        None if master is None else np.asarray(master, np.int64),
        p0,
    )


def _project(nodes, master, y, name):
    """Master facet nodes (k, 6) and quadratic basis values (k, 6) at points y (k, 3)."""
    from scipy.spatial import cKDTree

    c = nodes[master[:, :3]]  # (g, 3, 3)
    tree = cKDTree(c.mean(axis=1))
    _, cand = tree.query(y, k=min(12, len(master)))
    cand = np.atleast_2d(cand.T).T if cand.ndim == 1 else cand
    best = np.full(len(y), -1)
    best_lam = np.zeros((len(y), 3))
    best_err = np.full(len(y), np.inf)
    for j in range(cand.shape[1]):
        t = c[cand[:, j]]
        lam = _barycentric(t, y)
        err = np.maximum(-lam.min(axis=1), 0.0)
        better = err < best_err - 1e-15
        best[better], best_lam[better], best_err[better] = cand[better, j], lam[better], err[better]
    if np.any(best_err > 1e-6):
        i = int(np.argmax(best_err))
        raise ContactError(
            f"contact {name!r}: slave point {np.round(y[i], 2).tolist()} mm projects outside "
            "the support surface: make the support larger than the footprint"
        )
    lam = np.clip(best_lam, 0.0, 1.0)
    lam /= lam.sum(axis=1, keepdims=True)
    return master[best], p2_triangle_basis(lam)


def _barycentric(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (k, 3) of points y (k, 3) in triangles t (k, 3, 3) (projected)."""
    e1, e2, d = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0], y - t[:, 0]
    a11, a12, a22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    b1, b2 = (d * e1).sum(1), (d * e2).sum(1)
    det = a11 * a22 - a12 * a12
    v = (a22 * b1 - a12 * b2) / det
    w = (a11 * b2 - a12 * b1) / det
    return np.stack([1 - v - w, v, w], axis=1)


def contact_summary(contact: Contact, u: np.ndarray, active: np.ndarray, iterations: int) -> dict:
    """The checks and totals of a solved contact (N, mm, kPa; JSON-ready)."""
    g = contact.gaps(u)
    p = contact.pressure(u, active)
    a = contact.area
    force_n = float((a * p).sum())
    cop = (a * p) @ contact.points / force_n if force_n > 0 else np.full(3, np.nan)
    rel = contact.relative(u)
    t = rel - np.outer(rel @ contact.normal, contact.normal)
    inactive = ~active
    return {
        "tangential": contact.tangential,
        "stiffness_MPa_per_mm": contact.stiffness,
        "active_set_iterations": int(iterations),
        "points": len(g),
        "active_points": int(active.sum()),
        "normal_force_N": force_n,
        "area_mm2": float(a[active].sum()),
        "peak_pressure_kPa": float(p.max() * 1e3) if len(p) else 0.0,
        "min_pressure_kPa": float(p[active].min() * 1e3) if active.any() else 0.0,
        "min_facet_pressure_kPa": _min_facet_pressure(contact, p, active) * 1e3,
        "max_penetration_active_mm": float(max(-g[active].min(), 0.0)) if active.any() else 0.0,
        "max_penetration_inactive_mm": float(max(-g[inactive].min(), 0.0))
        if inactive.any()
        else 0.0,
        "max_slip_mm": float(np.linalg.norm(t[active], axis=1).max()) if active.any() else 0.0,
        "centre_of_pressure_mm": cop.tolist(),
    }


def _min_facet_pressure(contact: Contact, p: np.ndarray, active: np.ndarray) -> float:
    """Smallest area-weighted mean pressure (MPa) over the active slave facets."""
    if not active.any():
        return 0.0
    if contact.facet_of is None:
        return float(p[active].min())
    nf = int(contact.facet_of.max()) + 1
    a = contact.area * active
    pm = np.bincount(contact.facet_of, p * a, nf) / np.maximum(
        np.bincount(contact.facet_of, a, nf), 1e-300
    )
    on = np.bincount(contact.facet_of, a, nf) > 0
    return float(pm[on].min())

"""Tet mesh quality: dihedral angles, scaled Jacobian, element counts per region, a PNG.

Definitions (linear tets, corner nodes of TET10 alike):

- dihedral angle: the angle between the two faces at each of the six edges (degrees);
  a regular tet has 70.53 deg everywhere, a sliver has angles near 0 and 180.
- scaled Jacobian: at each corner the triple product of its three edge vectors divided by
  the product of their lengths, times sqrt(2) so a regular tet scores 1; the element's value
  is the minimum over its corners (negative = inverted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from biofoot.errors import InputError

#: Edges (node pairs) of a tet and, for each, the two faces' opposite nodes.
_EDGES = ((0, 1, 2, 3), (0, 2, 1, 3), (0, 3, 1, 2), (1, 2, 0, 3), (1, 3, 0, 2), (2, 3, 0, 1))
#: sqrt(2): scaled Jacobian of a regular tet's corner is 1/sqrt(2) before scaling.
_SJ_SCALE = np.sqrt(2.0)


def dihedral_angles(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Dihedral angles (m, 6) in degrees of linear tets (m, >=4) with nodes (n, 3) mm."""
    p = nodes[tets[:, :4]]
    out = np.zeros((len(tets), 6))
    for k, (a, b, c, d) in enumerate(_EDGES):
        e = p[:, b] - p[:, a]
        n1 = np.cross(e, p[:, c] - p[:, a])
        n2 = np.cross(e, p[:, d] - p[:, a])
        cosang = np.einsum("ij,ij->i", n1, n2) / np.maximum(
            np.linalg.norm(n1, axis=1) * np.linalg.norm(n2, axis=1), 1e-300
        )
        out[:, k] = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    return out


def scaled_jacobian(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Scaled Jacobian (m,) of linear tets: 1 regular, 0 degenerate, < 0 inverted."""
    p = nodes[tets[:, :4]]
    # every corner's edge triple product equals 6 V (signed volume) in magnitude
    six_v = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    worst = np.zeros(len(tets))
    for i in range(4):
        e = p[:, [j for j in range(4) if j != i]] - p[:, [i]]
        worst = np.maximum(worst, np.prod(np.linalg.norm(e, axis=2), axis=1))
    return _SJ_SCALE * six_v / np.maximum(worst, 1e-300)


#: Tets whose scaled Jacobian is below this also get the sliver repairs (5x the default
#: threshold): a cap or needle tet can keep its dihedral angles above
#: :data:`PUSH_BELOW_DEG` while its scaled Jacobian fails (VHF right foot after the session-8
#: segmentation: 0.104 deg, scaled Jacobian < 1e-4).
REPAIR_BELOW_SJ = 5e-4


def _star_quality(nodes: np.ndarray, tets: np.ndarray, dih_ref: float) -> float:
    """The worst of the smallest dihedral angle (over ``dih_ref`` deg) and the smallest scaled
    Jacobian (over :data:`REPAIR_BELOW_SJ`) of ``tets``: the quantity the repairs raise;
    -inf when a tet inverts."""
    sj = scaled_jacobian(nodes, tets).min()
    if sj <= 0:
        return -np.inf
    return float(min(dihedral_angles(nodes, tets).min() / dih_ref, sj / REPAIR_BELOW_SJ))


def _bad(nodes: np.ndarray, tets: np.ndarray, below_deg: float) -> np.ndarray:
    """Tets under either repair threshold."""
    return (dihedral_angles(nodes, tets).min(axis=1) < below_deg) | (
        scaled_jacobian(nodes, tets) < REPAIR_BELOW_SJ
    )


def relocate_slivers(
    nodes: np.ndarray,
    tets: np.ndarray,
    region: np.ndarray,
    min_dihedral_deg: float = 1.0,
    passes: int = 5,
) -> tuple[np.ndarray, int]:
    """Move free nodes of sliver tets to improve the worst element around them.

    Tets (m, 4) with a dihedral angle below ``min_dihedral_deg`` are repaired by relocating
    their nodes that lie on no boundary (outer surface or region interface, which must stay
    put) towards the mean of their edge neighbours; a move is kept only when the smallest
    dihedral angle of the node's star improves and no tet inverts (a guarded Laplacian
    smoothing, the usual local sliver repair). Nodes in mm.

    Returns
    -------
    nodes : (n, 3) float
        Repaired copy of ``nodes``.
    moved : int
        Number of node moves kept.
    """
    nodes = np.array(nodes, float)
    t4 = np.asarray(tets)[:, :4]
    faces = np.sort(
        np.concatenate([t4[:, [0, 1, 2]], t4[:, [0, 1, 3]], t4[:, [0, 2, 3]], t4[:, [1, 2, 3]]]),
        axis=1,
    )
    reg4 = np.tile(np.asarray(region), 4)
    uf, idx, cnt = np.unique(faces, axis=0, return_inverse=True, return_counts=True)
    idx = idx.ravel()
    rmin = np.full(len(uf), np.iinfo(np.int64).max)
    rmax = np.full(len(uf), np.iinfo(np.int64).min)
    np.minimum.at(rmin, idx, reg4)
    np.maximum.at(rmax, idx, reg4)
    fixed = np.zeros(len(nodes), bool)
    fixed[uf[(cnt == 1) | (rmin != rmax)].ravel()] = True
    fixed[np.setdiff1d(np.arange(len(nodes)), t4.ravel())] = True
    # node -> tets incidence (CSR rows: the star of each node)
    m = len(t4)
    star_of = sp.csr_matrix(
        (np.ones(4 * m, bool), (t4.ravel(), np.repeat(np.arange(m), 4))), shape=(len(nodes), m)
    )
    moved = 0
    for _ in range(passes):
        bad = np.flatnonzero(_bad(nodes, t4, min_dihedral_deg))
        cand = np.unique(t4[bad])
        cand = cand[~fixed[cand]]
        if len(cand) == 0:
            break
        for v in cand:
            star = star_of.indices[star_of.indptr[v] : star_of.indptr[v + 1]]
            nb = np.setdiff1d(np.unique(t4[star]), [v])
            old = nodes[v].copy()
            best, best_q = None, _star_quality(nodes, t4[star], min_dihedral_deg)
            for w in (1.0, 0.5, 0.25):
                nodes[v] = old + w * (nodes[nb].mean(axis=0) - old)
                q = _star_quality(nodes, t4[star], min_dihedral_deg)
                if q > best_q:
                    best, best_q = nodes[v].copy(), q
            nodes[v] = old if best is None else best
            moved += best is not None
    return nodes, moved


#: Tets whose smallest dihedral angle is below this (deg) get the boundary-node repair of
#: :func:`push_slivers` (5x the default threshold: only elements at risk of failing it).
PUSH_BELOW_DEG = 0.1
#: Largest move of a boundary node by :func:`push_slivers` (mm): a twentieth of the 1 mm CT
#: voxel, far below the segmentation's own uncertainty.
PUSH_MAX_MM = 0.05
#: Trial steps of :func:`push_slivers`, fractions of :data:`PUSH_MAX_MM`.
PUSH_STEPS = (0.1, 0.2, 0.4, 0.7, 1.0)


def push_slivers(
    nodes: np.ndarray,
    tets: np.ndarray,
    below_deg: float = PUSH_BELOW_DEG,
    max_move_mm: float = PUSH_MAX_MM,
    passes: int = 3,
    frozen: np.ndarray | None = None,
) -> tuple[np.ndarray, int, float]:
    """Repair slivers whose nodes all lie on surfaces by tiny moves off the sliver's plane.

    A sliver on a surface (typically two nearly coplanar surface triangles of a bone or the
    skin and the flat tet Delaunay puts over their shared edge) has no free node for
    :func:`relocate_slivers`. Each of its nodes is tried at a few distances up to
    ``max_move_mm`` along the normal of the opposite face (the direction that thickens the
    tet); the move giving the best smallest dihedral angle over the node's star is kept if it
    improves it and inverts nothing. The node is shared by every region around it, so the
    mesh stays conforming; a surface moves by at most ``max_move_mm``. Deterministic (nodes
    visited in increasing id order).

    Parameters
    ----------
    nodes : (n, 3) float
        mm.
    tets : (m, 4) int
        Positively oriented linear tets.
    frozen : (k,) int, optional
        Node ids that must not move (e.g. on a planar support face).

    Returns
    -------
    nodes : (n, 3) float
        Repaired copy.
    moved : int
        Node moves kept.
    max_move : float
        Largest distance (mm) a node ended from where it started.
    """
    start = np.asarray(nodes, float)
    nodes = start.copy()
    t4 = np.asarray(tets)[:, :4]
    m = len(t4)
    star_of = sp.csr_matrix(
        (np.ones(4 * m, bool), (t4.ravel(), np.repeat(np.arange(m), 4))), shape=(len(nodes), m)
    )
    locked = np.zeros(len(nodes), bool)
    if frozen is not None:
        locked[np.asarray(frozen, np.int64)] = True
    moved = 0
    for _ in range(passes):
        bad = np.flatnonzero(_bad(nodes, t4, below_deg))
        if len(bad) == 0:
            break
        for e in bad:
            if not _bad(nodes, t4[[e]], below_deg)[0]:
                continue  # fixed by an earlier move
            for j in range(4):
                v = int(t4[e, j])
                if locked[v]:
                    continue
                opp = t4[e, [k for k in range(4) if k != j]]
                n = np.cross(nodes[opp[1]] - nodes[opp[0]], nodes[opp[2]] - nodes[opp[0]])
                norm = np.linalg.norm(n)
                if norm == 0:
                    continue
                # (opp0, opp1, opp2) ordered as in a positive tet: +n points to the node's side
                if np.dot(n, nodes[v] - nodes[opp[0]]) < 0:
                    n = -n
                n /= norm
                star = star_of.indices[star_of.indptr[v] : star_of.indptr[v + 1]]
                old = nodes[v].copy()
                best, best_q = None, _star_quality(nodes, t4[star], below_deg)
                for f in PUSH_STEPS:
                    cand = old + f * max_move_mm * n
                    if np.linalg.norm(cand - start[v]) > max_move_mm:
                        continue
                    nodes[v] = cand
                    q = _star_quality(nodes, t4[star], below_deg)
                    if q > best_q:
                        best, best_q = cand, q
                nodes[v] = old if best is None else best
                moved += best is not None
                if not _bad(nodes, t4[[e]], below_deg)[0]:
                    break
    max_move = float(np.linalg.norm(nodes - start, axis=1).max(initial=0.0))
    return nodes, moved, max_move


@dataclass(frozen=True)
class QualityThresholds:
    """Limits a mesh must meet to be solved (degrees, dimensionless).

    The defaults reject degenerate and inverted elements only: Gmsh meshes of the foot have
    their worst element near 0.3 deg (at the decimated bone and skin surfaces) while 99 % of
    the elements have all dihedral angles above ~5 deg (measured on the phantom).
    """

    min_dihedral_deg: float = 0.02
    min_scaled_jacobian: float = 1e-4


def quality_report(mesh, thresholds: QualityThresholds | None = None) -> dict:
    """Quality figures of a :class:`~biofoot.model.mesh.FootMesh` as a JSON-ready dict.

    Keys: ``elements``, ``nodes``, ``per_region``, ``min_dihedral_deg``, ``dihedral_p1_deg``
    (1st percentile of each element's smallest angle), ``max_dihedral_deg``,
    ``scaled_jacobian`` (min, p1, median) and its histogram (10 bins over [0, 1]),
    ``passes`` and ``thresholds``.
    """
    th = thresholds or QualityThresholds()
    dih = dihedral_angles(mesh.nodes, mesh.elements)
    sj = scaled_jacobian(mesh.nodes, mesh.elements)
    mins = dih.min(axis=1)
    hist, edges = np.histogram(np.clip(sj, 0, 1), bins=10, range=(0, 1))
    rep = {
        "elements": len(mesh.elements),
        "nodes": len(mesh.nodes),
        "per_region": mesh.counts(),
        "min_dihedral_deg": round(float(mins.min()), 3),
        "dihedral_p1_deg": round(float(np.percentile(mins, 1)), 3),
        "max_dihedral_deg": round(float(dih.max()), 3),
        "scaled_jacobian": {
            "min": round(float(sj.min()), 4),
            "p1": round(float(np.percentile(sj, 1)), 4),
            "median": round(float(np.median(sj)), 4),
            "hist_counts": hist.tolist(),
            "hist_edges": np.round(edges, 2).tolist(),
        },
        "thresholds": {
            "min_dihedral_deg": th.min_dihedral_deg,
            "min_scaled_jacobian": th.min_scaled_jacobian,
        },
    }
    rep["passes"] = bool(mins.min() >= th.min_dihedral_deg and sj.min() >= th.min_scaled_jacobian)
    return rep


def check_quality(report: dict) -> None:
    """Raise InputError when a quality report fails its thresholds (values named)."""
    if not report["passes"]:
        th = report["thresholds"]
        raise InputError(
            f"mesh fails quality thresholds: min dihedral {report['min_dihedral_deg']} deg "
            f"(need >= {th['min_dihedral_deg']}), min scaled Jacobian "
            f"{report['scaled_jacobian']['min']} (need >= {th['min_scaled_jacobian']})"
        )


def quality_figure(mesh):
    """The figure of :func:`quality_png` (not saved)."""
    from biofoot.viz import rules

    dih = dihedral_angles(mesh.nodes, mesh.elements).min(axis=1)
    sj = scaled_jacobian(mesh.nodes, mesh.elements)
    counts = mesh.counts()
    fig, ax = rules.new_figure(15, 4.6, ncols=3, dpi=90)
    ax[0].hist(dih, bins=60, range=(0, 75), color="tab:blue")
    ax[0].set(xlabel="smallest dihedral angle per element (°)", ylabel="elements", yscale="log")
    ax[1].hist(np.clip(sj, -0.1, 1), bins=55, range=(-0.1, 1), color="tab:green")
    ax[1].set(xlabel="scaled Jacobian (1 = regular tet)", ylabel="elements", yscale="log")
    names = list(counts)
    ax[2].barh([n.replace("_", " ") for n in names], [counts[n] for n in names], color="tab:gray")
    ax[2].set(xlabel="elements per region", xscale="log")
    ax[2].tick_params(axis="y", labelsize=7)
    fig.suptitle(
        f"mesh quality: {len(mesh.elements)} tets, {len(mesh.nodes)} nodes; smallest dihedral "
        f"{dih.min():.2f}°, smallest scaled Jacobian {sj.min():.3f}"
    )
    return fig


def quality_png(path, mesh) -> None:
    """Histograms of the smallest dihedral angle and the scaled Jacobian, and counts per region."""
    from biofoot.viz import rules

    rules.save(quality_figure(mesh), path, dpi=90)


def require(ok: bool, message: str) -> None:
    """Raise InputError(message) unless ``ok``."""
    if not ok:
        raise InputError(message)

"""Strain, stress, von Mises, principal stresses and strain energy from a TET10 displacement.

Voigt order everywhere: xx, yy, zz, yz, xz, xy. Strains use engineering shear (gamma = 2 eps).
"""

from __future__ import annotations

import numpy as np

from biofoot.fem.assembly import BATCH, basis_at, gradients, lame, reference_basis

#: reference coordinates of the ten TET10 nodes (meshio / skfem ElementTetP2 order)
TET10_REF_NODES = np.array(
    [
        [0, 0, 0],
        [1, 0, 0],
        [0, 1, 0],
        [0, 0, 1],
        [0.5, 0, 0],
        [0.5, 0.5, 0],
        [0, 0.5, 0],
        [0, 0, 0.5],
        [0.5, 0, 0.5],
        [0, 0.5, 0.5],
    ],
    dtype=float,
)
VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def strain_stress(
    grad_u: np.ndarray, lam: np.ndarray, mu: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Voigt strain and stress (..., 6) from displacement gradients (..., 3, 3).

    ``lam`` and ``mu`` broadcast against the leading axes of ``grad_u``.
    """
    eps = 0.5 * (grad_u + np.swapaxes(grad_u, -1, -2))
    tr = np.trace(eps, axis1=-2, axis2=-1)
    sig = 2 * mu[..., None, None] * eps + (lam * tr)[..., None, None] * np.eye(3)
    ev = np.stack([eps[..., i, j] * (1 if i == j else 2) for i, j in VOIGT], axis=-1)
    sv = np.stack([sig[..., i, j] for i, j in VOIGT], axis=-1)
    return ev, sv


def von_mises(s: np.ndarray) -> np.ndarray:
    """Von Mises stress (...,) of Voigt stresses (..., 6), MPa."""
    xx, yy, zz, yz, xz, xy = np.moveaxis(s, -1, 0)
    return np.sqrt(
        0.5 * ((xx - yy) ** 2 + (yy - zz) ** 2 + (zz - xx) ** 2) + 3 * (yz**2 + xz**2 + xy**2)
    )


def principal(s: np.ndarray) -> np.ndarray:
    """Principal stresses (..., 3), descending, of Voigt stresses (..., 6)."""
    xx, yy, zz, yz, xz, xy = np.moveaxis(s, -1, 0)
    T = np.stack(
        [np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)], -2
    )
    return np.linalg.eigvalsh(T)[..., ::-1]


def recover(
    nodes: np.ndarray, elements: np.ndarray, u: np.ndarray, E: np.ndarray, nu: np.ndarray
) -> dict[str, np.ndarray]:
    """Element and nodal strain/stress and the integrated strain energy.

    Parameters
    ----------
    nodes : (n, 3) float, mm
    elements : (m, 10) int
    u : (n, 3) float
        Nodal displacements, mm.
    E, nu : (m,) float

    Returns
    -------
    dict with ``element_strain`` (m, 6), ``element_stress`` (m, 6) MPa (mean over quadrature
    points), ``strain`` (n, 6) and ``stress`` (n, 6) (average of the element values at each
    node), ``energy`` (N mm, integral of sigma : eps / 2).
    """
    lam, mu = lame(E, nu)
    _, dNq, w = reference_basis()
    _, dNn = basis_at(TET10_REF_NODES)
    m, n = len(elements), len(nodes)
    el_eps, el_sig = np.zeros((m, 6)), np.zeros((m, 6))
    nod_eps, nod_sig, count = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros(n)
    energy = 0.0
    for s in range(0, m, BATCH):
        el = elements[s : s + BATCH]
        x, ue = nodes[el], u[el]
        lm, mm = lam[s : s + BATCH], mu[s : s + BATCH]
        G, det = gradients(x, dNq)  # (c, nq, 10, 3)
        gu = np.einsum("cqaj,cai->cqij", G, ue)
        eq, sq = strain_stress(gu, lm[:, None], mm[:, None])
        vol = det * w  # (c, nq)
        el_eps[s : s + BATCH] = np.einsum("cqk,cq->ck", eq, vol) / vol.sum(1, keepdims=True)
        el_sig[s : s + BATCH] = np.einsum("cqk,cq->ck", sq, vol) / vol.sum(1, keepdims=True)
        # sigma : eps with engineering shear = sum of Voigt products
        energy += 0.5 * float(np.einsum("cqk,cqk,cq->", sq, eq, vol))
        Gn, _ = gradients(x, dNn)  # (c, 10, 10, 3)
        gn = np.einsum("cqaj,cai->cqij", Gn, ue)
        en, sn = strain_stress(gn, lm[:, None], mm[:, None])
        idx = el.ravel()
        for k in range(6):
            nod_eps[:, k] += np.bincount(idx, en[..., k].ravel(), n)
            nod_sig[:, k] += np.bincount(idx, sn[..., k].ravel(), n)
        count += np.bincount(idx, minlength=n)
    c = np.maximum(count, 1)[:, None]
    return {
        "element_strain": el_eps,
        "element_stress": el_sig,
        "strain": nod_eps / c,
        "stress": nod_sig / c,
        "energy": energy,
    }

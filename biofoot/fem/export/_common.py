"""The solver-neutral content of an exported model: nodes, element blocks, couplings, springs.

Node ids in a :class:`Deck` are 0-based; the writers add 1. Nodes: the mesh nodes, then the
anchors, then one reference node per spring end on a set, then the ground nodes of the
elastic supports, then one reference node per rigid body.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from biofoot.fem.model import Model

#: length (mm) of the ground springs that model an elastic support (any length gives the same
#: linear stiffness; 10 mm keeps the ground nodes near the model)
GROUND_SPRING_MM = 10.0
#: coupling weights below this fraction of the largest are dropped (TET10 corner nodes of a
#: flat facet set carry exactly zero area weight)
WEIGHT_EPS = 1e-12


@dataclass(frozen=True)
class Spring:
    """An axial spring between nodes ``a`` and ``b`` (0-based), ``k`` N/mm."""

    name: str
    a: int
    b: int
    k: float
    tension_only: bool


@dataclass(frozen=True)
class Coupling:
    """``u[ref] = sum(weights * u[nodes])`` for x, y and z (a distributing coupling)."""

    name: str
    ref: int
    nodes: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class Deck:
    """Everything a writer needs, in solver-neutral arrays (mm, N, MPa)."""

    name: str
    nodes: np.ndarray  # (N, 3)
    n_mesh_nodes: int
    blocks: dict[str, np.ndarray]  # region name -> element ids (0-based, into elements)
    elements: np.ndarray  # (m, 10) mesh connectivity (meshio / C3D10 / tet10 order)
    materials: dict[str, tuple[float, float]]  # material -> (E MPa, nu)
    section: dict[str, str]  # region -> material
    rigid: dict[str, int]  # rigid region -> its reference node
    fixed: np.ndarray  # (k,) prescribed DOF ids (3 * node + component)
    fixed_values: np.ndarray  # (k,) mm
    forces: np.ndarray  # (N, 3) nodal forces, N
    couplings: tuple[Coupling, ...]
    springs: tuple[Spring, ...]
    ground: np.ndarray  # (g,) ground nodes (all components fixed)
    landmarks: dict[str, int]  # name -> node (spring-end reference nodes, anchors)
    contacts: tuple[str, ...] = ()  # names of the model's contact pairs (not exported)


def refuse_contacts(deck: Deck, fmt: str) -> None:
    """Raise NotImplementedError naming the contact pairs (penalty Gauss-point contact has no
    like-for-like counterpart in ``fmt``)."""
    if deck.contacts:
        raise NotImplementedError(
            f"contact pair(s) {', '.join(deck.contacts)}: biofoot's penalty Gauss-point "
            f"contact has no like-for-like {fmt} keyword here; export the bonded model "
            '(mesh stage support = "bonded") or the model without [[contact]]'
        )


def safe_name(name: str) -> str:
    """A set/material name both Abaqus and FEBio accept: letters, digits, underscores."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return s if s and s[0].isalpha() else f"R_{s}"


def deck_of(model: Model, spring_active: dict[str, bool] | None = None) -> Deck:
    """Collect the exported content of ``model`` (see the module docstring for node order)."""
    mesh = model.mesh
    n = mesh.n_nodes
    pts = [mesh.nodes] + [a.at[None, :] for a in model.anchors]
    next_id = n + len(model.anchors)
    couplings, springs, landmarks = [], [], {}
    for k, a in enumerate(model.anchors):
        landmarks[f"anchor_{a.name}"] = n + k
    ends: dict[tuple, int] = {}
    for s in model.springs:
        if spring_active is not None and not spring_active.get(s.name, True):
            continue
        ids = []
        for label, end in (("a", s.a), ("b", s.b)):
            if len(end.nodes) == 1 and end.weights[0] == 1.0:
                ids.append(int(end.nodes[0]))
                continue
            key = (tuple(end.nodes.tolist()), tuple(np.round(end.weights, 15).tolist()))
            if key not in ends:  # one reference node per distinct patch
                w = end.weights
                keep = np.abs(w) > WEIGHT_EPS * np.abs(w).max()
                couplings.append(
                    Coupling(f"{s.name}_{label}", next_id, end.nodes[keep], w[keep] / w[keep].sum())
                )
                pts.append(end.point[None, :])
                ends[key] = next_id
                landmarks[f"{s.name}_{label}"] = next_id
                next_id += 1
            ids.append(ends[key])
        tension = s.tension_only and spring_active is None
        springs.append(Spring(s.name, ids[0], ids[1], float(s.stiffness), tension))
    ground = []
    for sup in model.supports:
        lam, vec = np.linalg.eigh(sup.matrix)
        for j in np.flatnonzero(lam > 1e-12 * max(lam.max(), 1e-300)):
            g = mesh.nodes[sup.nodes] + GROUND_SPRING_MM * vec[:, j][None, :]
            gid = next_id + np.arange(len(sup.nodes))
            pts.append(g)
            ground.append(gid)
            springs += [
                Spring(f"{sup.name}_{j}_{i}", int(a), int(b), float(lam[j]), False)
                for i, (a, b) in enumerate(zip(sup.nodes, gid, strict=True))
            ]
            next_id += len(sup.nodes)
    blocks, section, materials, rigid = {}, {}, {}, {}
    for rname, rid in sorted(mesh.region_names.items(), key=lambda kv: kv[1]):
        idx = np.flatnonzero(mesh.region == rid)
        if len(idx) == 0:
            continue
        blocks[rname] = idx
        mat = model.region_material.get(rname, f"mat_{rname}")
        E, nu = float(model.E[idx[0]]), float(model.nu[idx[0]])
        if not (np.all(model.E[idx] == E) and np.all(model.nu[idx] == nu)):
            mat = f"{mat}_{rname}"  # per-element values differ from the material: own section
        materials.setdefault(mat, (E, nu))
        section[rname] = mat
    for b, rname in enumerate(model.rigid_names):
        nodes = np.unique(mesh.elements[model.rigid_body == b])
        pts.append(mesh.nodes[nodes].mean(axis=0)[None, :])
        rigid[rname] = next_id
        next_id += 1
    nodes = np.vstack(pts)
    forces = np.zeros((len(nodes), 3))
    forces[: n + len(model.anchors)] = model.f.reshape(-1, 3)
    return Deck(
        model.name,
        nodes,
        n,
        blocks,
        mesh.elements,
        materials,
        section,
        rigid,
        np.asarray(model.fixed_dofs, np.int64),
        np.asarray(model.fixed_values, float),
        forces,
        tuple(couplings),
        tuple(springs),
        np.concatenate(ground) if ground else np.zeros(0, np.int64),
        landmarks,
        tuple(c.name for c in model.contacts),
    )

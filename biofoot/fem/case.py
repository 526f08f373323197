"""FE case files (TOML, schema in docs/fe_case.md) -> :class:`~biofoot.fem.model.Model`."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from biofoot.config import Table, safe_name
from biofoot.errors import ConfigError, InputError
from biofoot.fem.assembly import body_load, check_elements
from biofoot.fem.materials import KG_M3_TO_T_MM3, Material, load_material_set, parse_materials
from biofoot.fem.mesh import TetMesh, load_mesh
from biofoot.fem.model import (
    AXES,
    Anchor,
    Model,
    SolverOptions,
    Spring,
    SpringEnd,
    Support,
    add_facet_traction,
    add_set_force,
    dofs_of,
    merge_constraints,
    normal_axis,
)
from biofoot.fem.sets import Selection, face_table, node_weights, select

log = logging.getLogger(__name__)

SOLVER_NAMES = ("auto", "amg", "pmg", "sa", "direct", "cg")
LOAD_KINDS = ("force", "nodal", "traction", "pressure", "gravity", "body_force")
#: standard gravity, mm/s^2
GRAVITY = (0.0, 0.0, -9810.0)


@dataclass(frozen=True)
class Case:
    """A parsed case file; mesh-dependent parts (sets, BCs, loads) are parsed by build_model."""

    path: Path
    name: str
    mesh_file: Path | None
    region_data: str
    scale: float
    materials: dict[str, Material]
    regions: dict[str, str]
    solver: SolverOptions
    write_vtu: bool
    rest: dict[str, Any] = field(default_factory=dict)


def read_case(path: str | os.PathLike[str]) -> Case:
    """Read and check the mesh-independent part of a case file."""
    path = Path(path)
    top = Table.from_file(path)
    info = top.table("case", {})
    name = info.string("name", path.stem)
    if info.has("name"):
        safe_name(name, f"{info.where}: key 'name'")  # it becomes out/<name>/solve
    info.string("description", "")
    info.done()
    mt = top.table("mesh")
    if mt.has("file") == mt.has("box"):
        raise ConfigError(f"{mt.where}: give exactly one of 'file' or [mesh.box]")
    mesh_file = mt.path("file", None, must_exist=True)
    box = mt.raw("box", None)
    names_t = mt.table("regions", {})
    region_ids = {k: names_t.number(k, integer=True) for k in list(names_t.keys())}
    names_t.done()
    region_data = mt.string("region_data", "region")
    scale = mt.number("scale", 1.0, check=lambda v: v > 0, expect="> 0")
    mt.done()
    materials: dict[str, Material] = {}
    mats = top.table("materials", {})
    set_path = mats.path("set", None, must_exist=True)
    if set_path is not None:
        materials.update(load_material_set(set_path))
    if mats.has("inline"):
        materials.update(parse_materials(mats.table("inline")))
    mats.done()
    rt = top.table("regions")
    regions = {k: rt.string(k) for k in list(rt.keys())}
    rt.done()
    for reg, mat in regions.items():
        if mat not in materials:
            known = ", ".join(sorted(materials)) or "none defined"
            raise ConfigError(
                f"{rt.where}: region {reg!r} uses unknown material {mat!r}; known: {known}"
            )
    st = top.table("solver", {})
    solver = SolverOptions(
        st.string("name", "auto", choices=SOLVER_NAMES),
        st.number("tol", 1e-8, check=lambda v: 0 < v < 1, expect="in (0, 1)"),
        st.number("maxiter", 1000, integer=True, check=lambda v: v > 0, expect="> 0"),
        st.boolean("nullspace", True),
        st.boolean("region_modes", False),
        st.boolean("deflate", False),
    )
    st.done()
    ot = top.table("output", {})
    write_vtu = ot.boolean("vtu", True)
    ot.done()
    rest = {k: top.raw(k, None) for k in ("sets", "anchors", "spring", "bc", "load", "contact")}
    rest["box"] = box
    rest["region_ids"] = region_ids
    top.done()
    return Case(
        path, name, mesh_file, region_data, scale, materials, regions, solver, write_vtu, rest
    )


def _where(case: Case, section: str) -> str:
    return f"{case.path} [{section}]"


def _list_of_tables(case: Case, key: str) -> list[Table]:
    v = case.rest.get(key)
    if v is None:
        return []
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise ConfigError(f"{case.path}: '{key}' must be an array of tables ([[{key}]])")
    return [
        Table(x, where=f"{case.path} [[{key}]] #{i + 1}", base=case.path.parent)
        for i, x in enumerate(v)
    ]


def _components(t: Table, key: str) -> list[int]:
    v = t.raw(key)
    if v == "all":
        return [0, 1, 2]
    if not isinstance(v, list) or not all(c in AXES for c in v):
        raise ConfigError(
            f'{t.where}: \'{key}\' must be "all" or a list of "x", "y", "z"; got {v!r}'
        )
    return sorted({AXES.index(c) for c in v})


def build_model(case: Case | str | os.PathLike[str], mesh: TetMesh | None = None) -> Model:
    """Load the mesh of a case (unless given), select sets, assemble loads and constraints."""
    if not isinstance(case, Case):
        case = read_case(case)
    if mesh is None and case.mesh_file is None:
        from biofoot.fem.generate import mesh_from_table

        mesh = mesh_from_table(Table(case.rest["box"], where=f"{case.path} [mesh.box]"))
    elif mesh is None:
        mesh = load_mesh(case.mesh_file, case.region_data, case.scale)
    if case.rest.get("region_ids"):
        mesh = _rename_regions(mesh, case.rest["region_ids"], f"{case.path} [mesh.regions]")
    check_elements(mesh.nodes, mesh.elements)
    E, nu, dens, region_material = _element_materials(case, mesh)
    rigid_names = tuple(
        n for n in sorted(mesh.region_names) if case.materials[region_material[n]].rigid
    )
    rigid_body = None
    if rigid_names:
        rigid_body = -np.ones(mesh.n_elements, np.int64)
        for b, n in enumerate(rigid_names):
            rigid_body[mesh.region == mesh.region_names[n]] = b
    ft = face_table(mesh)
    sets: dict[str, Selection] = {}
    st = Table(case.rest.get("sets") or {}, where=f"{case.path} [sets]", base=case.path.parent)
    for name in list(st.keys()):
        sets[name] = select(name, st.table(name), mesh, ft, sets)
    st.done()
    anchors = _anchors(case)
    anchor_ids = {a.name: k for k, a in enumerate(anchors)}
    clash = set(anchor_ids) & set(sets)
    if clash:
        raise ConfigError(f"{case.path}: names used for both a set and an anchor: {sorted(clash)}")
    n_dofs = 3 * (mesh.n_nodes + len(anchors))

    def lookup(name: str, where: str) -> Selection:
        if name not in sets:
            known = ", ".join(sorted(sets)) or "none"
            raise InputError(f"{where}: unknown set {name!r}; defined sets: {known}")
        return sets[name]

    springs = []
    for t in _list_of_tables(case, "spring"):
        ends = []
        for key in ("a", "b"):
            ref = t.string(key)
            if ref in anchor_ids:
                k = anchor_ids[ref]
                ends.append(SpringEnd(ref, np.array([mesh.n_nodes + k]), np.ones(1), anchors[k].at))
            else:
                ids, w = node_weights(mesh.nodes, lookup(ref, t.where))
                ends.append(SpringEnd(ref, ids, w, w @ mesh.nodes[ids]))
        s = Spring(
            t.string("name", f"spring_{len(springs) + 1}"),
            ends[0],
            ends[1],
            t.number("stiffness", check=lambda v: v > 0, expect="> 0 N/mm"),
            t.boolean("tension_only", False),
        )
        t.done()
        if s.length <= 1e-9 * (np.ptp(mesh.nodes, axis=0).max()):
            raise InputError(f"{t.where}: spring {s.name!r} has zero length (ends coincide)")
        springs.append(s)

    parts, bc_dofs, supports = [], {}, []
    for k, a in enumerate(anchors):
        if a.fixed.any():
            d = dofs_of([mesh.n_nodes + k], list(np.flatnonzero(a.fixed)))
            parts.append((f"anchor {a.name!r}", d, np.zeros(len(d))))
            bc_dofs[f"anchor:{a.name}"] = d
    for t in _list_of_tables(case, "bc"):
        sel = lookup(t.string("set"), t.where)
        given = [k for k in ("fix", "displacement", "normal", "support") if t.has(k)]
        if len(given) != 1:
            raise ConfigError(
                f"{t.where}: give exactly one of fix, displacement, normal, support; got {given}"
            )
        if given[0] == "support":
            supports.append(_support(t.table("support"), sel))
            t.done()
            continue
        if given[0] == "fix":
            comps = _components(t, "fix")
            vals = np.zeros(len(comps))
        elif given[0] == "normal":
            comps = [normal_axis(mesh.nodes, sel, f"{t.where}: ")]
            vals = np.array([t.number("normal")])
        else:
            dt = t.table("displacement")
            comps = [i for i, ax in enumerate(AXES) if dt.has(ax)]
            vals = np.array([dt.number(AXES[i]) for i in comps])
            dt.done()
            if not comps:
                raise ConfigError(f"{dt.where}: give at least one of x, y, z")
        t.done()
        d = dofs_of(sel.nodes, comps)
        parts.append((f"bc on {sel.name!r}", d, np.tile(vals, len(sel.nodes))))
        bc_dofs[sel.name] = np.union1d(bc_dofs.get(sel.name, np.zeros(0, np.int64)), d)
    fixed_dofs, fixed_values = merge_constraints(parts)

    f = np.zeros(n_dofs)
    for k, a in enumerate(anchors):
        f[dofs_of([mesh.n_nodes + k], [0, 1, 2])] += a.force
    for t in _list_of_tables(case, "load"):
        _add_load(t, f, mesh, lookup, E, dens)
    if not np.all(np.isfinite(f)):
        raise InputError(f"{case.path}: the assembled loads are not finite")
    contacts = tuple(_contact(t, mesh, lookup) for t in _list_of_tables(case, "contact"))
    return Model(
        mesh,
        E,
        nu,
        sets,
        tuple(anchors),
        tuple(springs),
        fixed_dofs,
        fixed_values,
        bc_dofs,
        f,
        case.solver,
        case.name,
        region_material,
        case.write_vtu,
        rigid_body,
        tuple(rigid_names),
        tuple(supports),
        contacts,
    )


def _rename_regions(mesh: TetMesh, ids: dict[str, int], where: str) -> TetMesh:
    from dataclasses import replace

    present = set(np.unique(mesh.region).tolist())
    for name, rid in ids.items():
        if rid not in present:
            raise InputError(f"{where}: region {name!r} = {rid}: no element has region id {rid}")
    names = {k: v for k, v in mesh.region_names.items() if v not in ids.values()}
    names.update(ids)
    return replace(mesh, region_names=names)


def _element_materials(case: Case, mesh: TetMesh):
    region_material = {}
    E = np.zeros(mesh.n_elements)
    nu = np.zeros(mesh.n_elements)
    dens = np.zeros(mesh.n_elements)
    for reg in case.regions:
        if reg != "*":
            mesh.region_id(reg, f"{case.path} [regions]: ")
    for name, rid in mesh.region_names.items():
        mat_name = case.regions.get(name, case.regions.get("*"))
        if mat_name is None:
            raise ConfigError(f"{case.path} [regions]: region {name!r} (id {rid}) has no material")
        mat = case.materials[mat_name]
        sel = mesh.region == rid
        E[sel], nu[sel], dens[sel] = mat.E, mat.nu, mat.density * KG_M3_TO_T_MM3
        region_material[name] = mat_name
    return E, nu, dens, region_material


def _anchors(case: Case) -> list[Anchor]:
    at = Table(case.rest.get("anchors") or {}, where=f"{case.path} [anchors]")
    out = []
    for name in list(at.keys()):
        t = at.table(name)
        fixed = np.zeros(3, bool)
        if t.has("fix"):
            fixed[_components(t, "fix")] = True
        out.append(
            Anchor(
                name,
                np.array(t.vector("at", 3)),
                fixed,
                np.array(t.vector("force", 3, (0.0, 0.0, 0.0))),
            )
        )
        t.done()
    at.done()
    return out


def _add_load(
    t: Table, f: np.ndarray, mesh: TetMesh, lookup, E: np.ndarray, dens: np.ndarray
) -> None:
    kind = t.string("kind", choices=LOAD_KINDS)
    if kind in ("gravity", "body_force"):
        if kind == "gravity":
            g = np.array(t.vector("acceleration", 3, GRAVITY))
            density = dens[:, None] * g[None, :]
        else:
            density = np.tile(np.array(t.vector("force_density", 3)), (mesh.n_elements, 1))
        regs = t.raw("regions", None)
        if regs is not None:
            if not isinstance(regs, list):
                raise ConfigError(f"{t.where}: 'regions' must be a list of region names")
            keep = np.isin(mesh.region, [mesh.region_id(r, f"{t.where}: ") for r in regs])
            density = density * keep[:, None]
        t.done()
        f[: 3 * mesh.n_nodes] += body_load(mesh.nodes, mesh.elements, density, 3 * mesh.n_nodes)
        return
    sel = lookup(t.string("set"), t.where)
    if kind == "force":
        add_set_force(f, mesh.nodes, sel, np.array(t.vector("force", 3)))
    elif kind == "nodal":
        force = np.array(t.vector("force", 3))
        f[dofs_of(sel.nodes, [0, 1, 2])] += np.tile(force, len(sel.nodes))
    else:
        if not sel.is_facets:
            raise InputError(f"{t.where}: {kind} needs a facet set; {sel.name!r} is a node set")
        if kind == "traction":
            add_facet_traction(f, mesh.nodes, sel.facets, np.array(t.vector("traction", 3)))
        else:
            add_facet_traction(f, mesh.nodes, sel.facets, None, pressure=t.number("pressure"))
    t.done()


def _support(t, sel) -> Support:
    """``support = {stiffness = k, free = [nx, ny, nz]}``: springs to ground (N/mm per node)."""
    k = t.number("stiffness", check=lambda v: v > 0, expect="> 0 N/mm per node")
    m = k * np.eye(3)
    if t.has("free"):
        n = np.asarray(t.vector("free", 3), float)
        if not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
            raise ConfigError(f"{t.where}.free: expected a non-zero direction [x, y, z], got {n}")
        n = n / np.linalg.norm(n)
        m = k * (np.eye(3) - np.outer(n, n))
    t.done()
    return Support(sel.name, np.asarray(sel.nodes, np.int64), m)


def _contact(t: Table, mesh: TetMesh, lookup):
    """``[[contact]]``: a slave facet set on a rigid plane or a flat master facet set."""
    from biofoot.fem import contact as c

    name = t.string("name", "contact")
    slave = lookup(t.string("slave"), t.where)
    master_name = t.string("master", None)
    master = None if master_name is None else lookup(master_name, t.where)
    for s in (slave, master):
        if s is not None and not s.is_facets:
            raise InputError(f"{t.where}: contact needs facet sets; {s.name!r} is a node set")
    pos = {"check": lambda v: v > 0, "expect": "> 0"}
    out = c.build_contact(
        name,
        mesh.nodes,
        slave.facets,
        np.array(t.vector("point", 3)),
        np.array(t.vector("normal", 3)),
        master=None if master is None else master.facets,
        stiffness=t.number("stiffness", c.PENALTY_MPA_PER_MM, **pos),
        tangential=t.string("tangential", "frictionless", choices=c.TANGENTIAL),
        max_gap=t.number("max_gap", c.MAX_GAP_MM, check=lambda v: v >= 0, expect=">= 0 mm"),
        max_height=t.number("max_height", None, **pos),
        max_iter=t.number("max_iter", c.MAX_ITER, integer=True, **pos),
        place=t.boolean("place", True),
    )
    t.done()
    return out

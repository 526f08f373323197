"""FEBio input file (``.feb``, ``febio_spec version="4.0"``) of a
:class:`~biofoot.fem.export.Deck`.

Sections used, as the FEBio 4.0 user manual documents them: ``Module`` (``solid``),
``Control`` (one ``STATIC`` step), ``Material`` (``isotropic elastic``: ``E``, ``v``;
``rigid body``), ``Mesh`` (``Nodes``, ``Elements type="tet10"`` per region, ``NodeSet``,
``DiscreteSet``), ``MeshDomains`` (``SolidDomain``), ``MeshData`` (``NodeData`` vec3 map of
the nodal forces), ``Boundary`` (``zero displacement``, ``prescribed displacement``,
``linear constraint`` for the distributing couplings), ``Loads`` (``nodal_load`` of type
``nodal_force``), ``Contact`` (``sliding-elastic`` on a ``SurfacePair`` of two ``Surface``
sets of ``tri6`` / ``quad4`` faces; a rigid plane as a fixed ``hex8`` plate), ``Discrete``
(``linear spring``), ``LoadData`` (one linear load curve) and
``Output``. FEBio's tet10 node order is meshio's (corners, then edges 1-2, 2-3, 3-1, 1-4,
2-4, 3-4). FEBio solves finite-strain problems (``isotropic elastic`` is St Venant-Kirchhoff),
which tends to biofoot's linear model for small displacements.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from biofoot.fem.export._common import Deck, safe_name

AXES = "xyz"
#: Coulomb coefficient standing for biofoot's "stick" (the same as the .inp writer's)
STICK_MU = 1.0e4


def _ids(nodes) -> str:
    return ",".join(str(int(i) + 1) for i in nodes)


def feb_text(deck: Deck) -> str:
    """The whole ``.feb`` file as text."""
    bad = [s.name for s in deck.springs if s.tension_only]
    if bad:
        raise NotImplementedError(
            f"tension-only spring(s) {', '.join(bad[:5])}: FEBio has no tension-only linear "
            "spring; export the solved state (biofoot export --active-set, or "
            "spring_active=result.spring_active)"
        )
    L = [
        '<?xml version="1.0" encoding="ISO-8859-1"?>',
        "<!-- biofoot export: linear-elastic static model, units mm, N, MPa -->",
        '<febio_spec version="4.0">',
        '  <Module type="solid"/>',
        "  <Control>",
        "    <analysis>STATIC</analysis>",
        "    <time_steps>1</time_steps>",
        "    <step_size>1</step_size>",
        '    <solver type="solid">',
        "      <symmetric_stiffness>symmetric</symmetric_stiffness>",
        "    </solver>",
        "  </Control>",
        "  <Material>",
    ]
    mat_id = {}
    for mat, (E, nu) in deck.materials.items():
        mat_id[mat] = len(mat_id) + 1
        L += [
            f'    <material id="{mat_id[mat]}" name={quoteattr(safe_name(mat))} '
            'type="isotropic elastic">',
            "      <density>1</density>",
            f"      <E>{E:.9g}</E>",
            f"      <v>{nu:.9g}</v>",
            "    </material>",
        ]
    rigid_mat = {}
    for rname, ref in deck.rigid.items():
        rigid_mat[rname] = f"rigid_{safe_name(rname)}"
        c = deck.nodes[ref]
        L += [
            f'    <material id="{len(mat_id) + len(rigid_mat)}" name="{rigid_mat[rname]}" '
            'type="rigid body">',
            "      <density>1</density>",
            f"      <center_of_mass>{c[0]:.9g},{c[1]:.9g},{c[2]:.9g}</center_of_mass>",
            "    </material>",
        ]
    for c in deck.contacts:
        if c.ground_hex is not None:  # a fixed plate standing for the rigid plane
            L += [
                f'    <material id="{len(mat_id) + len(rigid_mat) + 1}" '
                f'name="ground_{safe_name(c.name)}" type="isotropic elastic">',
                "      <density>1</density>",
                "      <E>1000</E>",
                "      <v>0.3</v>",
                "    </material>",
            ]
            rigid_mat[f"ground_{c.name}"] = f"ground_{safe_name(c.name)}"
    L += ["  </Material>", "  <Mesh>", '    <Nodes name="all">']
    L += [
        f'      <node id="{i + 1}">{x:.12g},{y:.12g},{z:.12g}</node>'
        for i, (x, y, z) in enumerate(deck.nodes)
    ]
    L.append("    </Nodes>")
    for rname, idx in deck.blocks.items():
        L.append(f'    <Elements type="tet10" name="{safe_name(rname)}">')
        L += [
            f'      <elem id="{e + 1}">{_ids(c)}</elem>'
            for e, c in zip(idx, deck.elements[idx], strict=True)
        ]
        L.append("    </Elements>")
    n_el = len(deck.elements)
    for c in deck.contacts:
        if c.ground_hex is not None:
            L.append(f'    <Elements type="hex8" name="ground_{safe_name(c.name)}">')
            L += [
                f'      <elem id="{n_el + k + 1}">{_ids(h)}</elem>'
                for k, h in enumerate(c.ground_hex)
            ]
            L.append("    </Elements>")
            n_el += len(c.ground_hex)
    # node sets: prescribed DOFs grouped by (component, value); the loaded nodes; ground
    groups: dict[tuple[int, float], list[int]] = {}
    for d, v in zip(deck.fixed, deck.fixed_values, strict=True):
        groups.setdefault((int(d % 3), float(v)), []).append(int(d // 3))
    bcs = []
    for k, ((comp, val), nodes) in enumerate(sorted(groups.items())):
        name = f"bc_{k + 1}_{AXES[comp]}"
        L.append(f'    <NodeSet name="{name}">{_ids(sorted(nodes))}</NodeSet>')
        bcs.append((name, comp, val))
    loaded = np.flatnonzero(np.any(deck.forces != 0.0, axis=1))
    if len(loaded):
        L.append(f'    <NodeSet name="loaded">{_ids(loaded)}</NodeSet>')
    if len(deck.ground):
        L.append(f'    <NodeSet name="ground">{_ids(deck.ground)}</NodeSet>')
    # one discrete material (and set) per distinct spring stiffness
    by_k: dict[float, list[int]] = {}
    for j, s in enumerate(deck.springs):
        by_k.setdefault(s.k, []).append(j)
    spring_groups = sorted(by_k.items())
    for m, (_, js) in enumerate(spring_groups):
        L.append(f'    <DiscreteSet name="springs_{m + 1}">')
        L += [f"      <delem>{deck.springs[j].a + 1},{deck.springs[j].b + 1}</delem>" for j in js]
        L.append("    </DiscreteSet>")
    for c in deck.contacts:
        name = safe_name(c.name)
        if c.ground_hex is not None:
            L.append(f'    <NodeSet name="ground_{name}">{_ids(np.unique(c.ground_hex))}</NodeSet>')
        L.append(f'    <Surface name="{name}_secondary">')
        L += [f'      <tri6 id="{k + 1}">{_ids(f)}</tri6>' for k, f in enumerate(c.slave_facets)]
        L += ["    </Surface>", f'    <Surface name="{name}_primary">']
        if c.ground_hex is not None:  # the plates' faces 5-6-7-8: outward along the normal
            L += [
                f'      <quad4 id="{k + 1}">{_ids(h[4:])}</quad4>'
                for k, h in enumerate(c.ground_hex)
            ]
        else:
            L += [
                f'      <tri6 id="{k + 1}">{_ids(f)}</tri6>' for k, f in enumerate(c.master_facets)
            ]
        L += [
            "    </Surface>",
            f'    <SurfacePair name="{name}">',
            f"      <primary>{name}_primary</primary>",
            f"      <secondary>{name}_secondary</secondary>",
            "    </SurfacePair>",
        ]
    L += ["  </Mesh>", "  <MeshDomains>"]
    for rname in deck.blocks:
        mat = rigid_mat.get(rname) or safe_name(deck.section[rname])
        L.append(f'    <SolidDomain name="{safe_name(rname)}" mat="{mat}"/>')
    for c in deck.contacts:
        if c.ground_hex is not None:
            g = f"ground_{safe_name(c.name)}"
            L.append(f'    <SolidDomain name="{g}" mat="{g}"/>')
    L.append("  </MeshDomains>")
    if len(loaded):
        L += [
            "  <MeshData>",
            '    <NodeData name="nodal_forces" node_set="loaded" data_type="vec3">',
        ]
        for j, i in enumerate(loaded):
            f = ",".join(f"{v:.12g}" for v in deck.forces[i])
            L.append(f'      <node lid="{j + 1}">{f}</node>')
        L += ["    </NodeData>", "  </MeshData>"]
    L.append("  <Boundary>")
    if len(deck.ground):
        L += [
            '    <bc name="ground" type="zero displacement" node_set="ground">',
            "      <x_dof>1</x_dof>",
            "      <y_dof>1</y_dof>",
            "      <z_dof>1</z_dof>",
            "    </bc>",
        ]
    for c in deck.contacts:
        if c.ground_hex is not None:
            g = f"ground_{safe_name(c.name)}"
            L += [
                f'    <bc name="{g}" type="zero displacement" node_set="{g}">',
                "      <x_dof>1</x_dof>",
                "      <y_dof>1</y_dof>",
                "      <z_dof>1</z_dof>",
                "    </bc>",
            ]
    for name, comp, val in bcs:
        if val == 0.0:
            flags = "".join(f"<{a}_dof>{int(i == comp)}</{a}_dof>" for i, a in enumerate(AXES))
            L.append(f'    <bc name="{name}" type="zero displacement" node_set="{name}">')
            L += ["      " + flags, "    </bc>"]
        else:
            L += [
                f'    <bc name="{name}" type="prescribed displacement" node_set="{name}">',
                f"      <dof>{AXES[comp]}</dof>",
                f'      <value lc="1">{val:.12g}</value>',
                "      <relative>0</relative>",
                "    </bc>",
            ]
    for c in deck.couplings:
        for comp in AXES:
            L += [
                f'    <bc name="{safe_name(c.name)}_{comp}" type="linear constraint">',
                f"      <node>{c.ref + 1}</node>",
                f"      <dof>{comp}</dof>",
            ]
            for n, w in zip(c.nodes, c.weights, strict=True):
                L += [
                    "      <child_dof>",
                    f"        <node>{n + 1}</node>",
                    f"        <dof>{comp}</dof>",
                    f"        <value>{w:.15g}</value>",
                    "      </child_dof>",
                ]
            L.append("    </bc>")
    L.append("  </Boundary>")
    if len(loaded):
        L += [
            "  <Loads>",
            '    <nodal_load name="nodal_forces" type="nodal_force" node_set="loaded">',
            '      <value lc="1" type="map">nodal_forces</value>',
            "    </nodal_load>",
            "  </Loads>",
        ]
    if deck.contacts:
        L.append("  <Contact>")
        for c in deck.contacts:
            # sliding-elastic with a plain penalty (no augmentation, no auto scaling): the
            # contact traction is penalty x gap, penalty in pressure per length (MPa/mm), as
            # biofoot's; no tension; "stick" as a friction coefficient no load reaches
            mu = STICK_MU if c.tangential == "stick" else 0.0
            L += [
                f'    <contact type="sliding-elastic" name="{safe_name(c.name)}" '
                f'surface_pair="{safe_name(c.name)}">',
                "      <laugon>0</laugon>",
                f"      <penalty>{c.stiffness:.12g}</penalty>",
                "      <auto_penalty>0</auto_penalty>",
                "      <two_pass>0</two_pass>",
                "      <symmetric_stiffness>0</symmetric_stiffness>",
                "      <tension>0</tension>",
                "      <search_tol>0.01</search_tol>",
                f"      <fric_coeff>{mu:.12g}</fric_coeff>",
                "    </contact>",
            ]
        L.append("  </Contact>")
    if spring_groups:
        L.append("  <Discrete>")
        for m, (k, _) in enumerate(spring_groups):
            L += [
                f'    <discrete_material id="{m + 1}" name="spring_{m + 1}" type="linear spring">',
                f"      <E>{k:.12g}</E>",
                "    </discrete_material>",
            ]
        for m in range(len(spring_groups)):
            L.append(f'    <discrete dmat="{m + 1}" discrete_set="springs_{m + 1}"/>')
        L.append("  </Discrete>")
    L += [
        "  <LoadData>",
        '    <load_controller id="1" name="ramp" type="loadcurve">',
        "      <interpolate>LINEAR</interpolate>",
        "      <points>",
        "        <pt>0,0</pt>",
        "        <pt>1,1</pt>",
        "      </points>",
        "    </load_controller>",
        "  </LoadData>",
        "  <Output>",
        '    <plotfile type="febio">',
        '      <var type="displacement"/>',
        '      <var type="stress"/>',
        "    </plotfile>",
        "  </Output>",
        "</febio_spec>",
    ]
    return "\n".join(L) + "\n"

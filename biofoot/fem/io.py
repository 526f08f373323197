"""Writing FE results: ``result.vtu`` (meshio tetra10) and ``summary.json``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from biofoot import __version__
from biofoot.fem.solve import Result
from biofoot.io.atomic import atomic_path, write_json


def summary(result: Result) -> dict[str, Any]:
    """The JSON-ready summary of a result (units in the key names or noted)."""
    m = result.model
    u = result.displacement
    umag = np.linalg.norm(u, axis=1)
    i = int(np.argmax(umag))
    applied = m.f.reshape(-1, 3).sum(axis=0)
    return {
        "biofoot_version": __version__,
        "name": m.name,
        "units": {"length": "mm", "force": "N", "stress": "MPa", "energy": "N mm"},
        "dofs": m.n_dofs,
        "nodes": m.mesh.n_nodes,
        "elements": m.mesh.n_elements,
        "element_type": "tetra10",
        "regions": {
            name: {"id": rid, "material": m.region_material.get(name)}
            for name, rid in sorted(m.mesh.region_names.items())
        },
        "solver": {
            "name": result.info.solver,
            "iterations": result.info.iterations,
            "residual": result.info.residual,
            "levels": result.info.levels,
            "active_set_iterations": result.active_set_iterations,
        },
        "times_s": {k: round(v, 4) for k, v in result.times.items()},
        "peak_rss_mb": round(result.peak_rss_mb, 1),
        "applied_force_N": applied.tolist(),
        "reactions_N": {k: v.tolist() for k, v in result.reactions.items()},
        "reaction_total_N": np.asarray(result.reaction_total).tolist(),
        "reaction_shared_dofs": result.reaction_shared_dofs,
        "spring_forces_N": result.spring_forces,
        "spring_active": result.spring_active,
        "contact": result.contact,
        "anchor_displacement_mm": {
            a.name: result.anchor_displacement[k].tolist() for k, a in enumerate(m.anchors)
        },
        "max_displacement_mm": float(umag[i]),
        "max_displacement_node": i,
        "max_von_mises_MPa": float(result.von_mises.max()),
        "strain_energy_Nmm": result.energy,
        "strain_energy_integrated_Nmm": result.energy_integrated,
    }


def write_vtu(result: Result, path: str | os.PathLike[str]) -> Path:
    """Write the mesh and fields as a meshio ``tetra10`` VTU file (atomically), with the
    region names as VTK FieldData ``{name: [id, 3]}`` (units: mm, MPa, as in the summary)."""
    import meshio

    mesh = result.model.mesh
    point_data = {
        "displacement": result.displacement,
        "stress": result.stress,
        "von_mises": result.von_mises,
        "principal": result.principal,
        "strain": result.strain,
    }
    cell_data = {
        "region": [mesh.region.astype(np.int32)],
        "stress": [result.element_stress],
        "von_mises": [result.element_von_mises],
        "E": [result.model.E],
    }
    out = meshio.Mesh(
        mesh.nodes, [("tetra10", mesh.elements)], point_data=point_data, cell_data=cell_data
    )
    with atomic_path(path) as tmp:
        meshio.write(tmp, out, file_format="vtu")
        # region names for ParaView (FieldData {name: [id, 3]}, as in write_mesh)
        add_vtu_field_data(tmp, {k: np.array([v, 3]) for k, v in mesh.region_names.items()})
    return Path(path)


def write_result(result: Result, out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Write ``result.vtu`` (unless the case disabled it) and ``summary.json``; return summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if result.model.write_vtu:
        write_vtu(result, out_dir / "result.vtu")
    s = summary(result)
    write_json(out_dir / "summary.json", s)
    return s


def write_mesh(mesh, path: str | os.PathLike[str]) -> Path:
    """Write a :class:`~biofoot.fem.mesh.TetMesh` as meshio tetra10 VTU with cell data
    ``region`` and the region names as VTK FieldData ``{name: [id, 3]}``.

    meshio's VTU writer drops ``field_data`` (its reader keeps it), so the FieldData block is
    added to the XML here; :func:`~biofoot.fem.mesh.load_mesh` reads the names back.
    """
    import meshio

    path = Path(path)
    out = meshio.Mesh(
        mesh.nodes,
        [("tetra10", mesh.elements)],
        cell_data={"region": [mesh.region.astype(np.int32)]},
    )
    with atomic_path(path) as tmp:
        meshio.write(tmp, out, file_format="vtu", binary=True, compression=None)
        add_vtu_field_data(tmp, {k: np.array([v, 3]) for k, v in mesh.region_names.items()})
    return path


def add_vtu_field_data(path: str | os.PathLike[str], field_data: dict[str, np.ndarray]) -> None:
    """Insert ascii ``<FieldData>`` arrays into an existing VTU file (in place)."""
    from xml.sax.saxutils import quoteattr

    arrays = "".join(
        f'<DataArray type="Int64" Name={quoteattr(name)} NumberOfTuples="{np.size(v)}" '
        f'format="ascii">{" ".join(str(int(x)) for x in np.ravel(v))}</DataArray>'
        for name, v in field_data.items()
    )
    raw = Path(path).read_bytes()
    tag = b"<UnstructuredGrid>"
    i = raw.index(tag) + len(tag)
    Path(path).write_bytes(raw[:i] + f"<FieldData>{arrays}</FieldData>".encode() + raw[i:])

"""Isotropic linear-elastic materials and material set files (``models/<set>.toml``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from biofoot.config import Table
from biofoot.errors import ConfigError

#: kg/m^3 -> tonne/mm^3 (the mass unit consistent with mm, N, s)
KG_M3_TO_T_MM3 = 1e-12


@dataclass(frozen=True)
class Material:
    """Isotropic linear elastic material.

    Attributes
    ----------
    name : str
    E : float
        Young's modulus, MPa (> 0).
    nu : float
        Poisson's ratio (-1 < nu < 0.5).
    density : float
        kg/m^3 (used by gravity loads only).
    rigid : bool
        Regions with this material move as rigid bodies.
    """

    name: str
    E: float
    nu: float
    density: float = 0.0
    rigid: bool = False


def parse_material(name: str, t: Table) -> Material:
    """A :class:`Material` from one TOML table; ranges are checked, unknown keys are errors."""
    E = t.number("E", check=lambda v: v > 0, expect="> 0 MPa")
    nu = t.number("nu", check=lambda v: -1 < v < 0.5, expect="in (-1, 0.5) (0.5 is incompressible)")
    density = t.number("density", 0.0, check=lambda v: v >= 0, expect=">= 0 kg/m^3")
    rigid = t.boolean("rigid", False)
    t.done()
    return Material(name, E, nu, density, rigid)


def parse_materials(t: Table) -> dict[str, Material]:
    """All ``[materials.<name>]`` entries of a table holding material tables."""
    out = {}
    for name in list(t.keys()):
        out[name] = parse_material(name, t.table(name))
    t.done()
    return out


def load_material_set(path: str | os.PathLike[str]) -> dict[str, Material]:
    """Read a material set file: one ``[materials.<name>]`` table per material."""
    top = Table.from_file(Path(path))
    if not top.has("materials"):
        raise ConfigError(f"{path}: no [materials.<name>] tables")
    mats = parse_materials(top.table("materials"))
    top.done()
    if not mats:
        raise ConfigError(f"{path}: [materials] holds no material")
    return mats

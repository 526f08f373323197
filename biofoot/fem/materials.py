"""Isotropic linear-elastic materials and material set files (``models/<set>.toml``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from biofoot.config import Table
from biofoot.errors import ConfigError
from biofoot.guards import Param

#: Largest E accepted (MPa): diamond is ~1.2e6; beyond 1e12 the stiffness matrix overflows.
MAX_E_MPA = 1e12
#: Material parameters: unit, physical range, plausible range (FEBio's ranges; E of foot
#: tissues runs from ~1e-3 MPa fat to ~2e4 MPa cortical bone, steel is 2e5).
MATERIAL_PARAMS = {
    "E": Param("MPa", 0.0, float("inf"), plausible=(1e-4, 1e6), open_lo=True),
    "nu": Param("", -1.0, 0.5, plausible=(0.0, 0.4999), open_lo=True, open_hi=True),
    "density": Param("kg/m^3", 0.0, 1e6, plausible=(0.0, 25_000.0)),
}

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
    p = MATERIAL_PARAMS
    E = t.param("E", p["E"])
    if E > MAX_E_MPA:  # finite but past any material: the stiffness would overflow
        raise ConfigError(f"{t.where}: key 'E' must be <= {MAX_E_MPA:g} MPa, got {E!r}")
    nu = t.param("nu", p["nu"])
    density = t.param("density", p["density"], 0.0)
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

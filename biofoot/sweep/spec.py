"""The sweep file: a base case, the parameters to vary, the outputs to collect (docs/sweep.md).

::

    [sweep]
    name = "demo_sweep"
    case = "demo.toml"            # the base case, relative to this file
    design = "grid"               # "grid" (every combination), "zip" (lists side by side),
                                  # "lhs" (Latin hypercube of `samples` points)
    samples = 10                  # lhs only
    seed = 0                      # lhs only

    [[parameter]]
    name = "insole_E"             # column of the table
    target = "materials.insole_soft.E"   # or "stages.solve.ground_reaction_N"
    values = [0.15, 0.3, 0.6]     # or range = [start, stop, num] (inclusive), or
                                  # min/max (lhs)

    [outputs]                     # column = "stage.key.key" in that stage's summary
    peak_pressure_kPa = "solve.pressure.peak_pressure_kPa"

A ``materials.<material>.<key>`` target changes one value of the solve stage's material set
(a copy is written into the run's folder); a ``stages.<stage>.<option>`` target overrides a
stage option as ``biofoot run --set`` does.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from biofoot.config import Table
from biofoot.errors import ConfigError

DESIGNS = ("grid", "zip", "lhs")
#: Options of stage ``solve`` that change only the load vector, not the stiffness: runs that
#: differ only in these share one factorisation (biofoot.fem.multi).
LOAD_ONLY = frozenset(
    {"ground_reaction_N", "achilles_fraction", "direction", "talar_patch_mm", "achilles_patch_mm"}
)


@dataclass(frozen=True)
class Parameter:
    """One varied value: ``name`` (table column), ``target`` and its ``values`` (or bounds)."""

    name: str
    target: str
    values: tuple = ()
    bounds: tuple[float, float] | None = None

    @property
    def stage(self) -> str:
        """The pipeline stage the parameter acts on (``solve`` for materials)."""
        return "solve" if self.target.startswith("materials.") else self.target.split(".")[1]

    @property
    def load_only(self) -> bool:
        parts = self.target.split(".")
        return parts[0] == "stages" and parts[1] == "solve" and parts[2] in LOAD_ONLY


@dataclass(frozen=True)
class Run:
    """One point of the sweep: its id and parameter values (name -> value)."""

    id: str
    values: dict


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file."""

    path: Path
    name: str
    case: Path
    design: str
    parameters: tuple[Parameter, ...]
    outputs: dict
    samples: int
    seed: int

    def runs(self) -> list[Run]:
        """Every run of the design, in a fixed order (ids ``run_000`` ...)."""
        names = [p.name for p in self.parameters]
        if self.design == "grid":
            combos = list(itertools.product(*[p.values for p in self.parameters]))
        elif self.design == "zip":
            combos = list(zip(*[p.values for p in self.parameters], strict=True))
        else:
            from scipy.stats import qmc

            unit = qmc.LatinHypercube(d=len(self.parameters), seed=self.seed).random(self.samples)
            lo = np.array([p.bounds[0] for p in self.parameters])
            hi = np.array([p.bounds[1] for p in self.parameters])
            combos = [tuple(float(v) for v in row) for row in lo + unit * (hi - lo)]
        width = max(3, len(str(len(combos) - 1)))
        return [
            Run(f"run_{i:0{width}d}", {n: _plain(v) for n, v in zip(names, c, strict=True)})
            for i, c in enumerate(combos)
        ]


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def _parameter(t: Table, design: str) -> Parameter:
    name = t.string("name")
    target = t.string("target")
    parts = target.split(".")
    ok = (parts[0] == "materials" and len(parts) == 3) or (parts[0] == "stages" and len(parts) == 3)
    if not ok:
        raise ConfigError(
            f"{t.where}: key 'target' = {target!r}; expected 'materials.<material>.<key>' "
            "or 'stages.<stage>.<option>'"
        )
    values: tuple = ()
    bounds = None
    if t.has("values"):
        raw = t.raw("values")
        if not isinstance(raw, list) or not raw:
            raise ConfigError(f"{t.where}: key 'values' must be a non-empty list")
        values = tuple(raw)
    elif t.has("range"):
        r = t.raw("range")
        if not (isinstance(r, list) and len(r) == 3 and isinstance(r[2], int) and r[2] >= 1):
            raise ConfigError(f"{t.where}: key 'range' must be [start, stop, count], got {r!r}")
        values = tuple(float(v) for v in np.linspace(r[0], r[1], r[2]))
    elif t.has("min") and t.has("max"):
        lo, hi = t.number("min"), t.number("max")
        if not hi > lo:
            raise ConfigError(f"{t.where}: 'max' ({hi}) must be > 'min' ({lo})")
        bounds = (lo, hi)
    else:
        raise ConfigError(f"{t.where}: parameter {name!r} needs 'values', 'range' or min/max")
    if design == "lhs" and bounds is None:
        raise ConfigError(f"{t.where}: design 'lhs' needs 'min' and 'max' for {name!r}")
    if design != "lhs" and not values:
        raise ConfigError(f"{t.where}: design {design!r} needs 'values' or 'range' for {name!r}")
    t.done()
    return Parameter(name, target, values, bounds)


def read_sweep(path: str | Path) -> Sweep:
    """Parse and check a sweep file (unknown keys are errors naming the file and key)."""
    path = Path(path)
    top = Table.from_file(path)
    sw = top.table("sweep")
    name = sw.string("name", path.stem)
    case = sw.path("case", must_exist=True)
    design = sw.string("design", "grid", choices=DESIGNS)
    samples = sw.number("samples", 10, integer=True, check=lambda v: v >= 1, expect=">= 1")
    seed = sw.number("seed", 0, integer=True)
    sw.done()
    raw = top.raw("parameter")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{path}: needs at least one [[parameter]] table")
    params = tuple(
        _parameter(Table(d, f"{path} [[parameter]] #{i + 1}", path.parent), design)
        for i, d in enumerate(raw)
    )
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: parameter names must be unique, got {names}")
    if design == "zip" and len({len(p.values) for p in params}) != 1:
        raise ConfigError(
            f"{path}: design 'zip' needs lists of one length, got "
            + ", ".join(f"{p.name}: {len(p.values)}" for p in params)
        )
    out_t = top.table("outputs", {})
    outputs: dict[str, Any] = {}
    for k in list(out_t.keys()):
        v = out_t.string(k)
        if "." not in v:
            raise ConfigError(f"{out_t.where}: key {k!r} = {v!r}; expected 'stage.key[.key...]'")
        outputs[k] = v
    out_t.done()
    top.done()
    return Sweep(path, name, Path(case), design, params, outputs, int(samples), int(seed))

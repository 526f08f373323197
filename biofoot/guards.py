"""Guards that run before work: declared parameter ranges and memory estimates.

Every numeric option of a case, material, mesh or manifest file is declared once as a
:class:`Param` with its unit, a *physical* range (outside it the value is meaningless: an
error) and a *plausible* range (outside it the value is legal but almost surely a slip: a
warning in the log), after FEBio's parameter ranges. :func:`check_params` checks a whole
table against its declarations, with unknown keys, before the first stage runs; messages
name the file, the key, the value and the range.

Memory-hungry steps call :func:`check_memory` with an estimate of their peak before they
allocate; a step over the budget (:func:`memory_budget`, ``BIOFOOT_MEMORY_GB``) is refused with
the estimate instead of being killed by the kernel half-way.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import Any

from biofoot.errors import ConfigError, InputError

log = logging.getLogger(__name__)

#: Default memory budget of one step (bytes) when BIOFOOT_MEMORY_GB is not set: at most this,
#: and at most :data:`MEMORY_SHARE` of the machine's RAM.
DEFAULT_MEMORY_BYTES = 8 * 1024**3
#: Share of the physical memory one step may plan to use.
MEMORY_SHARE = 0.6
GIB = 1024**3


@dataclass(frozen=True)
class Param:
    """One declared numeric option.

    Attributes
    ----------
    unit : str
        Unit shown in messages (``"mm"``, ``"N"``, ``"MPa"``, ``""``).
    lo, hi : float
        Physical range (inclusive unless ``open_lo``/``open_hi``); outside: ConfigError.
    plausible : (float, float) or None
        Plausible range; outside it (but inside the physical range): a warning.
    integer : bool
        The value must be an integer.
    """

    unit: str
    lo: float = -math.inf
    hi: float = math.inf
    plausible: tuple[float, float] | None = None
    integer: bool = False
    open_lo: bool = False
    open_hi: bool = False

    def range_text(self) -> str:
        """``"> 0 MPa"``, ``"in 0.2..3 mm"``, ``"in (-1, 0.5)"``: the physical range."""
        u = f" {self.unit}" if self.unit else ""
        if math.isinf(self.hi) and math.isinf(self.lo):
            return f"a number{u}"
        if math.isinf(self.hi):
            return f"{'>' if self.open_lo else '>='} {self.lo:g}{u}"
        if math.isinf(self.lo):
            return f"{'<' if self.open_hi else '<='} {self.hi:g}{u}"
        if not (self.open_lo or self.open_hi):
            return f"in {self.lo:g}..{self.hi:g}{u}"
        lo, hi = "(" if self.open_lo else "[", ")" if self.open_hi else "]"
        return f"in {lo}{self.lo:g}, {self.hi:g}{hi}{u}"

    def inside(self, v: float) -> bool:
        above = v > self.lo if self.open_lo else v >= self.lo
        below = v < self.hi if self.open_hi else v <= self.hi
        return above and below


def check_value(v: Any, p: Param, where: str, key: str) -> None:
    """Check one value against its declaration (ConfigError / PlausibilityWarning)."""
    name = f"{where}: key '{key}'"
    ok = isinstance(v, int) if p.integer else isinstance(v, int | float)
    if isinstance(v, bool) or not ok:
        kind = "an integer" if p.integer else "a number"
        raise ConfigError(f"{name} must be {kind} ({p.range_text()}), got {v!r}")
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite ({p.range_text()}), got {v!r}")
    if not p.inside(v):
        raise ConfigError(
            f"{name} must be {p.range_text()}, got {v!r} (outside the physical range)"
        )
    if p.plausible is not None and not p.plausible[0] <= v <= p.plausible[1]:
        u = f" {p.unit}" if p.unit else ""
        msg = (
            f"{name} = {v!r} is outside the plausible range "
            f"{p.plausible[0]:g}..{p.plausible[1]:g}{u}; using it anyway"
        )
        log.warning("%s", msg)


def check_params(
    data: dict[str, Any],
    params: dict[str, Param],
    where: str,
    *,
    other: tuple[str, ...] = (),
) -> None:
    """Check every declared number in ``data`` and refuse keys neither declared nor in ``other``.

    Parameters
    ----------
    data : dict
        A parsed TOML table.
    params : dict
        Key -> :class:`Param` of its numeric options.
    where : str
        File and table for messages, e.g. ``"cases/demo.toml [stages.solve]"``.
    other : tuple of str
        Non-numeric keys the table may hold (checked by their reader).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {type(data).__name__}")
    unknown = sorted(k for k in data if k not in params and k not in other)
    if unknown:
        known = ", ".join(sorted((*params, *other)))
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; known: {known}"
        )
    for k, p in params.items():
        if k in data:
            check_value(data[k], p, where, k)


def memory_budget() -> int:
    """Bytes one step may plan to use: ``BIOFOOT_MEMORY_GB`` or the default."""
    env = os.environ.get("BIOFOOT_MEMORY_GB")
    if env:
        try:
            gb = float(env)
        except ValueError as exc:
            raise ConfigError(f"BIOFOOT_MEMORY_GB must be a number of GB, got {env!r}") from exc
        if not gb > 0 or not math.isfinite(gb):
            raise ConfigError(f"BIOFOOT_MEMORY_GB must be > 0 GB, got {env!r}")
        return int(gb * GIB)
    try:
        phys = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        phys = 2 * DEFAULT_MEMORY_BYTES
    return int(min(DEFAULT_MEMORY_BYTES, MEMORY_SHARE * phys))


def check_memory(estimate_bytes: float, what: str, hint: str = "") -> None:
    """Refuse a step whose estimated peak exceeds :func:`memory_budget`, naming the estimate."""
    budget = memory_budget()
    log.debug(
        "%s: estimated peak %.2f GB (budget %.2f GB)", what, estimate_bytes / GIB, budget / GIB
    )
    if estimate_bytes > budget:
        extra = f"; {hint}" if hint else ""
        raise InputError(
            f"{what}: needs about {estimate_bytes / GIB:.1f} GB of memory (estimate), over the "
            f"{budget / GIB:.1f} GB budget{extra} (BIOFOOT_MEMORY_GB raises the budget)"
        )

"""The comfort (fit) index of a last for a foot, 0-100, higher is better (thesis 3.6).

Parameterised by a TOML file (default ``models/fit_comfort.toml``, with its sources): each term
compares a difference ``d = last - foot`` (mm) with an allowance band ``[lo, hi]``; inside the
band it scores 1, outside ``exp(-0.5 (distance / tolerance)^2)``. Terms: the dimensions
(length, ball girth, foot breadth, heel breadth) and, per zone along x (heel, waist, instep,
ball, toe box, as shares of the foot length), the mean score of the tape girth, width and
height differences of the sections at the same distance from the pternion. The index is
``100 * sum(weight * score) / sum(weights)``.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import ConfigError

DEFAULT_TOML = Path(__file__).resolve().parents[2] / "models" / "fit_comfort.toml"
DIMENSION_KEYS = {
    "length": "foot_length",
    "ball_girth": "ball_girth",
    "foot_breadth": "foot_breadth",
    "heel_breadth": "heel_breadth",
}
SECTION_KEYS = {"girth": "hull_girth", "width": "width", "height": "height"}


@dataclass(frozen=True)
class Band:
    lo: float
    hi: float
    tolerance: float

    def score(self, d):
        d = np.asarray(d, float)
        out = np.where(d < self.lo, self.lo - d, np.where(d > self.hi, d - self.hi, 0.0))
        return np.exp(-0.5 * (out / self.tolerance) ** 2)


def _num(v, where: str, key: str) -> float:
    """A finite number of the comfort TOML (bool and strings refused, naming the key)."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise ConfigError(f"{where}: key '{key}' must be a finite number, got {v!r}")
    return float(v)


def _table(tab, where: str) -> dict:
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: must be a table, got {tab!r}")
    return tab


def _band(tab: dict, where: str) -> Band:
    tab = _table(tab, where)
    keys = {"lo", "hi", "tolerance"}
    extra = set(tab) - keys - {"weight"}
    if extra or not keys <= set(tab):
        raise ConfigError(f"{where}: needs lo, hi, tolerance (mm); got keys {sorted(tab)}")
    b = Band(*(_num(tab[k], where, k) for k in ("lo", "hi", "tolerance")))
    if not b.lo <= b.hi or not b.tolerance > 0:
        raise ConfigError(f"{where}: needs lo <= hi and tolerance > 0 mm, got {b}")
    return b


def load_params(path: str | Path | None = None) -> dict:
    """Read and check the comfort TOML (unknown keys are errors naming the file and key)."""
    path = Path(path or DEFAULT_TOML)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not a TOML text file (byte {exc.start} is not UTF-8: {exc.reason})"
        ) from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read comfort TOML: {exc}") from exc
    extra = set(raw) - {"dimensions", "zones"}
    if extra:
        raise ConfigError(f"{path}: unknown key(s) {sorted(extra)}; expected dimensions, zones")
    dims = {}
    for k, tab in _table(raw.get("dimensions", {}), f"{path} [dimensions]").items():
        tab = _table(tab, f"{path} [dimensions.{k}]")
        if k not in DIMENSION_KEYS:
            raise ConfigError(
                f"{path} [dimensions.{k}]: unknown dimension; known: {', '.join(DIMENSION_KEYS)}"
            )
        w = _num(tab.get("weight", 1.0), f"{path} [dimensions.{k}]", "weight")
        dims[k] = (_band(tab, f"{path} [dimensions.{k}]"), w)
    zones = {}
    for k, tab in _table(raw.get("zones", {}), f"{path} [zones]").items():
        tab = _table(tab, f"{path} [zones.{k}]")
        extra = set(tab) - {"range", "weight", *SECTION_KEYS}
        if extra:
            raise ConfigError(f"{path} [zones.{k}]: unknown key(s) {sorted(extra)}")
        r = tab.get("range")
        ok = isinstance(r, list) and len(r) == 2
        ok = ok and all(isinstance(a, int | float) and not isinstance(a, bool) for a in r)
        if not (ok and 0 <= r[0] < r[1] <= 1):
            raise ConfigError(f"{path} [zones.{k}]: range must be [a, b] with 0 <= a < b <= 1")
        bands = {q: _band(tab[q], f"{path} [zones.{k}.{q}]") for q in SECTION_KEYS if q in tab}
        zones[k] = (tuple(r), bands, _num(tab.get("weight", 1.0), f"{path} [zones.{k}]", "weight"))
    if not dims and not zones:
        raise ConfigError(f"{path}: no dimensions or zones")
    return {"path": str(path), "dimensions": dims, "zones": zones}


def comfort(foot, last, params: dict | None = None) -> dict:
    """Comfort index of ``last`` for ``foot`` (two :class:`~biofoot.fit.measure.Measurement`).

    Returns
    -------
    dict
        ``index`` (0-100), ``terms`` (per dimension and zone: difference(s), band, score,
        weight), ``profiles`` (x and last - foot girth, width, height per section, mm).
    """
    params = params or load_params()
    terms = {}
    for k, (band, wgt) in params["dimensions"].items():
        key = DIMENSION_KEYS[k]
        d = float(last.dimensions[key] - foot.dimensions[key])
        terms[k] = {
            "difference_mm": round(d, 3),
            "band_mm": [band.lo, band.hi],
            "tolerance_mm": band.tolerance,
            "score": float(band.score(d)),
            "weight": wgt,
        }
    ft, lt = foot.table, last.table
    x = ft.x
    prof = {q: lt.at(x, col) - getattr(ft, col) for q, col in SECTION_KEYS.items()}
    length = foot.frame.length
    for k, (rng, bands, wgt) in params["zones"].items():
        sel = (x >= rng[0] * length) & (x <= rng[1] * length)
        parts = {}
        for q, band in bands.items():
            d = prof[q][sel]
            d = d[np.isfinite(d)]
            parts[q] = {
                "mean_difference_mm": round(float(d.mean()), 3) if d.size else None,
                "score": float(band.score(d).mean()) if d.size else 0.0,
            }
        score = float(np.mean([p["score"] for p in parts.values()])) if parts else 0.0
        terms[f"zone_{k}"] = {"range": list(rng), "parts": parts, "score": score, "weight": wgt}
    wsum = sum(t["weight"] for t in terms.values())
    index = 100.0 * sum(t["weight"] * t["score"] for t in terms.values()) / wsum
    return {
        "index": round(index, 3),
        "params": params["path"],
        "terms": terms,
        "profiles": {"x_mm": x, **{f"{q}_mm": prof[q] for q in prof}},
    }

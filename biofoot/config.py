"""Reading TOML case, material and manifest files with checked keys.

One small validation helper for every file format biofoot reads: values are fetched with their
expected type and range, every message names the file, the table and the key, and keys that
were never asked for are errors (typos do not pass silently).

Example
-------
>>> t = Table({"E": 7300.0, "nu": 0.3}, where="models/foot.toml [materials.bone]")
>>> t.number("E", check=lambda v: v > 0, expect="> 0 MPa")
7300.0
>>> t.number("nu", check=lambda v: -1 < v < 0.5, expect="in (-1, 0.5)")
0.3
>>> t.done()
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from biofoot.errors import ConfigError

_MISSING = object()


def load_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file; a syntax error or a missing file is a ConfigError naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: file not found") from exc
    except IsADirectoryError as exc:
        raise ConfigError(f"{path}: is a folder, expected a TOML file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not a TOML text file (byte {exc.start} is not UTF-8: {exc.reason})"
        ) from exc
    except RecursionError as exc:
        raise ConfigError(f"{path}: invalid TOML: nested too deeply") from exc


#: A name that becomes a folder or file name: no separators, no '..', no hidden names.
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,127}")


def safe_name(value: object, where: str) -> str:
    """Check a case or output name that becomes a folder name (it never leaves its root)."""
    if not isinstance(value, str) or not _SAFE_NAME.fullmatch(value) or ".." in value:
        raise ConfigError(
            f"{where} must be a plain name (letters, digits, '.', '_', '+', '-'; no '/' or "
            f"'..'), got {value!r}"
        )
    return value


class Table:
    """A TOML table with the place it came from, handing out checked values.

    Parameters
    ----------
    data : dict
        The parsed table.
    where : str
        Human description used in messages, e.g. ``"cases/demo.toml [input]"``.
    base : Path, optional
        Folder that relative paths in the table are resolved against (the file's folder).
    """

    def __init__(self, data: dict[str, Any], where: str, base: Path | None = None) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: expected a table, got {type(data).__name__}")
        self.data = data
        self.where = where
        self.base = base
        self._used: set[str] = set()

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> Table:
        path = Path(path)
        return cls(load_toml(path), where=str(path), base=path.parent)

    def _name(self, key: str) -> str:
        return f"{self.where}: key '{key}'"

    def has(self, key: str) -> bool:
        return key in self.data

    def keys(self) -> Iterator[str]:
        return iter(self.data)

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise ConfigError(f"{self.where}: missing required key '{key}'")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        check: Callable[[float], bool] | None = None,
        expect: str = "",
        integer: bool = False,
    ) -> Any:
        """A finite number (int or float; ``integer=True`` demands an int)."""
        v = self.raw(key, default)
        if v is default and default is not _MISSING:
            return v
        ok_type = isinstance(v, int) if integer else isinstance(v, int | float)
        if isinstance(v, bool) or not ok_type:
            kind = "an integer" if integer else "a number"
            raise ConfigError(f"{self._name(key)} must be {kind}, got {v!r}")
        if not math.isfinite(v):
            raise ConfigError(f"{self._name(key)} must be finite, got {v!r}")
        if check is not None and not check(v):
            raise ConfigError(f"{self._name(key)} must be {expect}, got {v!r}")
        return int(v) if integer else float(v)

    def param(self, key: str, p: Any, default: Any = _MISSING) -> Any:
        """A number checked against its declared :class:`biofoot.guards.Param`."""
        from biofoot.guards import check_value

        v = self.raw(key, default)
        if v is default and default is not _MISSING:
            return v
        check_value(v, p, self.where, key)
        return int(v) if p.integer else float(v)

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> Any:
        v = self.raw(key, default)
        if v is default and default is not _MISSING:
            return v
        if not isinstance(v, str):
            raise ConfigError(f"{self._name(key)} must be a string, got {v!r}")
        if choices and v not in choices:
            raise ConfigError(f"{self._name(key)} must be one of {', '.join(choices)}; got {v!r}")
        return v

    def boolean(self, key: str, default: Any = _MISSING) -> Any:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise ConfigError(f"{self._name(key)} must be true or false, got {v!r}")
        return v

    def vector(self, key: str, n: int, default: Any = _MISSING) -> Any:
        """A list of ``n`` finite numbers, returned as a tuple of floats."""
        v = self.raw(key, default)
        if v is default and default is not _MISSING:
            return v
        if (
            not isinstance(v, list)
            or len(v) != n
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
            or not all(math.isfinite(x) for x in v)
        ):
            raise ConfigError(f"{self._name(key)} must be a list of {n} finite numbers, got {v!r}")
        return tuple(float(x) for x in v)

    def path(self, key: str, default: Any = _MISSING, *, must_exist: bool = False) -> Any:
        """A path, resolved against the file's folder when relative."""
        v = self.string(key, default)
        if v is default and default is not _MISSING:
            return v
        p = Path(v).expanduser()
        if not p.is_absolute() and self.base is not None:
            p = self.base / p
        if must_exist and not p.exists():
            raise ConfigError(f"{self._name(key)}: {p} does not exist")
        return p

    def table(self, key: str, default: Any = _MISSING) -> Table:
        v = self.raw(key, {} if default is not _MISSING else _MISSING)
        return Table(
            v,
            where=f"{self.where} [{key}]" if "[" not in self.where else f"{self.where[:-1]}.{key}]",
            base=self.base,
        )

    def done(self) -> None:
        """Raise ConfigError if the table holds keys that were never read."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise ConfigError(f"{self.where}: unknown key(s) {', '.join(map(repr, unknown))}")

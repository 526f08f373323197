"""Output folders that never destroy anything they do not own.

Policy (docs/safety.md):

* a command writes into a new folder, or into an existing one that is empty or holds a
  biofoot output of the same command (recognised by the marker file :data:`MARKER`, which
  lists the entries the command wrote);
* an existing non-empty folder that is not such an output is refused before any work unless
  ``force=True``; even then only the entries the command writes are replaced, every other
  file survives;
* a path that exists and is not a folder is refused before any work;
* the work goes into a hidden temporary folder inside the output folder and is moved into
  place, entry by entry with :func:`os.replace`, only on success; a failure removes the
  temporary folder (and the output folder, when this call created it and left it empty).

Two policies for entries written by an earlier run of the same command that this run does not
write again: ``stale="remove"`` (a new segmentation replaces the whole set of STLs) or
``stale="keep"`` (a rebuild of one bone keeps the other bones' files, records are merged).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from biofoot import __version__
from biofoot.errors import InputError
from biofoot.io.atomic import fix_modes, umask, write_text

log = logging.getLogger(__name__)

#: Marker file of a biofoot output folder: the command and the entries it owns.
MARKER = ".biofoot-output.json"
#: Prefix of the temporary work folder inside an output folder.
TMP_PREFIX = ".biofoot-tmp-"


def read_marker(path: Path) -> dict | None:
    """The marker of an output folder, or None when it has none (or an unreadable one)."""
    try:
        data = json.loads((Path(path) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("command"), str):
        return None
    files = data.get("files", [])
    data["files"] = [f for f in files if isinstance(f, str)] if isinstance(files, list) else []
    return data


def _entries(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir() if p.name != MARKER)


def check_out_dir(
    path: str | os.PathLike[str],
    command: str,
    *,
    force: bool = False,
    legacy: Callable[[Path], bool] | None = None,
) -> Path:
    """Refuse an output path before any work is done; returns it as a Path.

    Parameters
    ----------
    path : path-like
        The output folder.
    command : str
        The command that writes it (e.g. ``"segment"``, ``"run:solve"``).
    force : bool
        Accept a non-empty folder that is not an output of ``command``.
    legacy : callable, optional
        ``legacy(path) -> bool`` recognises an output of ``command`` written before markers
        existed.

    Raises
    ------
    InputError
        ``path`` is a file (or other non-folder), or a non-empty folder that is not an output
        of ``command`` and ``force`` is off.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a folder; give a folder for the outputs")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{path}: {parent} is a file, not a folder")
            break
    if not path.is_dir():
        return path
    entries = [e for e in _entries(path) if not e.startswith(TMP_PREFIX)]
    if not entries or force:
        return path
    marker = read_marker(path)
    if marker is not None and marker["command"] == command:
        return path
    if marker is None and legacy is not None and legacy(path):
        return path
    what = f"a biofoot {marker['command']} output" if marker else "files that biofoot did not write"
    shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
    raise InputError(
        f"{path}: folder holds {what} ({len(entries)} entries: {shown}); refusing to write "
        f"the {command} output there: choose a new folder, or pass --force (only the files "
        f"{command} writes are replaced)"
    )


def _replace(src: Path, dst: Path) -> None:
    if dst.is_dir() and not dst.is_symlink() and src.is_dir():
        old = dst.with_name(f"{TMP_PREFIX}old-{dst.name}-{os.getpid()}")
        os.replace(dst, old)
        os.replace(src, dst)
        shutil.rmtree(old, ignore_errors=True)
    elif dst.is_dir() and not dst.is_symlink():
        shutil.rmtree(dst)
        os.replace(src, dst)
    else:
        if src.is_dir() and (dst.exists() or dst.is_symlink()):
            dst.unlink()
        os.replace(src, dst)


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists() or p.is_symlink():
        p.unlink()


@contextlib.contextmanager
def owned_dir(
    path: str | os.PathLike[str],
    command: str,
    *,
    force: bool = False,
    stale: str = "remove",
    legacy: Callable[[Path], bool] | None = None,
) -> Iterator[Path]:
    """Yield a temporary folder whose entries move into ``path`` on success.

    See the module docstring for the policy; :func:`check_out_dir` runs first, so a refused
    folder costs no work. ``stale`` is ``"remove"`` or ``"keep"``.
    """
    if stale not in ("remove", "keep"):
        raise ValueError(f"stale must be 'remove' or 'keep', got {stale!r}")
    path = check_out_dir(path, command, force=force, legacy=legacy)
    created = not path.exists()
    # an output of this command from before markers existed: all its entries are owned
    adopt = bool(not created and read_marker(path) is None and legacy is not None and legacy(path))
    path.mkdir(parents=True, exist_ok=True)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=TMP_PREFIX, dir=path))
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                path.rmdir()
        raise
    try:
        yield tmp
        _commit(tmp, path, command, stale, adopt)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                path.rmdir()
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _commit(tmp: Path, path: Path, command: str, stale: str, adopt: bool = False) -> None:
    fix_modes(tmp)
    prev = read_marker(path)
    before = set(prev["files"]) if prev and prev["command"] == command else set()
    if adopt:
        before = {e for e in _entries(path) if not e.startswith(TMP_PREFIX)}
    new = _entries(tmp)
    for name in new:
        _replace(tmp / name, path / name)
    owned = set(new)
    for name in sorted(before - owned):
        if stale == "remove":
            _remove(path / name)
        elif (path / name).exists():
            owned.add(name)
    marker = {"command": command, "biofoot_version": __version__, "files": sorted(owned)}
    mtmp = tmp.with_name(f"{TMP_PREFIX}marker-{os.getpid()}")
    mtmp.write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")
    os.chmod(mtmp, 0o666 & ~umask())
    os.replace(mtmp, path / MARKER)
    log.debug("%s: %d entries written by %s", path, len(new), command)


def claim_dir(
    path: str | os.PathLike[str],
    command: str,
    entries: list[str],
    *,
    force: bool = False,
    legacy: Callable[[Path], bool] | None = None,
) -> Path:
    """Check ``path`` like :func:`check_out_dir`, create it and record ``entries`` as owned.

    For outputs written piece by piece (the case runner's root folder).
    """
    path = check_out_dir(path, command, force=force, legacy=legacy)
    path.mkdir(parents=True, exist_ok=True)
    prev = read_marker(path)
    owned = set(prev["files"]) if prev and prev["command"] == command else set()
    owned.update(entries)
    marker = {"command": command, "biofoot_version": __version__, "files": sorted(owned)}
    write_text(path / MARKER, json.dumps(marker, indent=1) + "\n")
    return path

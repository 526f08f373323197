"""Reading mesh files through meshio at one guarded boundary.

meshio raises many exception types on a corrupt file, and for some (a random-bytes ``.vtu``)
calls ``sys.exit`` with its own message; :func:`read_meshio` turns all of them into an
:class:`~biofoot.errors.InputError` naming the file.
"""

from __future__ import annotations

import os
from pathlib import Path

from biofoot.errors import InputError


def read_meshio(path: str | os.PathLike[str]):
    """``meshio.read(path)``; any failure (SystemExit included) is an InputError naming it."""
    import meshio

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: mesh file not found")
    try:
        return meshio.read(path)
    except SystemExit as exc:  # meshio's VTU reader exits on a file it cannot parse
        raise InputError(
            f"{path}: not a readable {path.suffix or 'mesh'} file (meshio gave up)"
        ) from exc
    except Exception as exc:  # meshio raises many kinds
        text = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise InputError(f"{path}: cannot read mesh ({type(exc).__name__}: {text})") from exc

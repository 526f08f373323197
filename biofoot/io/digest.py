"""Content digests of the files a stage reads, for the case runner's cache keys.

A file's digest is the SHA-256 of its bytes. A folder's digest covers every non-hidden file
below it (relative path + content), so a file edited, added, removed or renamed changes it.
Large folders (a CT series over :data:`FULL_HASH_MAX_BYTES` in all) are keyed per file by
relative path, size, modification time (ns) and the SHA-256 of the first
:data:`HEADER_BYTES` bytes (a DICOM file's header) instead of the whole content: reading a
1 GB series at every ``biofoot run`` would cost more than the stage it guards. The same rule
applies to one large file.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

#: Folders (or files) up to this total size are hashed in full.
FULL_HASH_MAX_BYTES = 256 * 1024**2
#: Bytes of each file hashed for a large folder or file (with its size and mtime).
HEADER_BYTES = 64 * 1024
_CHUNK = 1024**2


def _files(root: Path) -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        out.extend(Path(dirpath) / n for n in sorted(filenames) if not n.startswith("."))
    return out


def _update_full(h, path: Path) -> None:
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)


def _update_header(h, path: Path) -> None:
    st = path.stat()
    h.update(f"{st.st_size}:{st.st_mtime_ns}:".encode())
    with path.open("rb") as fh:
        h.update(fh.read(HEADER_BYTES))


def content_digest(path: str | os.PathLike[str]) -> str:
    """SHA-256 hex digest of a file's or folder's content (see the module docstring)."""
    path = Path(path)
    h = hashlib.sha256()
    if path.is_file():
        h.update(b"file:")
        big = path.stat().st_size > FULL_HASH_MAX_BYTES
        (_update_header if big else _update_full)(h, path)
        return h.hexdigest()
    if not path.is_dir():
        return "missing"
    files = _files(path)
    big = sum(f.stat().st_size for f in files) > FULL_HASH_MAX_BYTES
    h.update(b"dir-header:" if big else b"dir:")
    for f in files:
        h.update(f.relative_to(path).as_posix().encode() + b"\0")
        (_update_header if big else _update_full)(h, f)
        h.update(b"\0")
    return h.hexdigest()

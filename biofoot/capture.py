"""Routing what C libraries print (VTK, MeshFix, Gmsh) into the log.

Compiled libraries write warnings straight to the process's stdout/stderr file descriptors,
past Python's logging: ``MeshFix could not fix everything``, VTK's X-server and OpenGL notes.
:func:`library_output` points descriptors 1 and 2 at a temporary file for the duration of one
library call and replays what was written there as DEBUG log lines (``-vv`` shows them).
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no libc symbol table (unusual platforms)
        pass


@contextmanager
def library_output(what: str, logger: logging.Logger | None = None) -> Iterator[None]:
    """Capture descriptor-level output during the block into ``logger`` at DEBUG.

    Keep the block to the library call itself: Python output of the same process during the
    block (a log line from another thread) is captured too.

    Parameters
    ----------
    what : str
        Prefix of the log lines (the library: ``"vtk"``, ``"meshfix"``).
    """
    logger = logger or log
    try:
        fds = (sys.stdout.fileno(), sys.stderr.fileno())
    except (AttributeError, OSError, ValueError):  # no real descriptors (some test runners)
        fds = (1, 2)
    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except (AttributeError, OSError, ValueError):
            pass
    _flush_c_stdio()
    saved = [os.dup(fd) for fd in fds]
    with tempfile.TemporaryFile() as tmp:
        for fd in fds:
            os.dup2(tmp.fileno(), fd)
        try:
            yield
        finally:
            _flush_c_stdio()
            for fd, old in zip(fds, saved, strict=True):
                os.dup2(old, fd)
                os.close(old)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", errors="replace")
            for line in text.splitlines():
                if line.strip():
                    logger.debug("%s: %s", what, line.rstrip())

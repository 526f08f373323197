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
    fds = (1, 2)  # what C libraries write to, whatever sys.stdout/sys.stderr are now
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


@contextmanager
def relay_stdout(what: str, logger: logging.Logger | None = None, every: float = 2.0):
    """Relay what a library prints (descriptors 1 and 2) during the block as log lines, as it
    is printed: every line at DEBUG, and the latest stdout line at INFO at most every ``every``
    seconds (Gmsh's progress: ``Meshing 3D...``, ``Optimizing volume 1``...).

    The log handlers writing to stderr are pointed at a copy of the original descriptor 2 for
    the duration, so log lines are not fed back into the relay.
    """
    import threading
    import time

    from biofoot import progress

    logger = logger or log
    for st in (sys.stdout, sys.stderr):
        try:
            st.flush()
        except (AttributeError, OSError, ValueError):
            pass
    _flush_c_stdio()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    handlers = [
        h
        for h in logging.getLogger().handlers
        if isinstance(h, logging.StreamHandler) and _fd_of(h.stream) == 2
    ]
    err = os.fdopen(os.dup(saved[2]), "w", buffering=1)
    old_streams = [h.setStream(err) for h in handlers]
    threads = []

    def pump(r: int, fd: int) -> None:
        last = 0.0
        with os.fdopen(r, "r", errors="replace") as src:
            for line in src:
                line = line.strip()
                if not line:
                    continue
                logger.debug("%s: %s", what, line)
                now = time.monotonic()
                if fd == 1 and now - last >= every:
                    last = now
                    logger.info("%s: %s", what, line)
                    progress.touch()

    for fd in (1, 2):
        r, w = os.pipe()
        os.dup2(w, fd)
        os.close(w)
        threads.append(threading.Thread(target=pump, args=(r, fd), daemon=True))
        threads[-1].start()
    try:
        yield
    finally:
        _flush_c_stdio()
        for fd in (1, 2):
            os.dup2(saved[fd], fd)  # closes the pipe's last write end: the pump sees EOF
            os.close(saved[fd])
        for th in threads:
            th.join(timeout=5.0)
        for h, old in zip(handlers, old_streams, strict=True):
            h.setStream(old)
        err.close()


def _fd_of(stream) -> int | None:
    try:
        return stream.fileno()
    except (AttributeError, OSError, ValueError):
        return None

"""Progress reporting shared by library and CLI.

Library code wraps long loops in :func:`track` or reports a long iteration through
:class:`Progress`; both show a tqdm bar when the CLI (or a user) switched bars on with
:func:`enable` (a terminal), and otherwise write an INFO log line at most every
:data:`LOG_EVERY_S` seconds, so a long step is never silent in a log file either. A blocking call
that cannot report (a sparse factorisation, a mesher) runs inside :func:`heartbeat`, which logs
"still running" when nothing else was reported for :data:`LOG_EVERY_S`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import TypeVar

T = TypeVar("T")

log = logging.getLogger(__name__)

#: Longest silence (s) of a long step: a progress log line comes at least this often.
LOG_EVERY_S = 5.0

_ENABLED = False
#: monotonic time of the last progress output (bar update or log line)
_LAST = [time.monotonic()]


def enable(on: bool = True) -> None:
    """Switch tqdm progress bars on (CLI on a terminal) or off (library default, tests)."""
    global _ENABLED
    _ENABLED = bool(on)


def enabled() -> bool:
    """Whether progress bars are currently shown."""
    return _ENABLED


def touch() -> None:
    """Note that something was just reported (resets the :func:`heartbeat` clock)."""
    _LAST[0] = time.monotonic()


def since_last() -> float:
    """Seconds since the last progress output."""
    return time.monotonic() - _LAST[0]


class Progress:
    """Progress of one long step: ``update(n, **postfix)`` per item or iteration.

    Parameters
    ----------
    desc : str
        What is running (``"pmg solve"``, ``"surfaces"``).
    total : int, optional
        Expected count (a maximum for an iteration that may stop early).
    unit : str
        Unit of the count (``"it"``, ``"bone"``).
    """

    def __init__(self, desc: str, total: int | None = None, unit: str = "it"):
        self.desc, self.total, self.unit = desc, total, unit
        self.n = 0
        self.t0 = self._last_log = time.monotonic()
        self.postfix: dict[str, str] = {}
        self._bar = None
        if _ENABLED:
            from tqdm import tqdm

            self._bar = tqdm(desc=desc, total=total, leave=False, unit=unit, dynamic_ncols=True)

    def update(self, n: int = 1, **postfix: object) -> None:
        """Advance by ``n``; ``postfix`` (e.g. ``residual="1e-4"``) is shown beside the count."""
        self.n += n
        self.postfix = {k: str(v) for k, v in postfix.items()}
        touch()
        if self._bar is not None:
            if postfix:
                self._bar.set_postfix(self.postfix, refresh=False)
            self._bar.update(n)
            return
        now = time.monotonic()
        if now - self._last_log >= LOG_EVERY_S:
            self._last_log = now
            log.info("%s", self.line())

    def line(self) -> str:
        """One line: ``desc: n/total unit, postfix (elapsed s)``."""
        count = f"{self.n}/{self.total}" if self.total else str(self.n)
        extra = "".join(f", {k} {v}" for k, v in self.postfix.items())
        return f"{self.desc}: {count} {self.unit}{extra} ({time.monotonic() - self.t0:.0f} s)"

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def track(iterable: Iterable[T], desc: str, total: int | None = None) -> Iterator[T]:
    """Iterate over ``iterable``, reporting progress labelled ``desc`` (see :class:`Progress`)."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    with Progress(desc, total) as p:
        for item in iterable:
            yield item
            p.update()


#: Longest silence of a :func:`heartbeat` (s).
HEARTBEAT_MAX_S = 60.0


@contextmanager
def heartbeat(desc: str, every: float = LOG_EVERY_S) -> Iterator[None]:
    """Log ``desc: still running (N s)`` whenever nothing was reported for a while as the block
    runs (a daemon thread; for calls that cannot report their own progress).

    The silence allowed is ``every`` seconds at first and grows with the elapsed time (a quarter
    of it, at most :data:`HEARTBEAT_MAX_S`), so a 10-minute step logs a few dozen lines, not 120.
    """
    stop = threading.Event()
    t0 = time.monotonic()

    def beat() -> None:
        while not stop.wait(min(every, 1.0)):
            quiet = min(HEARTBEAT_MAX_S, max(every, 0.25 * (time.monotonic() - t0)))
            if since_last() >= quiet:
                log.info("%s: still running (%.0f s)", desc, time.monotonic() - t0)
                touch()

    th = threading.Thread(target=beat, name=f"heartbeat {desc}", daemon=True)
    touch()
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join()

"""Progress reporting shared by library and CLI.

Library code wraps long loops in :func:`track`; it shows a tqdm bar only when the CLI (or a
user) switched bars on with :func:`enable`, and otherwise just iterates. Stage-level progress
goes through ``logging`` as staged log lines.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_ENABLED = False


def enable(on: bool = True) -> None:
    """Switch tqdm progress bars on (CLI) or off (library default, tests)."""
    global _ENABLED
    _ENABLED = bool(on)


def enabled() -> bool:
    """Whether progress bars are currently shown."""
    return _ENABLED


def track(iterable: Iterable[T], desc: str, total: int | None = None) -> Iterator[T]:
    """Iterate over ``iterable``, showing a progress bar labelled ``desc`` when enabled."""
    if not _ENABLED:
        yield from iterable
        return
    from tqdm import tqdm

    yield from tqdm(iterable, desc=desc, total=total, leave=False, unit="it", dynamic_ncols=True)

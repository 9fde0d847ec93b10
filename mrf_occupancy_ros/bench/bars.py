"""How mrf_bench's items show how far they are: ``with bars(total, what) as advance:``, then
``advance(scans)`` as scans are done. mrf_bench passes tqdm bars on a terminal
(main.scan_bars); ``no_bars``, the items' default, shows nothing, and ``no_advance``
counts nothing."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext

Advance = Callable[[int], object]
Bars = Callable[[int, str], AbstractContextManager[Advance]]


def no_advance(scans: int) -> None:
    """Count nothing."""


def no_bars(total: int, what: str) -> AbstractContextManager[Advance]:
    """A bar that shows nothing."""
    return nullcontext(no_advance)

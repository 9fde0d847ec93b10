"""Memory for large grid layers: anonymous maps whose pages can be handed back early.

A layer of a big map is one large array. Growing the map copies it into a larger one, and
with plain allocations the old array stays whole until the copy ends: for a moment the
process holds both. Layers made here live in a private anonymous memory map (zero pages
until written, as calloc gives), so a copy can return the old array's pages to the
operating system as soon as their rows are copied (madvise MADV_DONTNEED): the peak of a
growth is then the new layers plus one block of rows, not the new plus the old layer.
Where the platform has no madvise, arrays are plain numpy ones and nothing is released;
where an advice is refused (a kernel without transparent huge pages, memory locked by
mlockall as real-time setups do), it is not given and the copy goes on as a plain one.
"""

from __future__ import annotations

import contextlib
import mmap

import numpy as np

RELEASABLE = hasattr(mmap, "MADV_DONTNEED") and hasattr(mmap, "MAP_PRIVATE")
HUGE_PAGES = hasattr(mmap, "MADV_HUGEPAGE")
SMALLEST_MAPPED = 1 << 22
"""Layers of fewer bytes (4 MiB) are plain numpy arrays: releasing them early saves little."""
BLOCK_BYTES = 1 << 24
"""Rows are copied in blocks of about this many bytes (16 MiB), each released after it."""


def zeroed(shape: tuple[int, int], dtype: type) -> np.ndarray:
    """A zero-filled C-contiguous array; large ones in an anonymous map (see the module)."""
    size = int(np.prod(shape)) * np.dtype(dtype).itemsize
    if not RELEASABLE or size < SMALLEST_MAPPED:
        return np.zeros(shape, dtype=dtype)
    memory = mmap.mmap(-1, size, flags=mmap.MAP_PRIVATE, prot=mmap.PROT_READ | mmap.PROT_WRITE)
    if HUGE_PAGES:  # as numpy asks for its own large arrays: fewer TLB misses in the kernels
        with contextlib.suppress(OSError):  # none in this kernel: a hint, as numpy treats it
            memory.madvise(mmap.MADV_HUGEPAGE)
    return np.frombuffer(memory, dtype=dtype).reshape(shape)


def _mapping(array: np.ndarray) -> mmap.mmap | None:
    """The anonymous map ``array`` (made by zeroed, whole and in its own order) lives in,
    else None."""
    if not array.flags.c_contiguous:
        return None
    base = array.base
    while isinstance(base, np.ndarray):
        base = base.base
    if isinstance(base, memoryview):  # np.frombuffer keeps the map behind a memoryview
        base = base.obj
    return base if isinstance(base, mmap.mmap) and len(base) == array.nbytes else None


def move_rows(
    old: np.ndarray, new: np.ndarray, first: int, last: int, row0: int, cols: slice, fill: float | int = 0
) -> None:
    """``new[row0 + r, cols] = old[r]`` for the rows r in [first, last), in blocks, and
    release the pages of ``old`` up to each block's end as it is copied (when ``old`` came
    from zeroed): afterwards ``old`` reads as zeros there and must not be used again. If
    the system refuses a release, the rest is copied without releasing: every row is
    still copied from pages not yet released. A non-zero ``fill`` is written to the
    block's new rows outside ``cols`` as it is copied (a filled layer is then written a
    block at a time, not filled whole beside the old one)."""
    memory = _mapping(old)
    row_bytes = old.shape[1] * old.itemsize
    block = max(1, BLOCK_BYTES // max(1, row_bytes))
    released = 0
    for start in range(first, last, block):
        stop = min(last, start + block)
        if fill != 0:
            new[row0 + start : row0 + stop, : cols.start] = fill
            new[row0 + start : row0 + stop, cols.stop :] = fill
        new[row0 + start : row0 + stop, cols] = old[start:stop]
        if memory is not None:
            end = (stop * row_bytes // mmap.PAGESIZE) * mmap.PAGESIZE  # whole pages before row ``stop``
            if end > released:
                try:
                    memory.madvise(mmap.MADV_DONTNEED, released, end - released)
                except OSError:  # e.g. EINVAL on locked pages
                    memory = None
                released = end

"""The engine of the per-scan hot path: the numpy reference, or the numba kernels of
compiled.py. Both give bit-identical maps, so a mapper may move from one to the other
between two scans.

numba is imported, and its cached machine code loaded (compiled, the first time after an
install: ten seconds or more), only when asked for. ``kernels()`` loads them in the
caller's thread, for a library user or a test that wants the compiled path from the
first scan. A process that must answer at once (the node) calls ``load_in_background()``
first: its mappers start on the numpy engine and take the kernels for the next scan once
they are ready. A replay starts the load in the background too, plans its bags meanwhile
and waits for the rest (``loaded_kernels``): offline nothing is gained by mapping at numpy
speed. Without numba (or with NUMBA_DISABLE_JIT)
there are no kernels and the numpy engine does everything.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from types import ModuleType

_lock = threading.Lock()
_loaded = threading.Event()
_kernels: ModuleType | None = None
_loader: threading.Thread | None = None
_helper: ThreadPoolExecutor | None = None
_stages: dict[str, ThreadPoolExecutor] = {}
_CORES = os.cpu_count() or 1  # asked once: os.cpu_count() costs 0.04 ms, a tenth of a scan's rays
load_seconds: float | None = None
"""How long loading (or compiling) the kernels took, once they are loaded."""
load_error: str | None = None
"""Why a background load failed (the numpy engine then does everything)."""


def _load(background: bool = False) -> None:
    global _kernels, load_seconds, load_error
    started = time.perf_counter()
    try:
        from . import compiled  # imports numba

        compiled.warm_up()  # loads or compiles every kernel
        _kernels = compiled if compiled.AVAILABLE else None
    except Exception as error:
        if not background:
            raise
        load_error = f"{type(error).__name__}: {error}"
    load_seconds = time.perf_counter() - started
    _loaded.set()


def load_in_background() -> None:
    """Start loading the kernels in a thread of their own (once; later calls do nothing)."""
    global _loader
    with _lock:
        if _loader is None and not _loaded.is_set():
            _loader = threading.Thread(target=_load, args=(True,), name="numba-kernels", daemon=True)
            _loader.start()


def kernels() -> ModuleType | None:
    """The compiled kernels: loaded now in this thread unless a background load was
    started, in which case whatever is ready (None while it is still loading)."""
    if not _loaded.is_set():
        with _lock:
            if _loader is None and not _loaded.is_set():
                _load()
    return _kernels


def loaded_kernels() -> ModuleType | None:
    """The compiled kernels once loaded: the end of a background load waited for, or
    loaded now in this thread if none was started."""
    with _lock:
        started = _loader is not None
    if started:
        _loaded.wait()
    return kernels()


def ready() -> bool:
    """Whether the kernels have been loaded (or found missing)."""
    return _loaded.is_set()


def wait(timeout: float | None = None) -> bool:
    """Wait for a background load to end; True if it has."""
    return _loaded.wait(timeout)


def helper() -> ThreadPoolExecutor | None:
    """One worker thread for the half of a scan's kernels the caller does not run itself
    (the kernels release the GIL), or None on a machine with one core."""
    global _helper
    if _CORES < 2:
        return None
    with _lock:
        if _helper is None:
            _helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mrf-kernels")
    return _helper


def stage(name: str) -> ThreadPoolExecutor | None:
    """A worker thread of its own for one stage of queued work (scan_queue), running its
    tasks in the order they came; None on a machine with one core."""
    if _CORES < 2:
        return None
    with _lock:
        if name not in _stages:
            _stages[name] = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"mrf-{name}")
    return _stages[name]

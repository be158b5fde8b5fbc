"""The node process's C heap: one malloc arena, and its free pages handed back after plans.

A plan allocates and frees hundreds of MiB of numpy arrays, fcl objects and DDS buffers in
several threads (the executor's, the plan's own, DDS's). glibc gives each thread a malloc
arena of its own (up to 8 per core) and keeps what is freed in it for reuse, so the RSS
of a long-running node creeps up although its live heap does not. Measured with
``bench/soak.py`` (1000 plan cycles, the node as its own process, 2 cores): the RSS grew
16.3 MiB from cycle 200 to cycle 1000 while the live malloc heap grew 3.0 MiB (heaptrack,
the node killed at cycle 200 and at cycle 1000: python-fcl's convex objects in the
verifier's bounded table); the rest was freed memory held by 15 arenas.

So the node's console scripts run with one arena (:func:`limit_arenas`, called by
``ros/entry.py`` before the node's module is imported and starts threads), and after
every plan a daemon thread calls ``malloc_trim(0)``, which returns the free pages of the
heap to the system (:class:`HeapTrimmer`; off the callers' threads and coalesced: one
trim for any number of plans that ended while it ran). Both are glibc's; elsewhere they
do nothing.
"""

from __future__ import annotations

import ctypes
import sys
import threading
from typing import Any

#: glibc's ``mallopt`` parameter for the most arenas (malloc.h).
M_ARENA_MAX = -8


def _glibc() -> Any:
    """glibc, or None (another C library or system: nothing to tune)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        lib = ctypes.CDLL("libc.so.6")
    except OSError:
        return None
    return lib if hasattr(lib, "malloc_trim") and hasattr(lib, "mallopt") else None


def limit_arenas(n: int = 1) -> bool:
    """Let malloc use at most ``n`` arenas from now on (threads made later share them);
    True if glibc took it. Called first thing in a process, before its threads start."""
    lib = _glibc()
    return bool(lib is not None and lib.mallopt(M_ARENA_MAX, int(n)) == 1)


class HeapTrimmer:
    """Trims the C heap (``malloc_trim(0)``) on a daemon thread after each :meth:`request`;
    requests made while a trim runs are served by the next one. ``trims``: how many ran."""

    def __init__(self) -> None:
        self._lib = _glibc()
        self._wanted = threading.Event()
        self._closed = False
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.trims = 0

    @property
    def available(self) -> bool:
        """True where there is a glibc heap to trim."""
        return self._lib is not None

    def request(self) -> None:
        """Ask for a trim soon (returns at once; nothing without glibc or once closed)."""
        if self._lib is None or self._closed:
            return
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="heap_trimmer", daemon=True)
                self._thread.start()
        self._wanted.set()

    def _run(self) -> None:
        while True:
            self._wanted.wait()
            if self._closed:
                return
            self._wanted.clear()
            self._lib.malloc_trim(0)
            self.trims += 1

    def close(self, timeout: float = 1.0) -> None:
        """End the thread (after the trim it runs, if any)."""
        self._closed = True
        self._wanted.set()
        if self._thread is not None:
            self._thread.join(timeout)

"""Threads for the compiled kernels: a batch of independent rows split over the cores.

The heavy kernels (the RCA rows, the segment tests, the seeding graph's link test) are
compiled with the GIL released and answer every row (an edge sequence, a segment, a node's
candidate links) on its own. A batch cut into contiguous parts, each part solved by its own
thread and the answers put back in order, is therefore the same answer as one call, only
sooner on a machine with more than one core: the number of threads never changes a result.

``set_threads(n)`` sets how many threads (1: everything in the calling thread); the default
is the cores this process may run on, at most 2 (:data:`MAX_DEFAULT`). A worker process of
:mod:`.executor` runs with one thread, since its pool already spreads the work over the
cores. Batches too small to pay for a thread (fewer than ``min_rows`` rows) stay in the
calling thread.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np

__all__ = ["MAX_DEFAULT", "parts", "run", "set_threads", "threads"]

T = TypeVar("T")

MAX_DEFAULT = 2
"""Most threads used by default (the machines this project is measured on have 2 cores)."""

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_threads: int | None = None


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):          # not on Linux
        return os.cpu_count() or 1


def threads() -> int:
    """How many threads the kernels' batches are split over."""
    return _threads if _threads is not None else max(1, min(MAX_DEFAULT, _cores()))


def set_threads(n: int | None) -> None:
    """Use ``n`` threads (None: the default); 1 keeps every batch in the calling thread."""
    global _threads
    if n is not None and int(n) < 1:
        raise ValueError(f"threads: n must be >= 1 or None, got {n!r}")
    _threads = None if n is None else int(n)


def parts(weights: np.ndarray, min_rows: int) -> list[tuple[int, int]]:
    """Contiguous row ranges ``[r0, r1)`` covering ``len(weights)`` rows, one per thread,
    balanced by the rows' ``weights`` (e.g. their edge counts); one range when there are
    fewer than ``min_rows`` rows or one thread."""
    B = len(weights)
    n = threads()
    if n <= 1 or B < max(2, min_rows):
        return [(0, B)]
    n = min(n, B)
    cum = np.cumsum(np.asarray(weights, dtype=float) + 1.0)      # +1: a row costs something
    cuts = np.searchsorted(cum, cum[-1] * np.arange(1, n) / n, side="right")
    bounds = [0, *sorted({int(min(max(c, 1), B - 1)) for c in cuts}), B]
    return [(a, b) for a, b in zip(bounds, bounds[1:]) if b > a]


def run(fn: Callable[[int, int], T], ranges: Sequence[tuple[int, int]]) -> list[T]:
    """``[fn(r0, r1) for (r0, r1) in ranges]``, the ranges run by the threads at once (the
    last one in the calling thread); results in the order of ``ranges``."""
    if len(ranges) <= 1:
        return [fn(a, b) for a, b in ranges]
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size < len(ranges) - 1:
            _pool_size = len(ranges) - 1
            _pool = ThreadPoolExecutor(max_workers=_pool_size, thread_name_prefix="pathcoord-kernel")
        pool = _pool
    futures = [pool.submit(fn, a, b) for a, b in ranges[:-1]]
    last = fn(*ranges[-1])
    return [f.result() for f in futures] + [last]

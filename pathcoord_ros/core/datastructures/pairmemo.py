"""A compiled memo of yes/no answers about unordered pairs of ids (a hash set with one bit).

What the legs need to remember which links of the seeding visibility graph they have
tested (:class:`.legs.vgraph.SceneNodes`): a link between two obstacle nodes is the same
segment for every leg whose graph holds both nodes, so its test, tens of nanoseconds to
microseconds in the compiled world test, is made once per scene instead of once per leg.
Open addressing with linear probing over a power-of-two table of int64 entries
``key << 1 | answer`` (``key = min(a, b) * n + max(a, b)``, -1 = empty), kept at most half
full; compiled kernels look pairs up and add them with :func:`find` inside their own loops.
The memo is bounded: past ``max_entries`` it starts again empty (the answers are a cache,
never needed for correctness).
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit

EMPTY = -1


@njit(cache=True, inline="always")
def _mix(x: int) -> np.uint64:
    """splitmix64 finaliser: a well-spread hash of an int64 key."""
    z = np.uint64(x) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def pair_key(a: int, b: int, n: int) -> int:
    """The key of the unordered pair ``{a, b}`` of ids below ``n``."""
    return a * n + b if a < b else b * n + a


@njit(cache=True, inline="always")
def find(table: np.ndarray, key: int) -> int:
    """The slot of ``key`` in ``table``, or of the empty slot where it goes (the caller
    writes ``key << 1 | answer`` there: an entry ``e`` holds the answer ``e & 1``)."""
    mask = np.uint64(table.shape[0] - 1)
    slot = np.int64(_mix(key) & mask)
    while True:
        e = table[slot]
        if e == EMPTY or (e >> 1) == key:
            return slot
        slot = np.int64((np.uint64(slot) + np.uint64(1)) & mask)


@njit(cache=True, nogil=True)
def _rehash(table: np.ndarray, entries: np.ndarray) -> None:
    for e in entries:
        table[find(table, e >> 1)] = e


class PairMemo:
    """The memo: ``table`` (pass it to the kernels, with ``count``, a one-entry int64
    array they increase by the entries they add), ``n`` (ids are below it) and a lock for
    callers that share it between threads (:meth:`reserve`, then the kernel, under it)."""

    def __init__(self, n: int, max_entries: int = 1 << 23) -> None:
        self.n = int(n)
        self.max_entries = int(max_entries)
        self.table = np.full(1 << 12, EMPTY, dtype=np.int64)
        self.count = np.zeros(1, dtype=np.int64)
        self.lock = threading.Lock()
        self.restarts = 0

    def __len__(self) -> int:
        return int(self.count[0])

    def reserve(self, more: int) -> None:
        """Room for ``more`` new entries (the table doubles; past ``max_entries`` the memo
        starts again empty)."""
        need = int(self.count[0]) + int(more)
        if need > self.max_entries:
            self.table = np.full(1 << 12, EMPTY, dtype=np.int64)
            self.count[0] = 0
            self.restarts += 1
            need = int(more)
        size = len(self.table)
        if 2 * need <= size:
            return
        while 2 * need > size:
            size *= 2
        old = self.table[self.table != EMPTY]
        self.table = np.full(size, EMPTY, dtype=np.int64)
        _rehash(self.table, old)

    def nbytes(self) -> int:
        """Memory held by the table."""
        return int(self.table.nbytes)

    def __getstate__(self) -> dict:
        # a worker process gets an empty memo (the answers are a cache: not worth sending)
        return {"n": self.n, "max_entries": self.max_entries}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["n"], state["max_entries"])

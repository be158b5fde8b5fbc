"""A compiled memo of yes/no answers about unordered pairs of ids.

What the legs need to remember which links of the seeding visibility graph they have
tested (:class:`.legs.vgraph.SceneNodes`): a link between two obstacle nodes is the same
segment for every leg whose graph holds both nodes, so its test, tens of nanoseconds to
microseconds in the compiled world test, is made once per scene instead of once per leg.

Two layouts, chosen by the number of ids ``n``:

- **dense** (the triangle of every pair fits in ``dense_bytes``): two bits per pair
  (``bits``: tested, answer) at the pair's place in the upper triangle, ``n (n - 1) / 8``
  bytes (2 MiB for 4 000 ids, 128 MiB for 32 000). Never full, never restarted, one load
  per look-up. The pages are allocated by the operating system as they are first written
  (``np.zeros``), so a scene whose legs use a corner of it pays for that corner.
- **hashed** (more ids): open addressing with linear probing over a power-of-two table of
  int64 entries ``key << 1 | answer`` (``key = min(a, b) * n + max(a, b)``, -1 = empty),
  kept at most half full. Bounded: past ``max_entries`` it starts again empty (the
  answers are a cache, never needed for correctness).

Compiled kernels look pairs up with :func:`look_up` and add them with :func:`store`
inside their own loops (both layouts through one pair of calls).
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit

EMPTY = -1
#: the most bytes a dense memo may take (beyond it: the hashed layout)
DENSE_BYTES = 128 << 20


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
    """The slot of ``key`` in the hashed ``table``, or of the empty slot where it goes
    (an entry ``e`` there holds the answer ``e & 1``)."""
    mask = np.uint64(table.shape[0] - 1)
    slot = np.int64(_mix(key) & mask)
    while True:
        e = table[slot]
        if e == EMPTY or (e >> 1) == key:
            return slot
        slot = np.int64((np.uint64(slot) + np.uint64(1)) & mask)


@njit(cache=True, inline="always")
def _place(a: int, b: int, n: int) -> int:
    """The place of the pair ``{a, b}`` (a != b) in the upper triangle, row by row."""
    if a > b:
        a, b = b, a
    return a * (2 * n - a - 1) // 2 + (b - a - 1)


@njit(cache=True, inline="always")
def look_up(bits: np.ndarray, table: np.ndarray, a: int, b: int, n: int) -> tuple[int, int]:
    """The answer for the pair ``{a, b}`` (-1: not tested yet, else 0 or 1) and the
    handle :func:`store` takes. ``bits`` not empty: the dense layout; else ``table``."""
    if bits.shape[0] > 0:
        at = _place(a, b, n)
        s = (bits[at >> 2] >> np.uint8(2 * (at & 3))) & np.uint8(3)
        return (-1 if s == 0 else int(s & np.uint8(1))), at
    key = pair_key(a, b, n)
    slot = find(table, key)
    e = table[slot]
    return (-1 if e == EMPTY else int(e & 1)), slot


@njit(cache=True, inline="always")
def store(bits: np.ndarray, table: np.ndarray, handle: int, a: int, b: int, n: int, answer: bool) -> None:
    """Remember ``answer`` for the pair ``{a, b}`` at the ``handle`` :func:`look_up`
    returned (the caller counts the entry)."""
    if bits.shape[0] > 0:
        bits[handle >> 2] |= np.uint8((2 | (1 if answer else 0)) << (2 * (handle & 3)))
    else:
        table[handle] = (pair_key(a, b, n) << 1) | (1 if answer else 0)


@njit(cache=True, nogil=True)
def _rehash(table: np.ndarray, entries: np.ndarray) -> None:
    for e in entries:
        table[find(table, e >> 1)] = e


class PairMemo:
    """The memo: ``bits`` and ``table`` (pass both to the kernels; ``bits`` is not empty
    in the dense layout, ``table`` in the hashed one), ``count`` (a one-entry int64 array
    the kernels increase by the entries they add), ``n`` (ids are below it) and a lock for
    callers that share it between threads (:meth:`reserve`, then the kernel, under it)."""

    def __init__(self, n: int, max_entries: int = 1 << 23, dense_bytes: int = DENSE_BYTES) -> None:
        self.n = int(n)
        self.max_entries = int(max_entries)
        self.dense_bytes = int(dense_bytes)
        size = (self.n * (self.n - 1) // 2 + 3) // 4
        self.dense = 0 < size <= self.dense_bytes
        self.bits = np.zeros(size if self.dense else 0, dtype=np.uint8)
        self.table = np.full(1 if self.dense else 1 << 12, EMPTY, dtype=np.int64)
        self.count = np.zeros(1, dtype=np.int64)
        self.lock = threading.Lock()
        self.restarts = 0

    def __len__(self) -> int:
        return int(self.count[0])

    def reserve(self, more: int) -> None:
        """Room for ``more`` new entries (the dense layout always has it; the hashed table
        doubles, and past ``max_entries`` starts again empty)."""
        if self.dense:
            return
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
        """Memory held by the memo (the dense layout's whole triangle, of which the
        operating system backs only the pages written)."""
        return int(self.table.nbytes + self.bits.nbytes)

    def __getstate__(self) -> dict:
        # a worker process gets an empty memo (the answers are a cache: not worth sending)
        return {"n": self.n, "max_entries": self.max_entries, "dense_bytes": self.dense_bytes}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["n"], state["max_entries"], state.get("dense_bytes", DENSE_BYTES))

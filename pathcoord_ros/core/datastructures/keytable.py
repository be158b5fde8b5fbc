"""A compiled hash table from (problem id, byte string) keys to consecutive ids.

What the modified Genetic Algorithm needs to remember which chromosomes it has evaluated
(:class:`.legs.mga.ResultStore`): a generation of many pairs' populations is looked up in
one compiled call and its new keys stored in another, instead of a Python dict, a key
list and a store call per pair. Open addressing with linear probing over a power-of-two
table kept at most half full (FNV-1a hashes of the key bytes and the problem id); the key
bytes of id ``i`` are ``kbuf[koff[i]:koff[i + 1]]``, its problem ``kuid[i]``. Keys are
never removed: a table lives as long as one batch of legs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_FNV0 = np.uint64(1469598103934665603)
_FNV1 = np.uint64(1099511628211)


@njit(cache=True, nogil=True)
def _key_hash(keys, r, nb, uid):
    """FNV-1a hash of row ``r``'s first ``nb`` key bytes and its problem ``uid``."""
    h = _FNV0 ^ np.uint64(uid)
    h *= _FNV1
    for x in range(nb):
        h = (h ^ np.uint64(keys[r, x])) * _FNV1
    return h


@njit(cache=True, nogil=True)
def _store_lookup(keys, nbytes, uid, table, kbuf, koff, kuid, out):
    """``out[r]``: the id of row r's key (problem ``uid[r]``, bytes ``keys[r, :nbytes[r]]``)
    in the open-addressing ``table`` of stored keys, or ``-1 - j`` when it is not stored,
    ``j`` the first row of this batch with the same key."""
    mask = np.uint64(table.shape[0] - 1)
    R = keys.shape[0]
    size = 1
    while size < 2 * R + 2:
        size *= 2
    lmask = np.uint64(size - 1)
    local = np.full(size, -1, dtype=np.int64)
    for r in range(R):
        nb = nbytes[r]
        h = _key_hash(keys, r, nb, uid[r])
        slot = np.int64(h & mask)
        found = -1
        while table[slot] >= 0:
            i = table[slot]
            if kuid[i] == uid[r] and koff[i + 1] - koff[i] == nb:
                same = True
                for x in range(nb):
                    if kbuf[koff[i] + x] != keys[r, x]:
                        same = False
                        break
                if same:
                    found = i
                    break
            slot = np.int64((np.uint64(slot) + np.uint64(1)) & mask)
        if found >= 0:
            out[r] = found
            continue
        ls = np.int64(h & lmask)
        first = r
        while local[ls] >= 0:
            j = local[ls]
            if uid[j] == uid[r] and nbytes[j] == nb:
                same = True
                for x in range(nb):
                    if keys[j, x] != keys[r, x]:
                        same = False
                        break
                if same:
                    first = j
                    break
            ls = np.int64((np.uint64(ls) + np.uint64(1)) & lmask)
        if first == r:
            local[ls] = r
        out[r] = -1 - first
    return out


@njit(cache=True, nogil=True)
def _store_insert(keys, nbytes, uid, rows, id0, table, kbuf, koff, kuid):
    """Store the (new, distinct) keys of ``rows`` as ids ``id0, id0 + 1, ...`` (the
    buffers have room; the table stays at most half full)."""
    mask = np.uint64(table.shape[0] - 1)
    for x in range(rows.shape[0]):
        r = rows[x]
        i = id0 + x
        nb = nbytes[r]
        koff[i + 1] = koff[i] + nb
        for y in range(nb):
            kbuf[koff[i] + y] = keys[r, y]
        kuid[i] = uid[r]
        slot = np.int64(_key_hash(keys, r, nb, uid[r]) & mask)
        while table[slot] >= 0:
            slot = np.int64((np.uint64(slot) + np.uint64(1)) & mask)
        table[slot] = i


@njit(cache=True, nogil=True)
def _store_rehash(n, kbuf, koff, kuid, table):
    """Every stored key (ids ``0..n-1``) into the empty ``table``."""
    mask = np.uint64(table.shape[0] - 1)
    for i in range(n):
        nb = koff[i + 1] - koff[i]
        h = _FNV0 ^ np.uint64(kuid[i])
        h *= _FNV1
        for x in range(nb):
            h = (h ^ np.uint64(kbuf[koff[i] + x])) * _FNV1
        slot = np.int64(h & mask)
        while table[slot] >= 0:
            slot = np.int64((np.uint64(slot) + np.uint64(1)) & mask)
        table[slot] = i


def grown(a: np.ndarray, need: int) -> np.ndarray:
    """``a``, or a copy with room for at least ``need`` entries (doubling)."""
    if len(a) >= need:
        return a
    out = np.empty((max(2 * len(a), need),) + a.shape[1:], dtype=a.dtype)
    out[:len(a)] = a
    return out


class KeyTable:
    """Keys (problem id, bytes) -> ids ``0..n-1`` in insertion order."""

    def __init__(self) -> None:
        self.n = 0
        self.table = np.full(1024, -1, dtype=np.int64)
        self.kbuf = np.empty(4096, dtype=np.uint8)
        self.koff = np.zeros(257, dtype=np.int64)
        self.kuid = np.empty(256, dtype=np.int64)

    def lookup(self, keys: np.ndarray, nbytes: np.ndarray, uid: np.ndarray) -> np.ndarray:
        """Per row r of ``keys`` (R, nb) uint8 (its first ``nbytes[r]`` bytes, problem
        ``uid[r]``): its id, or ``-1 - j`` when it is not stored, ``j`` the first row of
        this batch with the same key."""
        return _store_lookup(keys, nbytes, uid, self.table, self.kbuf, self.koff, self.kuid,
                             np.empty(len(keys), dtype=np.int64))

    def insert(self, keys: np.ndarray, nbytes: np.ndarray, uid: np.ndarray, rows: np.ndarray) -> int:
        """Store the (new, distinct) keys of rows ``rows`` as the next ids; returns the first."""
        n0, n1 = self.n, self.n + len(rows)
        if 2 * n1 > len(self.table):
            size = len(self.table)
            while 2 * n1 > size:
                size *= 2
            self.table = np.full(size, -1, dtype=np.int64)
            _store_rehash(n0, self.kbuf, self.koff, self.kuid, self.table)
        self.koff = grown(self.koff, n1 + 1)
        self.kbuf = grown(self.kbuf, int(self.koff[n0]) + int(np.sum(nbytes[rows])))
        self.kuid = grown(self.kuid, n1)
        _store_insert(keys, nbytes, uid, rows, n0, self.table, self.kbuf, self.koff, self.kuid)
        self.n = n1
        return n0

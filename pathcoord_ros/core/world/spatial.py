"""Compiled segment tests against convex obstacles: an AABB tree and the exact clip, fused.

:class:`.world.World` answers "does segment P Q pass through the interior of an
obstacle?" for up to millions of segments (the MGA's paths, the visibility graph's
links). This module holds the compiled kernels behind it:

- :func:`build_tree`: a bounding-volume hierarchy over the obstacles' axis-aligned boxes
  (median splits along the widest axis, up to ``_LEAF`` obstacles per leaf), built once
  per World, so that a segment meets only the obstacles near it instead of all of them;
- :func:`segment_first_block`: one segment's broad phase (slab test of the segment
  against the tree's boxes, then the former AABB-overlap test per obstacle) and exact
  narrow phase (Cyrus-Beck clipping against the obstacle's facet half-spaces).

The entry kernels release the GIL (``nogil``): a ROS node's other threads keep running
while a plan tests segments. Every answer is a pure function of the segment: the end points are put in a canonical
order (lexicographic) before anything is computed, and every floating-point operation is
done in one fixed order, per segment, with tolerances that are the World's (never the
batch's). So a grazing segment (along a face, through an edge or a vertex) gets the same
answer in any batch and in either direction. The tree's boxes are inflated by a margin
far above round-off, so the broad phase never drops an obstacle the exact test would
report.

Obstacle ``j`` blocks segment ``p + s d`` (``s in [0, 1]``) when
``{s : n_k . (p + s d) < b_k - tol for all facets k of j}`` has length ``> tol`` (in
metres), the definition :class:`.world.World` documents.
"""

from __future__ import annotations

from itertools import chain

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

_LEAF = 4          # obstacles per leaf of the tree
STACK = 128       # traversal stack depth (the tree's depth is about log2(n / _LEAF) + 1)
#: Size classes of :func:`overlapping_boxes` (factor 2 each; the smallest boxes share the last).
_SIZE_CLASSES = 12


@njit(cache=True, nogil=True)
def build_tree(lo: np.ndarray, hi: np.ndarray):
    """AABB tree over boxes ``lo``/``hi`` (n, 3).

    Returns ``(node_lo (K, 3), node_hi (K, 3), child (K, 2) (-1 -1 at a leaf),
    start (K,), count (K,), order (n,))``: leaf ``k`` holds obstacles
    ``order[start[k]:start[k] + count[k]]``."""
    n = lo.shape[0]
    cap = max(2 * n, 1)
    node_lo = np.empty((cap, 3))
    node_hi = np.empty((cap, 3))
    child = np.full((cap, 2), -1, dtype=np.int64)
    start = np.zeros(cap, dtype=np.int64)
    count = np.zeros(cap, dtype=np.int64)
    order = np.arange(n)
    if n == 0:
        return node_lo[:0], node_hi[:0], child[:0], start[:0], count[:0], order
    cen = 0.5 * (lo + hi)
    stack = np.empty(cap, dtype=np.int64)
    stack[0] = 0
    sp = 1
    start[0] = 0
    count[0] = n
    k_used = 1
    while sp > 0:
        sp -= 1
        k = stack[sp]
        s0 = start[k]
        c = count[k]
        for a in range(3):
            node_lo[k, a] = np.inf
            node_hi[k, a] = -np.inf
        cmin = np.full(3, np.inf)
        cmax = np.full(3, -np.inf)
        for i in range(s0, s0 + c):
            j = order[i]
            for a in range(3):
                node_lo[k, a] = min(node_lo[k, a], lo[j, a])
                node_hi[k, a] = max(node_hi[k, a], hi[j, a])
                cmin[a] = min(cmin[a], cen[j, a])
                cmax[a] = max(cmax[a], cen[j, a])
        if c <= _LEAF:
            continue
        ax = 0
        for a in range(1, 3):
            if cmax[a] - cmin[a] > cmax[ax] - cmin[ax]:
                ax = a
        seg = order[s0:s0 + c].copy()
        srt = np.argsort(cen[seg, ax], kind="mergesort")
        for i in range(c):
            order[s0 + i] = seg[srt[i]]
        half = c // 2
        left = k_used
        right = k_used + 1
        k_used += 2
        child[k, 0] = left
        child[k, 1] = right
        start[left] = s0
        count[left] = half
        start[right] = s0 + half
        count[right] = c - half
        count[k] = 0
        stack[sp] = left
        stack[sp + 1] = right
        sp += 2
    return (node_lo[:k_used].copy(), node_hi[:k_used].copy(), child[:k_used].copy(),
            start[:k_used].copy(), count[:k_used].copy(), order)


@njit(cache=True)
def canonical(x, y, p, d):
    """The segment x y in canonical order: ``p`` the lexicographically smaller end,
    ``d`` the other end minus ``p`` (written into ``p`` and ``d``)."""
    swap = False
    for a in range(3):
        if x[a] != y[a]:
            swap = x[a] > y[a]
            break
    for a in range(3):
        if swap:
            p[a] = y[a]
            d[a] = x[a] - y[a]
        else:
            p[a] = x[a]
            d[a] = y[a] - x[a]


@njit(cache=True)
def _canonical(P, Q, i, p, d):
    canonical(P[i], Q[i], p, d)


@njit(cache=True)
def _hits_box(p, d, lo, hi, margin):
    """Does the segment ``p + s d``, ``s in [0, 1]``, meet the box ``[lo, hi]`` (inflated)?"""
    t0 = 0.0
    t1 = 1.0
    for a in range(3):
        bl = lo[a] - margin
        bh = hi[a] + margin
        if d[a] == 0.0:
            if p[a] < bl or p[a] > bh:
                return False
        else:
            ta = (bl - p[a]) / d[a]
            tb = (bh - p[a]) / d[a]
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
            if t0 > t1:
                return False
    return True


@njit(cache=True)
def _clip_blocks(p, d, length, fn, fo, f0, f1, tol):
    """Cyrus-Beck: the part of ``p + s d`` strictly inside (by ``tol``) all facets
    ``f0:f1`` is longer than ``tol``."""
    s_lo = 0.0
    s_hi = 1.0
    for k in range(f0, f1):
        num = (fo[k] - tol) - (p[0] * fn[k, 0] + p[1] * fn[k, 1] + p[2] * fn[k, 2])
        den = d[0] * fn[k, 0] + d[1] * fn[k, 1] + d[2] * fn[k, 2]
        if den < 0.0:
            s_lo = max(s_lo, num / den)
        elif den > 0.0:
            s_hi = min(s_hi, num / den)
        elif num <= 0.0:
            return False
        if not s_hi > s_lo:
            return False
    return (s_hi - s_lo) * length > tol


@njit(cache=True)
def _box_overlap(p, d, alo, ahi, j, tol):
    """The former broad phase: the segment's box overlaps obstacle j's box by more than tol."""
    for a in range(3):
        q = p[a] + d[a]
        smin = min(p[a], q)
        smax = max(p[a], q)
        if not (smin < ahi[j, a] - tol and smax > alo[j, a] + tol):
            return False
    return True


@njit(cache=True)
def blocks(p, d, fn, fo, fstart, alo, ahi, j, tol):
    """Does obstacle j block the canonical segment ``p + s d`` (broad and exact test)?"""
    if not _box_overlap(p, d, alo, ahi, j, tol):
        return False
    length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return _clip_blocks(p, d, length, fn, fo, fstart[j], fstart[j + 1], tol)


@njit(cache=True)
def segment_first_block(p, d, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount, order,
                        tol, margin, stack, every, row):
    """Obstacles blocking one canonical segment ``p + s d``.

    With ``every`` False: returns the first blocking obstacle met (-1 if none). With
    ``every`` True: marks all blocking obstacles in ``row`` (n,) and returns the count."""
    if tlo.shape[0] == 0:
        return -1 if not every else 0
    length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    found = 0
    sp = 0
    stack[sp] = 0
    sp += 1
    while sp > 0:
        sp -= 1
        k = stack[sp]
        if not _hits_box(p, d, tlo[k], thi[k], margin):
            continue
        if child[k, 0] >= 0:
            stack[sp] = child[k, 0]
            stack[sp + 1] = child[k, 1]
            sp += 2
            continue
        for i in range(tstart[k], tstart[k] + tcount[k]):
            j = order[i]
            if not (_box_overlap(p, d, alo, ahi, j, tol) and _hits_box(p, d, alo[j], ahi[j], margin)):
                continue
            if _clip_blocks(p, d, length, fn, fo, fstart[j], fstart[j + 1], tol):
                if not every:
                    return j
                row[j] = True
                found += 1
    return -1 if not every else found


@njit(cache=True, nogil=True)
def segments_first_block(P, Q, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount, order,
                         tol, margin):
    """(M,) int: an obstacle blocking each segment ``P[i] -> Q[i]``, -1 if none."""
    M = P.shape[0]
    out = np.full(M, -1, dtype=np.int64)
    p = np.empty(3)
    d = np.empty(3)
    stack = np.empty(STACK, dtype=np.int64)
    row = np.zeros(1, dtype=np.bool_)
    for i in range(M):
        _canonical(P, Q, i, p, d)
        out[i] = segment_first_block(p, d, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount,
                                     order, tol, margin, stack, False, row)
    return out


@njit(cache=True, nogil=True)
def segments_all_blocks(P, Q, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount, order,
                        tol, margin, out):
    """Marks in ``out`` (M, n) every obstacle blocking each segment ``P[i] -> Q[i]``."""
    p = np.empty(3)
    d = np.empty(3)
    stack = np.empty(STACK, dtype=np.int64)
    for i in range(P.shape[0]):
        _canonical(P, Q, i, p, d)
        segment_first_block(p, d, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount, order,
                            tol, margin, stack, True, out[i])


@njit(cache=True, nogil=True)
def pair_intervals(P, D, ie, jo, fn, fo, fstart, shrink, lo_out, hi_out):
    """For each pair ``k``: the parameter interval ``[lo, hi]`` of the segment
    ``P[ie[k]] + s D[ie[k]]``, ``s`` in [0, 1], inside obstacle ``jo[k]`` shrunk by
    ``shrink`` (``n_f . x < b_f - shrink`` for every facet f; empty when hi <= lo). Stops at
    the facet that empties it, so a segment outside costs a few facets, not all."""
    for k in range(ie.shape[0]):
        e = ie[k]
        j = jo[k]
        lo = 0.0
        hi = 1.0
        for f in range(fstart[j], fstart[j + 1]):
            num = (fo[f] - shrink) - (P[e, 0] * fn[f, 0] + P[e, 1] * fn[f, 1] + P[e, 2] * fn[f, 2])
            den = D[e, 0] * fn[f, 0] + D[e, 1] * fn[f, 1] + D[e, 2] * fn[f, 2]
            if den > 0:
                hi = min(hi, num / den)
            elif den < 0:
                lo = max(lo, num / den)
            elif num <= 0:
                lo = np.inf
            if lo >= hi:
                break
        lo_out[k] = lo
        hi_out[k] = hi


def overlapping_boxes(lo_a: np.ndarray, hi_a: np.ndarray, lo_b: np.ndarray, hi_b: np.ndarray,
                      pad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` of boxes ``[lo_a[i], hi_a[i]]`` and ``[lo_b[j], hi_b[j]]`` that
    overlap (closed, grown by ``pad``), sorted by j then i: a spatial index instead of
    all-against-all tests.

    Two overlapping boxes have centres no farther apart than the sum of their half
    diagonals, so a KD-tree over A's centres, asked for the ball of radius
    ``r_b + max r_a`` around each of B's centres, gives a superset; the exact box test
    follows. A's boxes are taken in size classes (half diagonals within a factor
    ``2`` of each other, one tree each), so that one long box in A (a wall's edge) does not
    widen every ball: with one tree, a grown scan's 918 k edges against its 4 256 pieces
    gave billions of candidates and exhausted memory."""
    lo_a, hi_a = np.asarray(lo_a, float).reshape(-1, 3), np.asarray(hi_a, float).reshape(-1, 3)
    lo_b, hi_b = np.asarray(lo_b, float).reshape(-1, 3), np.asarray(hi_b, float).reshape(-1, 3)
    if not len(lo_a) or not len(lo_b):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ca, cb = (lo_a + hi_a) / 2, (lo_b + hi_b) / 2
    ra = np.linalg.norm(hi_a - lo_a, axis=1) / 2
    rb = np.linalg.norm(hi_b - lo_b, axis=1) / 2
    slack = 2 * pad + 1e-12 * (1 + np.abs(cb).max())
    top = float(ra.max())
    # class k holds the boxes with top / 2^(k+1) < r_a <= top / 2^k; the smallest ones share
    # the last class (their balls are then at most r_b + top / 2^_SIZE_CLASSES wide)
    with np.errstate(divide="ignore"):
        k = np.floor(np.log2(top / np.maximum(ra, 1e-300))) if top > 0 else np.zeros(len(ra))
    k = np.clip(np.nan_to_num(k, nan=0.0), 0, _SIZE_CLASSES).astype(np.int64)
    got_a, got_b = [], []
    for c in np.unique(k):
        sel = np.flatnonzero(k == c)
        lists = cKDTree(ca[sel]).query_ball_point(cb, rb + ra[sel].max() + slack)
        lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
        jb = np.repeat(np.arange(len(lo_b)), lens)
        ia = sel[np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=int(lens.sum()))]
        ok = np.all(lo_a[ia] <= hi_b[jb] + pad, axis=1) & np.all(hi_a[ia] >= lo_b[jb] - pad, axis=1)
        got_a.append(ia[ok])
        got_b.append(jb[ok])
    ia, jb = np.concatenate(got_a), np.concatenate(got_b)
    order = np.lexsort((ia, jb))
    return ia[order], jb[order]

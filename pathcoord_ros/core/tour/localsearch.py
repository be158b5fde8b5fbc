"""Compiled local search for the TSP polish (numba): 2-opt, Or-opt and an iterated local
search with segment-local double-bridge kicks, driven by neighbour lists and a queue of
active nodes (don't-look bits), over one dense distance matrix.

The tour is an array ``t[position] = node`` with ``pos[node] = position``, cyclic over N
nodes. 2-opt reverses the shorter side of the cycle (O(min(L, N - L))); an Or-opt move is
two or three 2-opt moves. Nothing here holds an n x n object besides the caller's matrix:
neighbour lists are (N, k), the queue and flags (N,).

Open tours (no return leg) are closed tours over N = m + 1 nodes whose node m is a DUMMY
with no row in D (``_d`` answers for it): at distance 0 from every node (free ends), or,
with a start s, at 0 from s and at ``big`` from every other node, ``big`` longer than any
open path, so that a shortest cycle runs s ... last, dummy, s. Every move then works on
the open problem unchanged; the path is the cycle cut at the dummy.

The kernels are resumable in bounded pieces (``max_pops``, kicks per call) so that the
Python caller can check a deadline between pieces (numba code cannot read the clock).
Deterministic for a seed: the kicks draw from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "greedy_edges",
    "ils_run",
    "local_search",
    "neighbour_lists",
    "tour_cost",
    "warm_up",
]


@njit(cache=True, inline="always")
def _d(D, m, s, big, a, b):
    """Distance between nodes a and b; node m is the open tour's dummy (see module doc)."""
    if a < m and b < m:
        return D[a, b]
    if a == b:
        return 0.0
    o = b if a == m else a
    if s < 0 or o == s:
        return 0.0
    return big


@njit(cache=True)
def tour_cost(D, m, s, big, t):
    """Length of the cycle t (with the dummy's distances when N = m + 1)."""
    N = t.shape[0]
    tot = 0.0
    prev = t[N - 1]
    for i in range(N):
        x = t[i]
        tot += _d(D, m, s, big, prev, x)
        prev = x
    return tot


@njit(cache=True)
def _reverse(t, pos, N, i, j):
    """Reverse the forward path from position i to position j (inclusive), or its
    complement when that is shorter (the same cycle)."""
    L = (j - i) % N + 1
    if 2 * L > N:
        i2 = (j + 1) % N
        j = (i - 1) % N
        i = i2
        L = N - L
    for _ in range(L // 2):
        x = t[i]
        y = t[j]
        t[i] = y
        pos[y] = i
        t[j] = x
        pos[x] = j
        i += 1
        if i == N:
            i = 0
        j -= 1
        if j < 0:
            j = N - 1


@njit(cache=True)
def _move2(t, pos, N, a, b, c, d):
    """Replace tour edges (a, b), (c, d) by (a, c), (b, d); b follows a and d follows c in
    one common direction (either)."""
    if t[(pos[a] + 1) % N] == b:
        _reverse(t, pos, N, pos[b], pos[c])
    else:
        _reverse(t, pos, N, pos[a], pos[d])


@njit(cache=True)
def _or_move(t, pos, N, p, s1, s2, nx, u, v):
    """Move segment s1..s2 (p s1 .. s2 nx in some direction) between u and v, v following u
    in that direction; the result reads u s2 .. s1 v."""
    if v == p:  # mirror the frame so that the first 2-opt move is not degenerate
        p, s1, s2, nx, u, v = nx, s2, s1, p, v, u
    _move2(t, pos, N, p, s1, u, v)
    if u != nx:
        _move2(t, pos, N, p, u, nx, s2)


@njit(cache=True)
def _two_opt_at(D, m, s, big, t, pos, nb, a, scan_all, eps, touched):
    """First improving 2-opt move at node a (both tour directions): candidates c from a's
    neighbour list while d(a, c) < d(a, b) (the gain criterion), or every node
    (``scan_all``: exact). Applies it; returns its gain (0: none)."""
    N = t.shape[0]
    K = nb.shape[1]
    cnt = N if scan_all else K
    for k in range(2):
        dirn = 1 - 2 * k
        b = t[(pos[a] + dirn) % N]
        dab = _d(D, m, s, big, a, b)
        for idx in range(cnt):
            c = idx if scan_all else nb[a, idx]
            if c < 0:
                break
            if c == a:
                continue
            g1 = dab - _d(D, m, s, big, a, c)
            if g1 <= eps:
                if scan_all:
                    continue
                break
            d = t[(pos[c] + dirn) % N]
            if c == b or d == a:
                continue
            delta = _d(D, m, s, big, b, d) - _d(D, m, s, big, c, d) - g1
            if delta < -eps:
                _move2(t, pos, N, a, b, c, d)
                touched[0] = a
                touched[1] = b
                touched[2] = c
                touched[3] = d
                return -delta
    return 0.0


@njit(cache=True)
def _or_at(D, m, s, big, t, pos, nb, a, scan_all, prune, eps, max_seg, touched):
    """First improving Or-opt move of a segment of 1..max_seg nodes beginning at node a
    (both directions), reinserted between two adjacent nodes either way round. Candidates
    c (the node next to a segment end x) from x's neighbour list, or every node
    (``scan_all``); with ``prune`` only while d(x, c) < the removal gain. Applies the first
    improving move; returns its gain (0: none)."""
    N = t.shape[0]
    K = nb.shape[1]
    cnt = N if scan_all else K
    ps1 = pos[a]
    for L in range(1, max_seg + 1):
        if N < L + 3:
            break
        for k in range(2):
            dirn = 1 - 2 * k
            s1 = a
            s2 = t[(ps1 + dirn * (L - 1)) % N]
            p = t[(ps1 - dirn) % N]
            nx = t[(ps1 + dirn * L) % N]
            G = _d(D, m, s, big, p, s1) + _d(D, m, s, big, s2, nx) - _d(D, m, s, big, p, nx)
            if G <= eps:
                continue
            nends = 1 if L == 1 else 2
            for ei in range(nends):
                x = s1 if ei == 0 else s2
                y = s2 if ei == 0 else s1
                for idx in range(cnt):
                    c = idx if scan_all else nb[x, idx]
                    if c < 0:
                        break
                    dxc = _d(D, m, s, big, x, c)
                    if prune and dxc >= G - eps:
                        if scan_all:
                            continue
                        break
                    if ((pos[c] - ps1) * dirn) % N < L:  # c inside the segment
                        continue
                    pc = pos[c]
                    for sk in range(2):
                        side = 1 - 2 * sk
                        e = t[(pc + side) % N]
                        if ((pos[e] - ps1) * dirn) % N < L:
                            continue
                        delta = dxc + _d(D, m, s, big, y, e) - _d(D, m, s, big, c, e) - G
                        if delta < -eps:
                            # the result must read c x .. y e; _or_move gives u s2 .. s1 v
                            # with v following u in direction dirn
                            if side == dirn:
                                u = c
                                v = e
                                flip = x == s1
                            else:
                                u = e
                                v = c
                                flip = x == s2
                            _or_move(t, pos, N, p, s1, s2, nx, u, v)
                            if flip and L > 1:
                                _move2(t, pos, N, u, s2, s1, v)
                            touched[0] = p
                            touched[1] = s1
                            touched[2] = s2
                            touched[3] = nx
                            touched[4] = u
                            touched[5] = v
                            return -delta
    return 0.0


@njit(cache=True)
def _in_chain(chain, n, a, b):
    """Whether the edge (a, b) is one of the n edges stored as pairs in ``chain``."""
    for i in range(n):
        x = chain[2 * i]
        y = chain[2 * i + 1]
        if (x == a and y == b) or (x == b and y == a):
            return True
    return False


@njit(cache=True)
def _lk_candidates(D, m, s, big, t, pos, nb, t1, e, g, floor, added, nadd, removed, nrem,
                   out_c, out_v, breadth, max_span):
    """The up to ``breadth`` best next steps of an LK chain at its free end e: nodes c from
    e's neighbour list with g - d(e, c) > floor (the gain criterion), c's tour neighbour f
    on e's side removed (f = the node before c when e follows t1), neither the new edge
    (e, c) one removed before nor (c, f) one added before; sorted by d(c, f) - d(e, c)
    (LK's look-ahead); flips that would reverse more than ``max_span`` nodes are left out
    (an array tour pays for a flip by its length). Returns how many."""
    N = t.shape[0]
    K = nb.shape[1]
    dirn = 1 if t[(pos[t1] + 1) % N] == e else -1
    nxt_e = t[(pos[e] + dirn) % N]
    n = 0
    for idx in range(K):
        c = nb[e, idx]
        if c < 0:
            break
        dec = _d(D, m, s, big, e, c)
        if g - dec <= floor:
            break
        if c == t1 or c == nxt_e or c == e:
            continue
        f = t[(pos[c] - dirn) % N]
        if f == e:
            continue
        span = ((pos[f] - pos[e]) * dirn) % N + 1  # the flip reverses e..f or the rest
        if min(span, N - span) > max_span:
            continue
        if _in_chain(removed, nrem, e, c) or _in_chain(added, nadd, c, f):
            continue
        v = _d(D, m, s, big, c, f) - dec
        # insertion into the sorted short list
        k = n
        if n < breadth:
            n += 1
        elif v <= out_v[n - 1]:
            continue
        else:
            k = n - 1
        while k > 0 and out_v[k - 1] < v:
            out_c[k] = out_c[k - 1]
            out_v[k] = out_v[k - 1]
            k -= 1
        out_c[k] = c
        out_v[k] = v
    return n


LK_DEPTH = 6
"""Flips in one Lin-Kernighan chain at most."""
LK_BREADTH = (5, 3)
"""First and second steps tried (backtracking) in a chain; one beyond."""
LK_MIN_SPAN = 1000
LK_SPAN_DIV = 10
"""A flip of the LK move reverses at most max(LK_MIN_SPAN, N // LK_SPAN_DIV) nodes."""


@njit(cache=True)
def lk_workspace(depth, b1, b2):
    """The buffers of ``_lk_at`` (allocated once per search, not per move)."""
    b = max(b1, b2, 1)
    return (np.empty(depth + 1, np.int64), np.empty(depth + 1, np.float64),
            np.empty((depth + 1, b), np.int64), np.empty(depth + 1, np.int64),
            np.empty(depth + 1, np.int64), np.empty(4 * depth, np.int64),
            np.empty(2 * depth, np.int64), np.empty(2 * depth + 2, np.int64),
            np.empty(b, np.float64), np.array([depth, b1, b2], np.int64))


@njit(cache=True)
def _lk_at(D, m, s, big, t, pos, nb, t1, eps, ws, touched):
    """A Lin-Kernighan move from node t1 (both tour directions): a chain of 2-opt flips,
    each removing the edge (t1, e) of the current tour together with an edge (c, f) near
    the free end e and adding (e, c), (t1, f); the chain goes on while its gain g (removed
    minus added, without the closing edge) stays positive and above the best closed gain,
    up to ``depth`` flips, trying the ``b1`` best first steps and ``b2`` best second steps
    (backtracking), one step beyond. Applies the best closed prefix of the first chain that
    improves the tour by more than eps (undoing the rest); the chain's nodes go to
    ``touched``. Returns (gain, nodes touched); gain 0: the tour is unchanged."""
    N = t.shape[0]
    # workspace (``lk_workspace``): per level the free end, gain and candidates; the flips
    # made; the edges added and removed
    E, G, cand, ncand, ci, flips, added, removed, vals, shape = ws
    depth = shape[0]
    b1 = shape[1]
    b2 = shape[2]
    max_span = max(LK_MIN_SPAN, N // LK_SPAN_DIV)
    for k in range(2):
        dirn = 1 - 2 * k
        t2 = t[(pos[t1] + dirn) % N]
        E[0] = t2
        G[0] = _d(D, m, s, big, t1, t2)
        removed[0] = t1
        removed[1] = t2
        best = eps
        keep = 0
        level = 0
        ncand[0] = _lk_candidates(D, m, s, big, t, pos, nb, t1, t2, G[0], 0.0, added, 0,
                                  removed, 1, cand[0], vals, b1, max_span)
        ci[0] = 0
        while True:
            if ci[level] >= ncand[level]:
                if keep > 0 or level == 0:
                    break
                level -= 1  # backtrack: undo the flip that led to this level
                _move2(t, pos, N, flips[4 * level], flips[4 * level + 1],
                       flips[4 * level + 2], flips[4 * level + 3])
                continue
            c = cand[level, ci[level]]
            ci[level] += 1
            e = E[level]
            dd = 1 if t[(pos[t1] + 1) % N] == e else -1
            f = t[(pos[c] - dd) % N]
            _move2(t, pos, N, t1, e, f, c)  # edges (t1, e), (f, c) -> (t1, f), (e, c)
            flips[4 * level] = t1
            flips[4 * level + 1] = f
            flips[4 * level + 2] = e
            flips[4 * level + 3] = c
            added[2 * level] = e
            added[2 * level + 1] = c
            removed[2 * level + 2] = c
            removed[2 * level + 3] = f
            g = G[level] - _d(D, m, s, big, e, c) + _d(D, m, s, big, c, f)
            level += 1
            E[level] = f
            G[level] = g
            close = g - _d(D, m, s, big, t1, f)
            if close > best:
                best = close
                keep = level
            ncand[level] = 0
            ci[level] = 0
            if level < depth:
                br = b2 if level == 1 and keep == 0 else 1
                ncand[level] = _lk_candidates(D, m, s, big, t, pos, nb, t1, f, g, best - eps,
                                              added, level, removed, level + 1, cand[level],
                                              vals, br, max_span)
        if keep > 0:
            while level > keep:  # undo the flips past the best closed prefix
                level -= 1
                _move2(t, pos, N, flips[4 * level], flips[4 * level + 1],
                       flips[4 * level + 2], flips[4 * level + 3])
            nt = 0
            touched[nt] = t1
            nt += 1
            for i in range(keep):
                touched[nt] = flips[4 * i + 1]
                touched[nt + 1] = flips[4 * i + 2]
                touched[nt + 2] = flips[4 * i + 3]
                nt += 3
            return best, nt
    return 0.0, 0


@njit(cache=True)
def _queue_search(D, m, s, big, t, pos, nb, queue, qstate, inq, use2, useor, uselk, scan_all,
                  prune, eps, max_seg, sweep, max_pops, ws):
    """The queue search behind ``local_search`` and ``lk_search`` (``uselk``: the
    Lin-Kernighan move where 2-opt and Or-opt find nothing; ``ws`` its buffers)."""
    N = t.shape[0]
    touched = np.empty(max(6, 1 + 3 * ws[9][0]), np.int64)
    head = qstate[0]
    count = qstate[1]
    moved = qstate[2] != 0
    gain = 0.0
    pops = 0
    finished = True
    while True:
        if count == 0:
            if sweep and moved:
                moved = False
                for x in range(N):
                    queue[x] = x
                    inq[x] = True
                head = 0
                count = N
            else:
                break
        if pops >= max_pops:
            finished = False
            break
        pops += 1
        a = queue[head]
        head += 1
        if head == N:
            head = 0
        count -= 1
        inq[a] = False
        g = 0.0
        nt = 0
        if use2 and N >= 4:
            g = _two_opt_at(D, m, s, big, t, pos, nb, a, scan_all, eps, touched)
            nt = 4
        if g == 0.0 and useor:
            g = _or_at(D, m, s, big, t, pos, nb, a, scan_all, prune, eps, max_seg, touched)
            nt = 6
        if g == 0.0 and uselk and N >= 8:
            g, nt = _lk_at(D, m, s, big, t, pos, nb, a, eps, ws, touched)
        if g > 0.0:
            gain += g
            moved = True
            for i in range(nt):
                x = touched[i]
                if not inq[x]:
                    inq[x] = True
                    queue[(head + count) % N] = x
                    count += 1
    qstate[0] = head
    qstate[1] = count
    qstate[2] = 1 if moved else 0
    return finished, gain


@njit(cache=True)
def local_search(D, m, s, big, t, pos, nb, queue, qstate, inq, use2, useor, scan_all, prune,
                 eps, max_seg, sweep, max_pops):
    """First-improvement local search over the queue of active nodes (don't-look bits).

    ``queue`` (N,) is a ring buffer, ``qstate`` = [head, count, moved] and ``inq`` (N,)
    its membership flags; all three are kept between calls, so a call stopped after
    ``max_pops`` pops resumes where it stopped. With ``sweep``, an empty queue after any
    move is refilled with every node, so that the end is a true local optimum of the
    moves searched. Returns (finished, gain): gain = length removed by the moves made.
    """
    ws = lk_workspace(1, 1, 1)
    off = use2 and not use2  # a run-time False: one compiled _queue_search for all callers
    return _queue_search(D, m, s, big, t, pos, nb, queue, qstate, inq, use2, useor, off,
                         scan_all, prune, eps, max_seg, sweep, max_pops, ws)


@njit(cache=True)
def lk_search(D, m, s, big, t, pos, nb, queue, qstate, inq, eps, max_seg, max_pops, ws):
    """``local_search`` with 2-opt, Or-opt and the Lin-Kernighan move (``_lk_at``) over
    neighbour lists, from the nodes in the queue (no sweep). Returns (finished, gain)."""
    yes = max_seg >= 0
    no = not yes
    return _queue_search(D, m, s, big, t, pos, nb, queue, qstate, inq, yes, yes, yes, no, yes,
                         eps, max_seg, no, max_pops, ws)


@njit(cache=True)
def _double_bridge(D, m, s, big, t, pos, seg, buf, touched, rng):
    """Segment-local double bridge: a B C e -> a C B e with B, C of 1..seg nodes from a
    random position (the non-sequential 4-opt move 2-opt and Or-opt cannot undo).
    Returns the change of length; the six nodes whose edges changed go to ``touched``."""
    N = t.shape[0]
    i = rng.integers(0, N)
    lim = max(1, min(seg, (N - 2) // 2))
    l1 = rng.integers(1, lim + 1)
    l2 = rng.integers(1, lim + 1)
    a = t[i]
    b1 = t[(i + 1) % N]
    bl = t[(i + l1) % N]
    c1 = t[(i + l1 + 1) % N]
    cl = t[(i + l1 + l2) % N]
    e = t[(i + l1 + l2 + 1) % N]
    delta = (_d(D, m, s, big, a, c1) + _d(D, m, s, big, cl, b1) + _d(D, m, s, big, bl, e)
             - _d(D, m, s, big, a, b1) - _d(D, m, s, big, bl, c1) - _d(D, m, s, big, cl, e))
    for k in range(l2):
        buf[k] = t[(i + l1 + 1 + k) % N]
    for k in range(l1):
        buf[l2 + k] = t[(i + 1 + k) % N]
    for k in range(l1 + l2):
        p = (i + 1 + k) % N
        x = buf[k]
        t[p] = x
        pos[x] = p
    touched[0] = a
    touched[1] = b1
    touched[2] = bl
    touched[3] = c1
    touched[4] = cl
    touched[5] = e
    return delta


@njit(cache=True)
def ils_run(D, m, s, big, t, pos, nb, queue, qstate, inq, best_t, fstate, istate, eps,
            max_seg, seg, kicks, stall, max_pops, uselk, rng):
    """Up to ``kicks`` kicks of the iterated local search from the current tour ``t``
    (equal to ``best_t``): with ``uselk``, on the first call the Lin-Kernighan search
    (``lk_search``) from every node; then per kick a double bridge, the local search
    (2-opt + Or-opt, with ``uselk`` also the Lin-Kernighan move) on the touched nodes,
    keep the kicked tour when it is no longer than the best (sideways moves accepted),
    else restore the best. ``fstate`` = [best length, current length], ``istate`` =
    [kicks since the last improvement, kicks done, stopped] carry over between calls;
    stopped = 1 after ``stall`` kicks without improvement or an unfinished local search.
    Returns the kicks done in this call."""
    N = t.shape[0]
    touched = np.empty(6, np.int64)
    buf = np.empty(2 * seg + 2, np.int64)
    ws = lk_workspace(LK_DEPTH, LK_BREADTH[0], LK_BREADTH[1])
    yes = kicks >= 0  # run-time booleans, not literals: one compiled search for all callers
    no = not yes
    best = fstate[0]
    since = istate[0]
    done = 0
    if uselk and istate[1] == 0 and kicks > 0:
        for x in range(N):
            queue[x] = x
            inq[x] = True
        qstate[0] = 0
        qstate[1] = N
        qstate[2] = 0
        finished, gain = lk_search(D, m, s, big, t, pos, nb, queue, qstate, inq, eps, max_seg,
                                   max_pops, ws)
        best -= gain
        best_t[:] = t
        if not finished:
            for x in range(N):
                inq[x] = False
            istate[2] = 1
            kicks = 0
    while done < kicks:
        done += 1
        delta = _double_bridge(D, m, s, big, t, pos, seg, buf, touched, rng)
        qstate[0] = 0
        qstate[1] = 0
        qstate[2] = 0
        for i in range(6):
            x = touched[i]
            if not inq[x]:
                inq[x] = True
                queue[qstate[1]] = x
                qstate[1] += 1
        finished, gain = _queue_search(D, m, s, big, t, pos, nb, queue, qstate, inq, yes, yes,
                                       uselk, no, yes, eps, max_seg, no, max_pops, ws)
        cur = best + delta - gain
        if cur < best - eps:
            best = cur
            best_t[:] = t
            since = 0
        elif cur <= best + eps and finished:
            best_t[:] = t
            since += 1
        else:
            t[:] = best_t
            for p in range(N):
                pos[t[p]] = p
            since += 1
        if not finished:
            for x in range(N):
                inq[x] = False
            istate[2] = 1
            break
        if since >= stall:
            istate[2] = 1
            break
    fstate[0] = best
    fstate[1] = best
    istate[0] = since
    istate[1] += done
    return done


@njit(cache=True)
def _find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@njit(cache=True)
def greedy_edges(D, nb):
    """Greedy edge construction: the candidate edges (i, nb[i]) in increasing length, each
    taken when both ends have degree < 2 and it closes no cycle; the fragments (paths, or
    single nodes) are then joined end to nearest free end (over all of D) into one tour.
    Returns the tour (m,) as node order."""
    m = D.shape[0]
    K = nb.shape[1]
    ne = 0
    ei = np.empty(m * K, np.int64)
    ej = np.empty(m * K, np.int64)
    ew = np.empty(m * K, np.float64)
    for i in range(m):
        for k in range(K):
            j = nb[i, k]
            if j < 0 or j >= m:
                continue
            if j > i or not _in_list(nb, j, i):  # each undirected pair once
                ei[ne] = i
                ej[ne] = j
                ew[ne] = D[i, j]
                ne += 1
    order = np.argsort(ew[:ne], kind="mergesort")
    deg = np.zeros(m, np.int64)
    adj = np.full((m, 2), -1, np.int64)
    parent = np.arange(m)
    for q in range(ne):
        e = order[q]
        i = ei[e]
        j = ej[e]
        if deg[i] >= 2 or deg[j] >= 2:
            continue
        ri = _find(parent, i)
        rj = _find(parent, j)
        if ri == rj:
            continue
        parent[ri] = rj
        adj[i, deg[i]] = j
        deg[i] += 1
        adj[j, deg[j]] = i
        deg[j] += 1
    # fragments (paths, or single nodes): one end of each, and its other end
    seen = np.zeros(m, np.bool_)
    other_end = np.full(m, -1, np.int64)
    ends = np.empty(m, np.int64)
    nf = 0
    for x in range(m):
        if deg[x] < 2 and not seen[x]:
            tail = _walk(adj, deg, x, seen)  # marks the fragment seen
            other_end[x] = tail
            other_end[tail] = x
            ends[nf] = x
            nf += 1
    # join them: from the tail of the tour so far to the nearest free end of another fragment
    tour = np.empty(m, np.int64)
    used = np.zeros(m, np.bool_)
    n_out = 0
    cur = ends[0]
    for _ in range(nf):
        used[cur] = True
        used[other_end[cur]] = True
        prev = -1
        x = cur
        while True:
            tour[n_out] = x
            n_out += 1
            nxt = -1
            for k in range(deg[x]):
                if adj[x, k] != prev:
                    nxt = adj[x, k]
            if nxt < 0:
                break
            prev = x
            x = nxt
        best = -1
        bd = np.inf
        for f in range(nf):
            y0 = ends[f]
            if used[y0]:
                continue
            y1 = other_end[y0]
            if D[x, y0] < bd:
                bd = D[x, y0]
                best = y0
            if D[x, y1] < bd:
                bd = D[x, y1]
                best = y1
        if best < 0:
            break
        cur = best
    return tour


@njit(cache=True)
def _walk(adj, deg, x, seen):
    """Walk the fragment from its end x to the other end (marking it seen); returns that end."""
    prev = -1
    cur = x
    seen[cur] = True
    while True:
        nxt = -1
        for k in range(deg[cur]):
            if adj[cur, k] != prev:
                nxt = adj[cur, k]
        if nxt < 0:
            return cur
        prev = cur
        cur = nxt
        seen[cur] = True


@njit(cache=True)
def _in_list(nb, i, j):
    for k in range(nb.shape[1]):
        if nb[i, k] == j:
            return True
    return False


def neighbour_lists(D: np.ndarray, k: int, block: int | None = None) -> np.ndarray:
    """(m, k) int64: the k nearest other nodes of every node under D, nearest first (ties
    by index), computed in row blocks so that no second m x m array is made."""
    m = D.shape[0]
    k = max(0, min(int(k), m - 1))
    out = np.empty((m, k), dtype=np.int64)
    if k == 0:
        return out
    if block is None:
        block = max(1, (1 << 16) // max(m, 1))
    for r0 in range(0, m, block):
        r1 = min(m, r0 + block)
        rows = np.array(D[r0:r1], dtype=float)
        rows[np.arange(r1 - r0), np.arange(r0, r1)] = np.inf
        if k < m - 1:
            part = np.argpartition(rows, k, axis=1)[:, :k]
        else:
            part = np.tile(np.arange(m), (r1 - r0, 1))
        vals = np.take_along_axis(rows, part, axis=1)
        # sort by (distance, index): stable lexsort on the candidates
        idx = np.lexsort((part, vals), axis=1)
        srt = np.take_along_axis(part, idx, axis=1)
        out[r0:r1] = srt[:, :k]
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel by running them on a tiny tour:
    scripts/venv.sh calls it once, so that the first plan does not pay the compilation."""
    rng = np.random.default_rng(0)
    X = rng.random((12, 2))
    D = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(axis=2))
    nb = neighbour_lists(D, 5)
    t = greedy_edges(D, nb)
    pos = np.empty(12, np.int64)
    pos[t] = np.arange(12)
    queue = np.arange(12, dtype=np.int64)
    inq = np.ones(12, np.bool_)
    qstate = np.array([0, 12, 0], np.int64)
    local_search(D, 12, -1, 0.0, t, pos, nb, queue, qstate, inq, True, True, False, True, 1e-12, 3,
                 True, 10000)
    c = tour_cost(D, 12, -1, 0.0, t)
    for uselk in (False, True):
        ils_run(D, 12, -1, 0.0, t, pos, nb, queue, qstate, inq, t.copy(), np.array([c, c]),
                np.zeros(3, np.int64), 1e-12, 3, 30, 5, 5, 10000, uselk, rng)

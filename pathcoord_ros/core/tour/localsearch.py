"""Compiled local search for the TSP polish (numba): 2-opt, Or-opt, the Lin-Kernighan move
(chains of sequential 3-opt steps, each evaluated before it is applied) and an iterated
local search with double-bridge kicks (segment-local, or among near nodes), driven by
neighbour lists and a queue of active nodes (don't-look bits), over one dense distance
matrix.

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


@njit(cache=True, inline="always")
def _between(pos, N, a, b, c, fw):
    """Whether b lies on the tour path from a to c (inclusive), walking forward (``fw``,
    increasing positions) or backward: an O(1) position test, no walk."""
    if fw:
        return (pos[b] - pos[a]) % N <= (pos[c] - pos[a]) % N
    return (pos[a] - pos[b]) % N <= (pos[a] - pos[c]) % N


@njit(cache=True)
def _flip(t, pos, N, a, b, c, d, jr, nj):
    """``_move2`` (edges (a, b), (c, d) -> (a, c), (b, d)) recorded in the journal ``jr``
    (4 nodes per flip; undone by ``_undo``). Returns the journal's new length."""
    _move2(t, pos, N, a, b, c, d)
    jr[nj] = a
    jr[nj + 1] = b
    jr[nj + 2] = c
    jr[nj + 3] = d
    return nj + 4


@njit(cache=True)
def _undo(t, pos, N, jr, nj, keep):
    """Undo the journal's flips past its first ``keep`` entries, last first: the undo of
    (a, b), (c, d) -> (a, c), (b, d) is the flip (a, c), (b, d) -> (a, b), (c, d)."""
    while nj > keep:
        nj -= 4
        _move2(t, pos, N, jr[nj], jr[nj + 2], jr[nj + 1], jr[nj + 3])
    return nj


@njit(cache=True)
def _make3(t, pos, N, t1, t2, t3, t4, t5, t6, case, jr, nj):
    """Apply a sequential move evaluated by ``_step3`` as flips (journalled). With t2 the
    successor of t1 (in the direction of the evaluation) the tour reads
    case 0 (2-opt, t4 = pred t3): t1 t2 .. t4 t3 .. -> t1 t4 .. t2 t3 ..;
    cases 1-2 (t4 = pred t3, then a 2-opt move on the result): two flips;
    case 5 (t4 = succ t3, t6 = succ t5): t1 [t2 .. t5] [t6 .. t3] t4 -> t1 [t6 .. t3]
    [t2 .. t5] t4, three flips (the pure segment exchange: or-opt without reversal);
    case 6 (t4 = succ t3, t6 = pred t5): both segments reversed in place, two flips."""
    if case == 0:
        nj = _flip(t, pos, N, t1, t2, t4, t3, jr, nj)
    elif case <= 2:
        nj = _flip(t, pos, N, t1, t2, t4, t3, jr, nj)
        nj = _flip(t, pos, N, t1, t4, t6, t5, jr, nj)
    elif case == 5:
        nj = _flip(t, pos, N, t1, t2, t3, t4, jr, nj)
        nj = _flip(t, pos, N, t1, t3, t6, t5, jr, nj)
        nj = _flip(t, pos, N, t3, t5, t2, t4, jr, nj)
    else:
        nj = _flip(t, pos, N, t1, t2, t6, t5, jr, nj)
        nj = _flip(t, pos, N, t2, t5, t3, t4, jr, nj)
    return nj


@njit(cache=True)
def _step3(D, m, s, big, t, pos, nb, t1, t2, G0, eps, breadth, xs, nx, ys, ny, best):
    """One step of the Lin-Kernighan move: the sequential 3-opt moves that remove the
    tour edge (t1, t2) (t2 next to t1), add (t2, t3) with t3 from t2's neighbour list,
    remove (t3, t4), add (t4, t5) with t5 from t4's list, remove (t5, t6) and close with
    (t6, t1); 2-opt closes after t4 as well. Every move is EVALUATED from distances and
    O(1) position tests before anything is applied (LKH's Best3OptMove): the gain
    criterion (the partial gain G0 - d(t2, t3) and G0 - d(t2, t3) + d(t3, t4) - d(t4, t5)
    stay positive) prunes the sorted neighbour lists, at most ``breadth`` t3 and t5 each;
    edges removed in the chain (``xs``, nx pairs) are never added back, edges added
    (``ys``) never removed. Returns (status, gain): status 1: the first improving closed
    move (gain = its improvement) is in ``best`` = [t3, t4, t5, t6, case]; status 2: none
    improves, ``best`` holds the move of largest open gain (gain = that G4 > 0: the chain
    can go on from t6); status 0: nothing."""
    N = t.shape[0]
    K = nb.shape[1]
    fw = t[(pos[t1] + 1) % N] == t2
    step = 1 if fw else N - 1
    back = N - 1 if fw else 1
    suc2 = t[(pos[t2] + step) % N]
    bestG4 = eps
    found = 0
    n3 = 0
    for i3 in range(K):
        t3 = nb[t2, i3]
        if t3 < 0:
            break
        g1 = G0 - _d(D, m, s, big, t2, t3)
        if g1 <= eps:
            break
        if t3 == t1 or t3 == suc2 or _in_chain(xs, nx, t2, t3):
            continue
        n3 += 1
        if n3 > breadth:
            break
        p3 = pos[t3]
        for x4 in range(2):
            t4 = t[(p3 + back) % N] if x4 == 0 else t[(p3 + step) % N]
            if t4 == t2 or _in_chain(ys, ny, t3, t4):
                continue
            g2 = g1 + _d(D, m, s, big, t3, t4)
            if x4 == 0:
                gain = g2 - _d(D, m, s, big, t4, t1)
                if gain > eps:
                    best[0] = t3
                    best[1] = t4
                    best[4] = 0
                    return 1, gain
            p4 = pos[t4]
            suc4 = t[(p4 + step) % N]
            pre4 = t[(p4 + back) % N]
            n5 = 0
            for i5 in range(K):
                t5 = nb[t4, i5]
                if t5 < 0:
                    break
                g3 = g2 - _d(D, m, s, big, t4, t5)
                if g3 <= eps:
                    break
                if t5 == suc4 or t5 == pre4 or t5 == t1 or _in_chain(xs, nx, t4, t5):
                    continue
                if x4 == 1 and not _between(pos, N, t2, t5, t3, fw):
                    continue
                n5 += 1
                if n5 > breadth:
                    break
                p5 = pos[t5]
                for x6 in range(1 + x4):
                    if x4 == 0:
                        inside = _between(pos, N, t2, t5, t4, fw)
                        case = 1 if inside else 2
                        t6 = t[(p5 + step) % N] if inside else t[(p5 + back) % N]
                    else:
                        case = 5 + x6
                        t6 = t[(p5 + step) % N] if x6 == 0 else t[(p5 + back) % N]
                    if t6 == t1 or _in_chain(ys, ny, t5, t6):
                        continue
                    G4 = g3 + _d(D, m, s, big, t5, t6)
                    gain = G4 - _d(D, m, s, big, t6, t1)
                    if gain > eps:
                        best[0] = t3
                        best[1] = t4
                        best[2] = t5
                        best[3] = t6
                        best[4] = case
                        return 1, gain
                    if G4 > bestG4:
                        bestG4 = G4
                        found = 1
                        best[0] = t3
                        best[1] = t4
                        best[2] = t5
                        best[3] = t6
                        best[4] = case
    if found:
        return 2, bestG4
    return 0, 0.0


LK_DEPTH = 10
"""3-opt steps in one Lin-Kernighan chain at most (a 30-opt move)."""
LK_BREADTH = 5
"""t3 and t5 candidates tried per step (each after the gain criterion)."""


@njit(cache=True)
def lk_workspace(depth, breadth):
    """The buffers of ``_lk_at`` (allocated once per search, not per move): the flip
    journal, the chain's removed and added edges, the step's best move and the shape."""
    return (np.empty(4 * 3 * depth + 4, np.int64), np.empty(6 * depth + 2, np.int64),
            np.empty(4 * depth + 2, np.int64), np.empty(5, np.int64),
            np.array([depth, breadth], np.int64))


@njit(cache=True)
def _lk_at(D, m, s, big, t, pos, nb, t1, eps, ws, touched):
    """A Lin-Kernighan move from node t1, both tour directions: a chain of sequential
    3-opt steps (``_step3``, each evaluated before it is applied). The first step that
    closes with a gain is applied and ends the move; otherwise the step of largest open
    gain is applied, its closing edge (t6, t1) removed again by the next step from t2 = t6
    (LK's depth), up to ``depth`` steps while the open gain stays positive; a chain that
    never closes with a gain is undone from the journal. Returns (gain, nodes touched);
    gain 0: the tour is unchanged."""
    N = t.shape[0]
    jr, xs, ys, best, shape = ws
    depth = shape[0]
    breadth = shape[1]
    for k in range(2):
        t2 = t[(pos[t1] + (1 if k == 0 else N - 1)) % N]
        G0 = _d(D, m, s, big, t1, t2)
        nj = 0
        nx = 0
        ny = 0
        nt = 1
        touched[0] = t1
        for _ in range(depth):
            status, g = _step3(D, m, s, big, t, pos, nb, t1, t2, G0, eps, breadth, xs, nx,
                               ys, ny, best)
            if status == 0:
                break
            t3 = best[0]
            t4 = best[1]
            t5 = best[2]
            t6 = best[3]
            case = best[4]
            nj = _make3(t, pos, N, t1, t2, t3, t4, t5, t6, case, jr, nj)
            touched[nt] = t2
            touched[nt + 1] = t3
            touched[nt + 2] = t4
            nt += 3
            if case != 0:
                touched[nt] = t5
                touched[nt + 1] = t6
                nt += 2
            if status == 1:
                return g, nt
            xs[2 * nx] = t1
            xs[2 * nx + 1] = t2
            xs[2 * nx + 2] = t3
            xs[2 * nx + 3] = t4
            xs[2 * nx + 4] = t5
            xs[2 * nx + 5] = t6
            nx += 3
            ys[2 * ny] = t2
            ys[2 * ny + 1] = t3
            ys[2 * ny + 2] = t4
            ys[2 * ny + 3] = t5
            ny += 2
            t2 = t6
            G0 = g
        _undo(t, pos, N, jr, nj, 0)
    return 0.0, 0


@njit(cache=True)
def _queue_search(D, m, s, big, t, pos, nb, queue, qstate, inq, use2, useor, uselk, scan_all,
                  prune, eps, max_seg, sweep, max_pops, ws):
    """The queue search behind ``local_search`` and ``lk_search`` (``uselk``: the
    Lin-Kernighan move where 2-opt and Or-opt find nothing; ``ws`` its buffers)."""
    N = t.shape[0]
    touched = np.empty(max(6, 1 + 5 * ws[4][0]), np.int64)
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
    ws = lk_workspace(1, 1)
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
def _bridge(D, m, s, big, t, pos, i, l1, l2, buf, touched):
    """The double bridge a B C e -> a C B e with a at position i, B the next l1 nodes and
    C the l2 after them (the non-sequential 4-opt move 2-opt, Or-opt and the sequential
    LK steps cannot undo). Returns the change of length; the six nodes whose edges
    changed go to ``touched``."""
    N = t.shape[0]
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
def _double_bridge(D, m, s, big, t, pos, seg, buf, touched, rng):
    """Segment-local double bridge (``_bridge``) with B, C of 1..seg nodes from a random
    position."""
    N = t.shape[0]
    i = rng.integers(0, N)
    lim = max(1, min(seg, (N - 2) // 2))
    l1 = rng.integers(1, lim + 1)
    l2 = rng.integers(1, lim + 1)
    return _bridge(D, m, s, big, t, pos, i, l1, l2, buf, touched)


NEAR_TRIES = 8
"""Draws of ``_near_bridge`` before it falls back to the segment-local double bridge."""


@njit(cache=True)
def _near_bridge(D, m, s, big, t, pos, nb, seg, buf, touched, rng):
    """Double bridge among near nodes: from a random node a (b its successor), C begins at
    a random neighbour c1 of a and ends at a random neighbour cl of b, so that two of the
    three new edges, (a, c1) and (cl, b), are candidate edges (a short kick that the
    local search can build on, where a random one is mostly undone). The segments may be
    long (O(N) to move, like the tour's restore). Falls back to ``_double_bridge`` after
    ``NEAR_TRIES`` draws that give no valid segments."""
    N = t.shape[0]
    K = nb.shape[1]
    if K > 0 and N >= 8:
        for _ in range(NEAR_TRIES):
            i = rng.integers(0, N)
            a = t[i]
            b = t[(i + 1) % N]
            c1 = nb[a, rng.integers(0, K)]
            cl = nb[b, rng.integers(0, K)]
            if c1 < 0 or cl < 0:
                continue
            l1 = (pos[c1] - i) % N - 1
            l2 = (pos[cl] - pos[c1]) % N + 1
            if l1 >= 1 and l1 + l2 + 2 <= N:
                return _bridge(D, m, s, big, t, pos, i, l1, l2, buf, touched)
    return _double_bridge(D, m, s, big, t, pos, seg, buf, touched, rng)


@njit(cache=True)
def ils_run(D, m, s, big, t, pos, nb, queue, qstate, inq, best_t, fstate, istate, eps,
            max_seg, seg, kicks, stall, max_pops, uselk, rng):
    """Up to ``kicks`` kicks of the iterated local search from the current tour ``t``
    (equal to ``best_t``): with ``uselk``, on the first call the Lin-Kernighan search
    (``lk_search``) from every node; then per kick a double bridge (with ``uselk`` every
    other one among near nodes, ``_near_bridge``: on 1000 uniform points and TSPLIB
    ch130-a280 the two kinds alternated beat either alone), the local search (2-opt +
    Or-opt, with ``uselk`` also the Lin-Kernighan move) on the touched nodes,
    keep the kicked tour when it is no longer than the best (sideways moves accepted),
    else restore the best. ``fstate`` = [best length, current length], ``istate`` =
    [kicks since the last improvement, kicks done, stopped] carry over between calls;
    stopped = 1 after ``stall`` kicks without improvement or an unfinished local search.
    Returns the kicks done in this call."""
    N = t.shape[0]
    touched = np.empty(6, np.int64)
    buf = np.empty(max(2 * seg + 2, N), np.int64)
    ws = lk_workspace(LK_DEPTH, LK_BREADTH)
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
        if uselk and done % 2 == 1:  # alternate: near nodes, then segment-local
            delta = _near_bridge(D, m, s, big, t, pos, nb, seg, buf, touched, rng)
        else:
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

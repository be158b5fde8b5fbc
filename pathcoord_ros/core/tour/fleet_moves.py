"""Compiled (numba) moves of the fleet search: k robot routes over one length matrix.

A fleet solution is k routes. Route r begins at its robot's start ``S[r]`` and visits the
goals ``R[r, 0:cnt[r]]`` in that order; closed routes return to ``S[r]``, open ones end at
their last goal. The arrays of a solution (``Fleet`` in ``fleet.py``):

    R (k, n) goals per route, cnt (k,) route sizes, L (k,) route lengths,
    cum (k, n) length from the start to each position, rt (M,) / ps (M,) route and
    position of every goal (-1 for the starts).

The moves (each evaluated in O(1) from the two routes' ends and cumulative lengths):

* segment exchange between two routes: a segment of 0..3 goals of route A (beginning or
  ending at goal x) swapped with a segment of 0..3 goals of route B next to goal y, a
  near node of x, either way round: relocate (3..0 goals), swap (1, 1) and
  cross-exchange (up to 3 against 3);
* 2-opt* (tail exchange): A keeps its head up to x and takes B's tail from y on, and the
  other way round; with a start y, route B takes A's tail;
* inside a route: 2-opt and Or-opt (segments of 1..3, either way round) to a local
  optimum, exhaustively, for routes of at most ``ROUTE_OPT_MAX`` goals (the single-tour
  search polishes every route at the end).

Objectives: ``obj`` 0 = the makespan (longest route, then the total as tie-break; a
lexicographic order, so the search cannot cycle), 1 = the total length.

The ruin-and-recreate loop (``fleet_ils``) removes a goal and its nearest goals, inserts
them one by one where the objective grows least, runs the moves above on the routes it
changed and keeps the result when it is no worse than the best. Resumable in batches
(numba code cannot read the clock): the Python caller checks the deadline between them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["fleet_ils", "fleet_local_search", "route_length", "set_routes", "warm_up"]


@njit(cache=True, inline="always")
def _dd(D, a, b):
    """d(a, b), 0 when either is -1 (an open route's missing end)."""
    if a < 0 or b < 0:
        return 0.0
    return D[a, b]


@njit(cache=True, inline="always")
def _node(R, S, cnt, r, p, closed):
    """The node at position p of route r: its start before position 0; after the last
    goal the start again (closed) or -1 (open)."""
    if p < 0:
        return S[r]
    if p >= cnt[r]:
        return S[r] if closed else -1
    return R[r, p]


@njit(cache=True)
def route_length(D, R, S, cnt, r, closed):
    """Length of route r."""
    n = cnt[r]
    if n == 0:
        return 0.0
    tot = D[S[r], R[r, 0]]
    for p in range(1, n):
        tot += D[R[r, p - 1], R[r, p]]
    if closed:
        tot += D[R[r, n - 1], S[r]]
    return tot


@njit(cache=True)
def _refresh(D, R, S, cnt, L, cum, rt, ps, r, closed):
    """Recompute route r's length, cumulative lengths and the positions of its goals."""
    n = cnt[r]
    acc = 0.0
    prev = S[r]
    for p in range(n):
        x = R[r, p]
        acc += D[prev, x]
        cum[r, p] = acc
        rt[x] = r
        ps[x] = p
        prev = x
    if closed and n > 0:
        acc += D[prev, S[r]]
    L[r] = acc


@njit(cache=True)
def set_routes(D, R, S, cnt, L, cum, rt, ps, closed):
    """Fill L, cum, rt, ps from the routes R, cnt."""
    for r in range(R.shape[0]):
        _refresh(D, R, S, cnt, L, cum, rt, ps, r, closed)


@njit(cache=True)
def _score(L, obj):
    """(primary, secondary) of the objective: (makespan, total) or (total, makespan)."""
    mx = 0.0
    tot = 0.0
    for r in range(L.shape[0]):
        tot += L[r]
        if L[r] > mx:
            mx = L[r]
    if obj == 0:
        return mx, tot
    return tot, mx


@njit(cache=True)
def _accept(L, obj, A, la, B, lb, eps):
    """Whether new lengths la (route A) and lb (route B, -1 for none) improve the
    objective by more than eps."""
    d = la - L[A]
    if B >= 0:
        d += lb - L[B]
    if obj == 1:
        return d < -eps
    old = 0.0
    new = max(la, lb) if B >= 0 else la
    for r in range(L.shape[0]):
        if L[r] > old:
            old = L[r]
        if r != A and r != B and L[r] > new:
            new = L[r]
    if new < old - eps:
        return True
    if new > old + eps:
        return False
    return d < -eps


@njit(cache=True, inline="always")
def _ends(R, cnt, r, i, ln, rev):
    """First and last node of the segment R[r, i:i + ln], swapped when reversed."""
    if ln == 0:
        return -1, -1
    f = R[r, i]
    e = R[r, i + ln - 1]
    if rev:
        return e, f
    return f, e


@njit(cache=True)
def _splice(R, cnt, r, i, ln, src, s0, sl, srev, buf):
    """R[r] with R[r, i:i+ln] replaced by src[s0:s0+sl] (reversed if srev)."""
    n = cnt[r]
    k = 0
    for p in range(i):
        buf[k] = R[r, p]
        k += 1
    for q in range(sl):
        buf[k] = src[s0 + sl - 1 - q] if srev else src[s0 + q]
        k += 1
    for p in range(i + ln, n):
        buf[k] = R[r, p]
        k += 1
    for p in range(k):
        R[r, p] = buf[p]
    cnt[r] = k


@njit(cache=True)
def _apply_exchange(D, R, S, cnt, L, cum, rt, ps, closed, A, i, la, ra, B, j, lb, rb, buf,
                    sega, segb):
    for q in range(la):
        sega[q] = R[A, i + q]
    for q in range(lb):
        segb[q] = R[B, j + q]
    _splice(R, cnt, A, i, la, segb, 0, lb, rb, buf)
    _splice(R, cnt, B, j, lb, sega, 0, la, ra, buf)
    _refresh(D, R, S, cnt, L, cum, rt, ps, A, closed)
    _refresh(D, R, S, cnt, L, cum, rt, ps, B, closed)


@njit(cache=True)
def _others_max(L, A, B):
    """The longest route other than A and B."""
    mx = 0.0
    for r in range(L.shape[0]):
        if r != A and r != B and L[r] > mx:
            mx = L[r]
    return mx


@njit(cache=True, inline="always")
def _accept_pair(obj, LA, LB, la, lb, omax, old, eps):
    """``_accept`` for two routes A, B given the longest other route ``omax`` and the
    longest route ``old``: O(1) where the exchange loops evaluate many moves of one pair."""
    d = la - LA + lb - LB
    if obj == 1:
        return d < -eps
    new = max(max(la, lb), omax)
    if new < old - eps:
        return True
    if new > old + eps:
        return False
    return d < -eps


@njit(cache=True)
def _exchange_pair(y, A, B, S):
    """The route of node y for an exchange with a goal of route A: B, its route, when y is
    a goal; when y is a start, the first other robot starting there; -1 for none."""
    if y < 0:
        return -1
    if B >= 0:
        return B
    for r in range(S.shape[0]):
        if S[r] == y and r != A:
            return r
    return -1


@njit(cache=True)
def _try_exchange(D, R, S, cnt, L, cum, rt, ps, closed, obj, eps, x, y, buf, sega, segb):
    """First improving segment exchange that puts goal x next to node y (a goal of another
    route, or another robot's start). Applies it; returns True if one was made. The
    quantities of each hole (its boundary edges, the segment's own length) are computed
    once per segment, not once per pair of segments: the length change of A when
    R[A, i:i+la] (reversed if ra) takes the place of R[B, j:j+lb] and the latter (reversed
    if rb) the place of the former is its hole's two new boundary edges minus the old ones,
    plus the segments' own lengths moving between the routes; the same for B."""
    A = rt[x]
    px = ps[x]
    if y < 0:
        return False
    py = ps[y] if rt[y] >= 0 else -1
    B = _exchange_pair(y, A, rt[y], S)
    if B < 0 or B == A:
        return False
    na_ = cnt[A]
    nb_ = cnt[B]
    LA = L[A]
    LB = L[B]
    omax = _others_max(L, A, B)
    old = max(max(LA, LB), omax)
    for la in range(1, 4):
        for side in range(2):  # x begins (0) or ends (1) its segment
            i = px if side == 0 else px - la + 1
            if i < 0 or i + la > na_:
                continue
            pa = _node(R, S, cnt, A, i - 1, closed)
            na = _node(R, S, cnt, A, i + la, closed)
            fa = R[A, i]
            ea = R[A, i + la - 1]
            old_a = _dd(D, pa, fa) + _dd(D, ea, na)
            hole_a = _dd(D, pa, na)
            ina = cum[A, i + la - 1] - cum[A, i]
            for after in range(2):  # the segment goes after y (0) or before y (1)
                if after == 1 and py < 0:
                    continue
                # x must touch y: after y the segment begins with x, before y it ends
                ra = (side == 1) if after == 0 else (side == 0)
                ib = ea if ra else fa  # what B receives, first and last
                jb = fa if ra else ea
                for lb in range(0, 4):
                    j = py + 1 if after == 0 else py - lb
                    if j < 0 or j + lb > nb_:
                        continue
                    pb = _node(R, S, cnt, B, j - 1, closed)
                    nb = _node(R, S, cnt, B, j + lb, closed)
                    if lb > 0:
                        fb = R[B, j]
                        eb = R[B, j + lb - 1]
                        old_b = _dd(D, pb, fb) + _dd(D, eb, nb)
                        inb = cum[B, j + lb - 1] - cum[B, j]
                    else:
                        fb = -1
                        eb = -1
                        old_b = _dd(D, pb, nb)
                        inb = 0.0
                    db = _dd(D, pb, ib) + _dd(D, jb, nb) - old_b + ina - inb
                    nlb = LB + db
                    for rb in range(2):
                        if lb <= 1 and rb == 1:
                            continue
                        if lb > 0:
                            ia = eb if rb == 1 else fb
                            ja = fb if rb == 1 else eb
                            new_a = _dd(D, pa, ia) + _dd(D, ja, na)
                        else:
                            new_a = hole_a
                        nla = 0.0 if na_ - la + lb == 0 else LA + (new_a - old_a + inb - ina)
                        if _accept_pair(obj, LA, LB, nla, nlb, omax, old, eps):
                            _apply_exchange(D, R, S, cnt, L, cum, rt, ps, closed, A, i, la, ra,
                                            B, j, lb, rb == 1, buf, sega, segb)
                            return True
    return False


@njit(cache=True)
def _tails_len(D, R, S, cnt, cum, closed, A, i, B, j):
    """Length of A's head (goals before position i) followed by B's tail (from j on)."""
    head = cum[A, i - 1] if i > 0 else 0.0
    end = R[A, i - 1] if i > 0 else S[A]
    nbt = cnt[B] - j
    if nbt == 0:
        if i == 0:
            return 0.0
        return head + (D[end, S[A]] if closed else 0.0)
    tail = cum[B, cnt[B] - 1] - cum[B, j]
    last = R[B, cnt[B] - 1]
    return head + D[end, R[B, j]] + tail + (D[last, S[A]] if closed else 0.0)


@njit(cache=True)
def _try_tails(D, R, S, cnt, L, cum, rt, ps, closed, obj, eps, x, y, buf, sega, segb):
    """First improving 2-opt* move that puts goal x next to node y of another route (y
    then x, or x then y). Applies it; returns True if one was made."""
    A = rt[x]
    if y < 0 or rt[y] < 0 or rt[y] == A:
        return False
    B = rt[y]
    for v in range(2):
        if v == 0:  # A = head(A, ..x) + tail(B, y..)
            i = ps[x] + 1
            j = ps[y]
        else:  # B = head(B, ..y) + tail(A, x..)
            i = ps[x]
            j = ps[y] + 1
        la = _tails_len(D, R, S, cnt, cum, closed, A, i, B, j)
        lb = _tails_len(D, R, S, cnt, cum, closed, B, j, A, i)
        if _accept(L, obj, A, la, B, lb, eps):
            na_ = cnt[A]
            nb_ = cnt[B]
            for q in range(na_ - i):
                sega[q] = R[A, i + q]
            for q in range(nb_ - j):
                segb[q] = R[B, j + q]
            for q in range(nb_ - j):
                R[A, i + q] = segb[q]
            for q in range(na_ - i):
                R[B, j + q] = sega[q]
            cnt[A] = i + nb_ - j
            cnt[B] = j + na_ - i
            _refresh(D, R, S, cnt, L, cum, rt, ps, A, closed)
            _refresh(D, R, S, cnt, L, cum, rt, ps, B, closed)
            return True
    return False


@njit(cache=True)
def _route_2opt(D, R, S, cnt, r, closed, eps):
    """One improving 2-opt move in route r (the path start, goals..., [start]); applied.
    Returns True if one was made."""
    n = cnt[r]
    for a in range(-1, n - 1):
        u = _node(R, S, cnt, r, a, closed)
        un = R[r, a + 1]
        d1 = D[u, un]
        for b in range(a + 2, n):
            v = R[r, b]
            vn = _node(R, S, cnt, r, b + 1, closed)
            delta = D[u, v] + _dd(D, un, vn) - d1 - _dd(D, v, vn)
            if delta < -eps:
                lo = a + 1
                hi = b
                while lo < hi:
                    t = R[r, lo]
                    R[r, lo] = R[r, hi]
                    R[r, hi] = t
                    lo += 1
                    hi -= 1
                return True
    return False


@njit(cache=True)
def _route_oropt(D, R, S, cnt, r, closed, eps, buf, seg):
    """One improving Or-opt move in route r (a segment of 1..3 goals moved elsewhere in
    the route, either way round); applied. Returns True if one was made."""
    n = cnt[r]
    for ln in range(1, 4):
        for i in range(0, n - ln + 1):
            p = _node(R, S, cnt, r, i - 1, closed)
            q = _node(R, S, cnt, r, i + ln, closed)
            f = R[r, i]
            e = R[r, i + ln - 1]
            gain = _dd(D, p, f) + _dd(D, e, q) - _dd(D, p, q)
            if gain <= eps:
                continue
            for j in range(-1, n):  # insert between position j and j + 1 (j outside segment)
                if i - 1 <= j <= i + ln - 1:
                    continue
                u = _node(R, S, cnt, r, j, closed)
                w = _node(R, S, cnt, r, j + 1, closed)
                for rev in range(2):
                    a = e if rev else f
                    b = f if rev else e
                    cost = _dd(D, u, a) + _dd(D, b, w) - _dd(D, u, w)
                    if cost < gain - eps:
                        for t in range(ln):
                            seg[t] = R[r, i + ln - 1 - t] if rev else R[r, i + t]
                        k = 0
                        for t in range(n):
                            if i <= t < i + ln:
                                continue
                            buf[k] = R[r, t]
                            k += 1
                        # position of the insertion in the shortened route
                        jj = j if j < i else j - ln
                        k2 = 0
                        for t in range(jj + 1):
                            R[r, k2] = buf[t]
                            k2 += 1
                        for t in range(ln):
                            R[r, k2] = seg[t]
                            k2 += 1
                        for t in range(jj + 1, n - ln):
                            R[r, k2] = buf[t]
                            k2 += 1
                        return True
    return False


ROUTE_OPT_MAX = 100
"""Longest route (goals) that the fleet moves improve inside, exhaustively (O(n^2) a pass).
A longer one (a MIN_TOTAL fleet often gives one robot most goals) is improved inside only
by the final single-tour polish (neighbour lists): at 10 x 500 with one route of ~500
goals the passes cost 0.19 s a ruin-and-recreate step."""


@njit(cache=True)
def _route_opt(D, R, S, cnt, L, cum, rt, ps, r, closed, eps, buf, seg):
    """2-opt + Or-opt inside route r to a local optimum of both (routes of at most
    ``ROUTE_OPT_MAX`` goals; the lengths are refreshed in any case)."""
    moved = cnt[r] <= ROUTE_OPT_MAX
    while moved:
        moved = _route_2opt(D, R, S, cnt, r, closed, eps)
        if not moved:
            moved = _route_oropt(D, R, S, cnt, r, closed, eps, buf, seg)
    _refresh(D, R, S, cnt, L, cum, rt, ps, r, closed)


@njit(cache=True)
def _improve_at(D, R, S, cnt, L, cum, rt, ps, nb, closed, obj, eps, x, buf, sega, segb):
    """First improving inter-route move at goal x over its neighbour list; the two routes
    it changed are then improved inside. Returns the routes changed (-1: none)."""
    for idx in range(nb.shape[1]):
        y = nb[x, idx]
        if y < 0:
            break
        A = rt[x]
        B = rt[y]
        if B < 0:  # y is a start: the first other robot starting there
            for r in range(S.shape[0]):
                if S[r] == y and r != A:
                    B = r
                    break
        if B < 0 or B == A:
            continue
        if _try_exchange(D, R, S, cnt, L, cum, rt, ps, closed, obj, eps, x, y, buf, sega,
                         segb) or _try_tails(D, R, S, cnt, L, cum, rt, ps, closed, obj, eps,
                                             x, y, buf, sega, segb):
            _route_opt(D, R, S, cnt, L, cum, rt, ps, A, closed, eps, buf, sega)
            _route_opt(D, R, S, cnt, L, cum, rt, ps, B, closed, eps, buf, sega)
            return True
    return False


@njit(cache=True)
def fleet_local_search(D, R, S, cnt, L, cum, rt, ps, nb, goals, closed, obj, eps, max_sweeps):
    """Every route improved inside, then the inter-route moves from every goal until a
    sweep over all goals makes no move (or ``max_sweeps`` sweeps). Returns the moves made."""
    n = goals.shape[0]
    buf = np.empty(n + 8, np.int64)
    sega = np.empty(n + 8, np.int64)
    segb = np.empty(n + 8, np.int64)
    for r in range(S.shape[0]):
        _route_opt(D, R, S, cnt, L, cum, rt, ps, r, closed, eps, buf, sega)
    moves = 0
    for _ in range(max_sweeps):
        made = 0
        for q in range(n):
            x = goals[q]
            while _improve_at(D, R, S, cnt, L, cum, rt, ps, nb, closed, obj, eps, x, buf, sega,
                              segb):
                made += 1
        moves += made
        if made == 0:
            break
    return moves


@njit(cache=True)
def _remove(D, R, S, cnt, L, cum, rt, ps, x, closed):
    r = rt[x]
    p = ps[x]
    for t in range(p, cnt[r] - 1):
        R[r, t] = R[r, t + 1]
    cnt[r] -= 1
    rt[x] = -1
    _refresh(D, R, S, cnt, L, cum, rt, ps, r, closed)
    return r


@njit(cache=True)
def _insert_best(D, R, S, cnt, L, cum, rt, ps, x, closed, obj):
    """Insert goal x where the objective grows least (every position of every route);
    returns its route."""
    k = S.shape[0]
    best_r = -1
    best_p = 0
    best_a = np.inf
    best_b = np.inf
    mx = 0.0
    for r in range(k):
        if L[r] > mx:
            mx = L[r]
    for r in range(k):
        n = cnt[r]
        for p in range(n + 1):  # between position p - 1 and p
            u = _node(R, S, cnt, r, p - 1, closed)
            w = _node(R, S, cnt, r, p, closed) if n > 0 else (S[r] if closed else -1)
            inc = _dd(D, u, x) + _dd(D, x, w) - _dd(D, u, w)
            if obj == 0:
                a = max(mx, L[r] + inc)
                b = inc
            else:
                a = inc
                b = L[r] + inc
            if a < best_a or (a == best_a and b < best_b):
                best_a = a
                best_b = b
                best_r = r
                best_p = p
    r = best_r
    for t in range(cnt[r], best_p, -1):
        R[r, t] = R[r, t - 1]
    R[r, best_p] = x
    cnt[r] += 1
    _refresh(D, R, S, cnt, L, cum, rt, ps, r, closed)
    return r


@njit(cache=True)
def _ruin_seed(R, cnt, L, goals, obj, target, rng):
    """The first goal a ruin removes: for the makespan, with probability ``target`` a goal
    of the longest route (the moves that shorten it are the only ones that lower the
    objective), else any goal."""
    if obj == 0 and rng.random() < target:
        A = 0
        for r in range(L.shape[0]):
            if L[r] > L[A]:
                A = r
        if cnt[A] > 0:
            return R[A, rng.integers(0, cnt[A])]
    return goals[rng.integers(0, goals.shape[0])]


@njit(cache=True)
def _ruin_recreate_step(D, R, S, cnt, L, cum, rt, ps, nb, goals, closed, obj, eps, max_ruin,
                        target, out, touched, buf, sega, segb, rng):
    """One ruin-and-recreate step on the working solution: a seed goal and up to
    ``max_ruin`` - 1 of its nearest goals removed, inserted back one by one in random
    order where the objective grows least, the changed routes improved inside, then the
    inter-route moves from the reinserted goals."""
    k = S.shape[0]
    x = _ruin_seed(R, cnt, L, goals, obj, target, rng)
    q = rng.integers(2, max_ruin + 1)
    no = 0
    out[no] = x
    no += 1
    for idx in range(nb.shape[1]):
        if no >= q:
            break
        y = nb[x, idx]
        if y >= 0 and rt[y] >= 0:
            out[no] = y
            no += 1
    touched[:] = False
    for t in range(no):
        touched[_remove(D, R, S, cnt, L, cum, rt, ps, out[t], closed)] = True
    for t in range(no - 1, 0, -1):  # random order
        u = rng.integers(0, t + 1)
        tmp = out[t]
        out[t] = out[u]
        out[u] = tmp
    for t in range(no):
        touched[_insert_best(D, R, S, cnt, L, cum, rt, ps, out[t], closed, obj)] = True
    for r in range(k):
        if touched[r]:
            _route_opt(D, R, S, cnt, L, cum, rt, ps, r, closed, eps, buf, sega)
    for t in range(no):
        while _improve_at(D, R, S, cnt, L, cum, rt, ps, nb, closed, obj, eps, out[t], buf,
                          sega, segb):
            pass


@njit(cache=True)
def fleet_ils(D, R, S, cnt, L, cum, rt, ps, nb, goals, closed, obj, eps, best, current,
              fstate, istate, iters, stall, max_ruin, target, temp, weight, rng):
    """Up to ``iters`` ruin-and-recreate steps (``_ruin_recreate_step``) from the working
    solution, which equals the current one (``current`` = (R, cnt) copies; ``best`` the
    best one's; both kept by the caller). A step's result becomes the current solution
    when its score f = primary + ``weight`` x secondary is no worse than the current's, or
    with the simulated-annealing probability exp(-(increase) / ``temp``) (``temp`` = 0:
    never); else the working solution returns to the current one. So the makespan search
    can walk through solutions whose total (or, briefly, whose makespan) is larger to reach
    a lower makespan. The best solution (lexicographic: primary, then secondary) is kept
    apart. ``fstate`` = [current primary, current secondary, best primary, best secondary];
    ``istate`` = [steps since the best improved, steps done, stopped] carry over between
    calls (stopped after ``stall`` steps without improvement). Returns the steps done."""
    bR, bcnt = best
    cR, ccnt = current
    n = goals.shape[0]
    k = S.shape[0]
    buf = np.empty(n + 8, np.int64)
    sega = np.empty(n + 8, np.int64)
    segb = np.empty(n + 8, np.int64)
    out = np.empty(max_ruin, np.int64)
    touched = np.zeros(k, np.bool_)
    c1, c2, b1, b2 = fstate[0], fstate[1], fstate[2], fstate[3]
    since = istate[0]
    done = 0
    while done < iters:
        done += 1
        _ruin_recreate_step(D, R, S, cnt, L, cum, rt, ps, nb, goals, closed, obj, eps,
                            max_ruin, target, out, touched, buf, sega, segb, rng)
        s1, s2 = _score(L, obj)
        if s1 < b1 - eps or (s1 <= b1 + eps and s2 < b2 - eps):
            since = 0
            b1 = s1
            b2 = s2
            bR[:] = R
            bcnt[:] = cnt
        else:
            since += 1
        delta = (s1 + weight * s2) - (c1 + weight * c2)
        if delta <= eps or (temp > 0.0 and rng.random() < np.exp(-delta / temp)):
            c1 = s1
            c2 = s2
            cR[:] = R
            ccnt[:] = cnt
        else:
            R[:] = cR
            cnt[:] = ccnt
            set_routes(D, R, S, cnt, L, cum, rt, ps, closed)
        if since >= stall:
            istate[2] = 1
            break
    fstate[0] = c1
    fstate[1] = c2
    fstate[2] = b1
    fstate[3] = b2
    istate[0] = since
    istate[1] += done
    return done


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels on a tiny fleet."""
    rng = np.random.default_rng(0)
    X = rng.random((9, 2))
    D = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(axis=2))
    S = np.array([7, 8], np.int64)
    goals = np.arange(7, dtype=np.int64)
    R = np.zeros((2, 7), np.int64)
    R[0, :4] = [0, 1, 2, 3]
    R[1, :3] = [4, 5, 6]
    cnt = np.array([4, 3], np.int64)
    L = np.zeros(2)
    cum = np.zeros((2, 7))
    rt = np.full(9, -1, np.int64)
    ps = np.full(9, -1, np.int64)
    nb = np.argsort(D, axis=1)[:, 1:5].astype(np.int64)
    for closed in (True, False):
        for obj in (0, 1):
            set_routes(D, R, S, cnt, L, cum, rt, ps, closed)
            fleet_local_search(D, R, S, cnt, L, cum, rt, ps, nb, goals, closed, obj, 1e-9, 5)
            sc = np.array([L.max(), L.sum(), L.max(), L.sum()])
            fleet_ils(D, R, S, cnt, L, cum, rt, ps, nb, goals, closed, obj, 1e-9,
                      (R.copy(), cnt.copy()), (R.copy(), cnt.copy()), sc,
                      np.zeros(3, np.int64), 5, 5, 3, 0.5, 0.01, 0.1, rng)

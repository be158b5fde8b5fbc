"""The TSP stage: Hopfield network -> repair into a permutation -> local-search polish.

The paper solves the tour over the pairwise shortest-path lengths with the Hopfield-Tank
network (``hopfield.py``). Measured, the textbook network alone is not good enough for a
robot (few valid permutations, long tours), so the default pipeline here is

1. ``hopfield_run`` on the distances scaled to max 1 (a batch of restarts, the paper's
   parameters; the work is capped for large m so that it stays bounded);
2. ``repair_assignment``: the best permutation under the final outputs V (a linear
   assignment), so the decoded order is always valid; whether the raw state already was
   a strict permutation is reported;
3. ``polish``: local search (2-opt, Or-opt) and, by default ('or3'), an iterated local
   search with segment-local double-bridge kicks (the non-sequential 4-opt move that 2-opt
   and Or-opt cannot undo).

``solve_tsp`` reports what every stage contributed (``TSPResult.stages``). Other solvers
are options (``tsp.solver``): 'held_karp' (exact dynamic programme, m <= 13) and 'nearest'
(nearest-neighbour construction + the same polish). ``tsp.exact_below`` switches to
Held-Karp for small m.

Unreachable pairs (``np.inf``) are replaced by a big-M finite surrogate larger than any
finite tour, so a tour with an infinite edge is never preferred to a finite one that a
move can reach; ``solve_tsp`` re-checks small cases exactly (the caller reports any
infinite edge left: ``tour.build_tour``).
"""

from __future__ import annotations

import math
import random
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from .errors import InputError
from .hopfield import hopfield_run, is_permutation_matrix
from .params import Params

__all__ = [
    "HELD_KARP_MAX",
    "TSPResult",
    "held_karp",
    "held_karp_open",
    "hopfield_budget",
    "nearest_neighbour",
    "open_length",
    "or_opt",
    "polish",
    "repair_assignment",
    "solve_tsp",
    "tour_length",
    "two_opt",
]

HELD_KARP_MAX = 13
"""Largest m for ``held_karp`` (2^12 subsets x 12 end nodes)."""

HOPFIELD_WORK = 2.0e8
"""Cap on restarts x steps x m^3 (the cost of the network's D-term products) in solve_tsp."""

_EPS = 1e-9  # relative improvement threshold of the local searches (times the mean edge)


# ----------------------------------------------------------------------------- basics

def _as_matrix(D: np.ndarray) -> np.ndarray:
    D = np.asarray(D, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise InputError(f"distance matrix must be square, got shape {D.shape}")
    if np.isnan(D).any():
        raise InputError("distance matrix contains NaN")
    if (D < 0).any():
        raise InputError("distance matrix contains negative lengths")
    return D


def _check_order(order: Sequence[int], m: int) -> list[int]:
    o = [int(x) for x in order]
    if sorted(o) != list(range(m)):
        raise InputError(f"order {o} is not a permutation of 0..{m - 1}")
    return o


def tour_length(D: np.ndarray, order: Sequence[int]) -> float:
    """Length of the closed tour visiting ``order`` (returning to its first element)."""
    o = np.asarray(order, dtype=np.intp)
    if o.size <= 1:
        return 0.0
    return float(np.asarray(D, dtype=float)[o, np.roll(o, -1)].sum())


def big_m_surrogate(D: np.ndarray) -> tuple[np.ndarray, float | None]:
    """Replace inf by M = 2 (m max_finite + 1): any tour with an inf edge is then longer
    than every finite tour. Returns (matrix, M or None when nothing was infinite)."""
    D = np.array(D, dtype=float)
    inf = ~np.isfinite(D)
    np.fill_diagonal(inf, False)
    np.fill_diagonal(D, 0.0)
    if not inf.any():
        return D, None
    finite = D[np.isfinite(D)]
    big = 2.0 * (D.shape[0] * (finite.max() if finite.size else 1.0) + 1.0)
    D[inf] = big
    return D, big


def repair_assignment(V: np.ndarray) -> list[int]:
    """Decode network outputs ``V[x, i]`` (goal x at position i) into a permutation.

    A strict permutation state (exactly one output above 1/2 in every row and column) is
    read off as it is; any other state is repaired by the linear assignment that maximises
    sum V[x, pos(x)] (scipy's ``linear_sum_assignment``). Returns the goal at each position.
    """
    V = np.asarray(V, dtype=float)
    if V.ndim != 2 or V.shape[0] != V.shape[1]:
        raise InputError(f"V must be square, got shape {V.shape}")
    if is_permutation_matrix(V):
        return [int(x) for x in np.argmax(V, axis=0)]
    rows, cols = linear_sum_assignment(V, maximize=True)  # rows = goals, cols = positions
    order = np.empty(V.shape[0], dtype=np.intp)
    order[cols] = rows
    return [int(x) for x in order]


def nearest_neighbour(D: np.ndarray, first: int = 0) -> list[int]:
    """Greedy nearest-neighbour tour from ``first`` (ties: lowest index)."""
    D = _as_matrix(D)
    m = D.shape[0]
    if m == 0:
        return []
    left = np.ones(m, dtype=bool)
    order = [int(first)]
    left[first] = False
    for _ in range(m - 1):
        row = np.where(left, D[order[-1]], np.inf)
        nxt = int(np.argmin(row))
        if not left[nxt]:  # all remaining are inf: take the lowest index
            nxt = int(np.flatnonzero(left)[0])
        order.append(nxt)
        left[nxt] = False
    return order


def held_karp(D: np.ndarray) -> tuple[list[int], float]:
    """Exact shortest closed tour by the Held-Karp dynamic programme, m <= 13.

    dp[S, j] = shortest path from node 0 through the set S (of nodes 1..m-1) ending in j;
    computed layer by layer over |S|, vectorised over all sets of one size. O(2^m m^2).
    Returns (order beginning with 0, length); inf entries are allowed (length inf if no
    finite tour exists).
    """
    D = _as_matrix(D)
    m = D.shape[0]
    if m > HELD_KARP_MAX:
        raise InputError(f"held_karp is limited to {HELD_KARP_MAX} nodes, got {m}")
    if m <= 1:
        return list(range(m)), 0.0
    if m == 2:
        return [0, 1], float(D[0, 1] + D[1, 0])
    k = m - 1  # nodes 1..m-1 are bits 0..k-1
    full = (1 << k) - 1
    dp = np.full((1 << k, k), np.inf)
    parent = np.full((1 << k, k), -1, dtype=np.int16)
    W = D[1:, 1:]  # W[a, b] = D[a+1, b+1]
    for j in range(k):
        dp[1 << j, j] = D[0, j + 1]
    subsets = np.arange(1 << k)
    popcount = np.array([bin(s).count("1") for s in range(1 << k)])
    bits = 1 << np.arange(k)
    for size in range(2, k + 1):
        S = subsets[popcount == size]
        inS = (S[:, None] & bits[None, :]) != 0  # (n_S, k): j in S
        prev = S[:, None] ^ bits[None, :]  # S \ {j} (only meaningful where inS)
        # cand[s, j, i] = dp[S\{j}, i] + W[i, j]
        cand = dp[prev] + W.T[None, :, :]
        best = np.argmin(cand, axis=2)
        val = np.take_along_axis(cand, best[:, :, None], axis=2)[:, :, 0]
        val[~inS] = np.inf
        # i must lie in S\{j}: dp[prev, i] is inf otherwise, so argmin already avoids it
        dp[S] = val
        parent[S] = best
    last = dp[full] + D[1:, 0]
    j = int(np.argmin(last))
    length = float(last[j])
    order = []
    S = full
    while j >= 0:
        order.append(j + 1)
        pj = int(parent[S, j])
        S ^= 1 << j
        j = pj if S else -1
    order.append(0)
    order.reverse()
    return order, length


def open_length(D: np.ndarray, order: Sequence[int]) -> float:
    """Length of the open path visiting ``order`` (no return leg)."""
    o = np.asarray(order, dtype=np.intp)
    if o.size <= 1:
        return 0.0
    return float(np.asarray(D, dtype=float)[o[:-1], o[1:]].sum())


def held_karp_open(D: np.ndarray, first: int | None = None) -> tuple[list[int], float]:
    """Exact shortest open path through all m <= 13 nodes (Held-Karp over paths).

    From ``first`` when given, else between any two end nodes (free ends; the path is
    then walked from its lower-index end when D is symmetric). dp[S, j] = shortest path
    from the first node (or from anywhere) through the set S ending in j; the answer is
    min_j dp[all, j]. Independent of the dummy-node formulation ``solve_tsp`` uses for the
    heuristic solvers, so it serves as their exact check. Returns (order, length).
    """
    D = _as_matrix(D)
    m = D.shape[0]
    if m > HELD_KARP_MAX:
        raise InputError(f"held_karp_open is limited to {HELD_KARP_MAX} nodes, got {m}")
    if first is not None and not 0 <= first < m:
        raise InputError(f"first node {first} is outside 0..{m - 1}")
    if m <= 1:
        return list(range(m)), 0.0
    nodes = np.array([x for x in range(m) if x != first], dtype=np.intp)
    k = len(nodes)
    full = (1 << k) - 1
    W = D[np.ix_(nodes, nodes)]
    dp = np.full((1 << k, k), np.inf)
    parent = np.full((1 << k, k), -1, dtype=np.int16)
    for j in range(k):
        dp[1 << j, j] = D[first, nodes[j]] if first is not None else 0.0
    subsets = np.arange(1 << k)
    popcount = np.array([bin(x).count("1") for x in range(1 << k)])
    bits = 1 << np.arange(k)
    for size in range(2, k + 1):
        S = subsets[popcount == size]
        inS = (S[:, None] & bits[None, :]) != 0
        prev = S[:, None] ^ bits[None, :]
        cand = dp[prev] + W.T[None, :, :]  # cand[s, j, i] = dp[S \ {j}, i] + W[i, j]
        best = np.argmin(cand, axis=2)
        val = np.take_along_axis(cand, best[:, :, None], axis=2)[:, :, 0]
        val[~inS] = np.inf
        dp[S] = val
        parent[S] = best
    j = int(np.argmin(dp[full]))
    length = float(dp[full, j])
    rev: list[int] = []
    S = full
    while j >= 0:
        rev.append(int(nodes[j]))
        pj = int(parent[S, j])
        S ^= 1 << j
        j = pj if S else -1
    order = rev[::-1]
    if first is not None:
        order = [int(first)] + order
    elif order[0] > order[-1] and open_length(D, order[::-1]) <= length:
        order = order[::-1]
    return order, length


# ----------------------------------------------------------------------------- local search

class _Tour:
    """Array form of a cyclic tour: t[position] = node, pos[node] = position.

    2-opt moves reverse the shorter of the two sides, so their cost is O(min(L, m - L));
    Or-opt moves are composed of two or three 2-opt moves.
    """

    __slots__ = ("m", "pos", "t")

    def __init__(self, order: Sequence[int]) -> None:
        self.t = list(order)
        self.m = len(self.t)
        self.pos = [0] * self.m
        for i, x in enumerate(self.t):
            self.pos[x] = i

    def set(self, order: Sequence[int]) -> None:
        self.t[:] = order
        pos = self.pos
        for i, x in enumerate(self.t):
            pos[x] = i

    def reverse(self, i: int, j: int) -> None:
        """Reverse the forward path from position i to position j (inclusive)."""
        t, pos, m = self.t, self.pos, self.m
        L = (j - i) % m + 1
        if 2 * L > m:  # reversing the complement gives the same cycle
            i, j, L = (j + 1) % m, (i - 1) % m, m - L
        for _ in range(L // 2):
            x = t[i]
            y = t[j]
            t[i] = y
            pos[y] = i
            t[j] = x
            pos[x] = j
            i += 1
            if i == m:
                i = 0
            j -= 1
            if j < 0:
                j = m - 1

    def move2(self, a: int, b: int, c: int, d: int) -> None:
        """Replace tour edges (a, b), (c, d) by (a, c), (b, d); b follows a and d follows c
        in one common direction (either)."""
        pos = self.pos
        if self.t[(pos[a] + 1) % self.m] == b:
            self.reverse(pos[b], pos[c])
        else:
            self.reverse(pos[a], pos[d])

    def or_move(self, p: int, s1: int, s2: int, nx: int, u: int, v: int) -> None:
        """Move segment s1..s2 (p s1 .. s2 nx in some direction) between u and v, where v
        follows u in that same direction; the result reads u s2 .. s1 v."""
        if v == p:  # mirror the frame so that the first 2-opt move is not degenerate
            p, s1, s2, nx, u, v = nx, s2, s1, p, v, u
        self.move2(p, s1, u, v)  # p u .. nx s2 .. s1 v
        if u != nx:
            self.move2(p, u, nx, s2)  # p nx .. u s2 .. s1 v


def _neighbour_lists(D: np.ndarray, k: int) -> list[list[int]]:
    """The k nearest other nodes of every node, nearest first."""
    m = D.shape[0]
    k = max(0, min(k, m - 1))
    Dm = D.copy()
    np.fill_diagonal(Dm, np.inf)
    idx = np.argsort(Dm, axis=1, kind="stable")[:, :k]
    return idx.tolist()


def _local_search(Dl: list[list[float]], nb: list[list[int]], tour: _Tour, queue: deque,
                  use_2opt: bool, use_oropt: bool, prune_or: bool, eps: float,
                  deadline: float | None, max_seg: int = 3, sweep: bool = False) -> bool:
    """First-improvement local search driven by a queue of 'active' nodes (don't-look bits).

    2-opt: for node a and its tour neighbour b (both directions), try candidates c from
    a's neighbour list while d(a, c) < d(a, b) (the gain criterion; exact for 2-opt with
    full lists). Or-opt: move a segment of 1..max_seg nodes starting at a (both
    directions) between two adjacent nodes, either orientation; candidates c are
    neighbours of a segment end with d(end, c) < removal gain when ``prune_or``, all nodes
    otherwise (exact). Don't-look bits can miss a move that a change elsewhere made
    improving; ``sweep`` re-examines every node until a whole pass finds nothing, so that
    the result is a true local optimum. Returns False if the deadline stopped it.
    """
    t, pos, m = tour.t, tour.pos, tour.m
    inq = [False] * m
    for x in queue:
        inq[x] = True
    allnodes = list(range(m))
    pops = 0
    moved = False
    while queue or (sweep and moved):
        if not queue:  # a sweep over all nodes after any change
            moved = False
            queue.extend(allnodes)
            for x in allnodes:
                inq[x] = True
        pops += 1
        if deadline is not None and (pops & 63) == 0 and time.monotonic() > deadline:
            return False
        a = queue.popleft()
        inq[a] = False
        Da = Dl[a]
        touched: tuple[int, ...] = ()
        if use_2opt and m >= 4:
            for dirn in (1, -1):
                pa = pos[a]
                b = t[(pa + dirn) % m]
                dab = Da[b]
                for c in nb[a]:
                    g1 = dab - Da[c]
                    if g1 <= eps:
                        break
                    d = t[(pos[c] + dirn) % m]
                    if c == b or d == a:
                        continue
                    Dd = Dl[d]
                    if Dd[b] - Dd[c] - g1 < -eps:  # d(a,c) + d(b,d) - d(a,b) - d(c,d)
                        tour.move2(a, b, c, d)
                        touched = (a, b, c, d)
                        break
                if touched:
                    break
        if not touched and use_oropt:
            touched = _or_step(Dl, nb, tour, a, prune_or, eps, max_seg, allnodes)
        if touched:
            moved = True
            for x in touched:
                if not inq[x]:
                    inq[x] = True
                    queue.append(x)
    return True


def _or_step(Dl: list[list[float]], nb: list[list[int]], tour: _Tour, a: int, prune: bool,
             eps: float, max_seg: int, allnodes: list[int]) -> tuple[int, ...]:
    """Try one improving Or-opt move of a segment that begins at node a; apply the first."""
    t, pos, m = tour.t, tour.pos, tour.m
    for L in range(1, max_seg + 1):
        if m < L + 3:
            break
        for dirn in (1, -1):
            ps1 = pos[a]
            s1 = a
            s2 = t[(ps1 + dirn * (L - 1)) % m]
            p = t[(ps1 - dirn) % m]
            nx = t[(ps1 + dirn * L) % m]
            G = Dl[p][s1] + Dl[s2][nx] - Dl[p][nx]  # gain of taking the segment out
            if G <= eps:
                continue
            ends = ((s1, s2),) if L == 1 else ((s1, s2), (s2, s1))
            for x, y in ends:  # x will be adjacent to c, y to e
                Dx = Dl[x]
                Dy = Dl[y]
                for c in (nb[x] if prune else allnodes):
                    dxc = Dx[c]
                    if prune and dxc >= G - eps:
                        break
                    if ((pos[c] - ps1) * dirn) % m < L:  # c inside the segment (or x itself)
                        continue
                    pc = pos[c]
                    Dc = Dl[c]
                    for side in (1, -1):
                        e = t[(pc + side) % m]
                        if ((pos[e] - ps1) * dirn) % m < L:
                            continue
                        if dxc + Dy[e] - Dc[e] - G < -eps:
                            # result must read c x .. y e; or_move yields u s2..s1 v with
                            # v following u in direction dirn
                            if side == dirn:
                                u, v = c, e
                                flip = x == s1  # want u s1 .. s2 v
                            else:
                                u, v = e, c
                                flip = x == s2  # want u s1 .. s2 v (s2 next to v = c)
                            tour.or_move(p, s1, s2, nx, u, v)
                            if flip and L > 1:
                                tour.move2(u, s2, s1, v)
                            return (p, s1, s2, nx, u, v)
    return ()


def _prepare(D: np.ndarray, order: Sequence[int]) -> tuple[np.ndarray, list[int], float]:
    D = _as_matrix(D)
    m = D.shape[0]
    o = _check_order(order, m)
    Ds, _ = big_m_surrogate(D)
    Ds = 0.5 * (Ds + Ds.T)
    finite = Ds[~np.eye(m, dtype=bool)]
    scale = float(finite.mean()) if finite.size else 1.0
    return Ds, o, _EPS * max(scale, 1e-300)


def two_opt(D: np.ndarray, order: Sequence[int], deadline: float | None = None, *,
            neighbours: int | None = None) -> list[int]:
    """2-opt local optimum from ``order`` (first improvement, neighbour lists with the gain
    criterion; with the default full lists no improving 2-opt move remains)."""
    Ds, o, eps = _prepare(D, order)
    m = len(o)
    if m < 4:
        return o
    tour = _Tour(o)
    nb = _neighbour_lists(Ds, m - 1 if neighbours is None else neighbours)
    _local_search(Ds.tolist(), nb, tour, deque(o), True, False, True, eps, deadline, sweep=True)
    return list(tour.t)


def or_opt(D: np.ndarray, order: Sequence[int], deadline: float | None = None, *,
           max_segment: int = 3, exact: bool = False, neighbours: int | None = None) -> list[int]:
    """Or-opt local optimum from ``order``: move segments of 1..``max_segment`` consecutive
    nodes elsewhere (either orientation). ``exact`` tries every insertion point (no
    improving Or-opt move remains; O(m^2) per sweep); otherwise neighbour lists with the
    gain criterion d(end, c) < removal gain."""
    Ds, o, eps = _prepare(D, order)
    m = len(o)
    if m < 4:
        return o
    tour = _Tour(o)
    nb = _neighbour_lists(Ds, m - 1 if neighbours is None else neighbours)
    _local_search(Ds.tolist(), nb, tour, deque(o), False, True, not exact, eps, deadline,
                  max_segment, sweep=True)
    return list(tour.t)


def _double_bridge(tour: _Tour, rng: random.Random, max_len: int) -> tuple[int, ...]:
    """Segment-local double bridge: A B C rest -> A C B rest with short B, C (random start).

    Returns the nodes whose tour edges changed."""
    m = tour.m
    t = tour.t
    i = rng.randrange(m)
    r = t[i:] + t[:i]
    lim = max(1, min(max_len, (m - 2) // 2))
    l1 = rng.randint(1, lim)
    l2 = rng.randint(1, lim)
    x, y = 1, 1 + l1
    z = y + l2
    if z >= m:
        z = m - 1
    new = r[:x] + r[y:z] + r[x:y] + r[z:]
    touched = (r[x - 1], r[x], r[y - 1], r[y % m], r[z - 1], r[z % m])
    tour.set(new)
    return touched


def _length_list(Dl: list[list[float]], t: list[int]) -> float:
    s = 0.0
    prev = t[-1]
    for x in t:
        s += Dl[prev][x]
        prev = x
    return s


def _ils(Ds: np.ndarray, o: list[int], eps: float, deadline: float | None, seed: int,
         kicks: int, stall: int, neighbours: int | None = None,
         seg: int = 30) -> tuple[list[int], int]:
    """Iterated local search: 2-opt + Or-opt to a local optimum, then repeatedly a
    segment-local double-bridge kick followed by local search on the touched nodes;
    a kicked tour is kept when it is no longer than the best, else undone. Stops after
    ``kicks`` kicks, ``stall`` kicks without improvement, or at the deadline. Returns
    (tour, kicks done)."""
    m = len(o)
    Dl = Ds.tolist()
    nb = _neighbour_lists(Ds, m - 1 if neighbours is None else neighbours)
    tour = _Tour(o)
    if not _local_search(Dl, nb, tour, deque(o), True, True, True, eps, deadline):
        return list(tour.t), 0
    best = list(tour.t)
    best_len = _length_list(Dl, best)
    if m < 5:
        return best, 0
    rng = random.Random(seed)
    since = 0
    done = 0
    while done < kicks:
        done += 1
        if deadline is not None and time.monotonic() > deadline:
            break
        touched = _double_bridge(tour, rng, seg)
        finished = _local_search(Dl, nb, tour, deque(touched), True, True, True, eps, deadline)
        cur = _length_list(Dl, tour.t)
        if cur < best_len - eps:
            best, best_len = list(tour.t), cur
            since = 0
        elif cur <= best_len + eps and finished:
            best, best_len = list(tour.t), min(cur, best_len)  # accept sideways moves
            since += 1
        else:
            tour.set(best)
            since += 1
        if since >= stall or not finished:
            break
    # don't-look bits may have missed a move: finish with a full sweep (a true local optimum)
    tour.set(best)
    if _local_search(Dl, nb, tour, deque(best), True, True, True, eps, deadline, sweep=True):
        if _length_list(Dl, tour.t) <= best_len:
            best = list(tour.t)
    return best, done


def default_kicks(m: int) -> tuple[int, int]:
    """ILS budget (kicks, stall) for m nodes: enough for ~1 % on TSPLIB at m <= 100 within
    about a second in pure Python; grows with m, bounded."""
    kicks = int(min(10000, max(300, 40 * m)))
    stall = int(min(4000, max(150, 15 * m)))
    return kicks, stall


def polish(D: np.ndarray, order: Sequence[int], method: str = "or3",
           deadline: float | None = None, seed: int = 0, *, kicks: int | None = None,
           stall: int | None = None) -> list[int]:
    """Improve a tour by local search: 'none', '2opt', 'oropt' (2-opt + Or-opt to a joint
    local optimum) or 'or3' (2-opt + Or-opt + double-bridge kicks, iterated local search).
    Never returns a longer tour than it was given; deterministic for a seed (unless the
    deadline cuts it short)."""
    Ds, o, eps = _prepare(D, order)
    m = len(o)
    if method == "none" or m < 4:
        return o
    if method == "2opt":
        return two_opt(Ds, o, deadline)
    if method == "oropt":
        tour = _Tour(o)
        nb = _neighbour_lists(Ds, m - 1)
        _local_search(Ds.tolist(), nb, tour, deque(o), True, True, True, eps, deadline, sweep=True)
        res = list(tour.t)
    elif method == "or3":
        k0, s0 = default_kicks(m)
        res, _ = _ils(Ds, o, eps, deadline, seed, k0 if kicks is None else kicks,
                      s0 if stall is None else stall)
    else:
        raise InputError(f"unknown polish method {method!r} (none, 2opt, oropt, or3)")
    return res if tour_length(Ds, res) <= tour_length(Ds, o) else o


# ----------------------------------------------------------------------------- pipeline

@dataclass
class TSPResult:
    """A tour over nodes 0..m-1. Closed (default): ``order`` begins at ``first`` and returns
    to it. Open (``open``): ``order`` is the path, from ``first`` when one was given, else
    from its lower-index end; no return leg. ``length``: its length over the given D (inf
    if it must use an unreachable pair); ``stages``: what each stage contributed (solver,
    raw Hopfield length/validity, after repair, after polish, times)."""

    order: list[int]
    length: float
    stages: dict[str, Any] = field(default_factory=dict)
    open: bool = False


def hopfield_budget(m: int, steps: int, restarts: int,
                    work: float = HOPFIELD_WORK) -> tuple[int, int]:
    """(steps, restarts) actually run for m nodes: restarts x steps x m^3 <= ``work`` by
    first lowering the restarts, then the steps (never below 20)."""
    cube = float(m) ** 3
    r = max(1, min(restarts, int(work // max(steps * cube, 1.0))))
    s = min(steps, max(20, int(work // (r * cube))))
    return s, r


def _rotate(order: list[int], first: int) -> list[int]:
    """The cycle begun at ``first``, walked in the direction whose second node is the
    smaller of first's two tour neighbours (a canonical form; same length, symmetric D)."""
    k = order.index(first)
    o = order[k:] + order[:k]
    if len(o) > 2 and o[1] > o[-1]:
        o = [o[0]] + o[:0:-1]
    return o


def _augment(Ds: np.ndarray, first: int | None) -> np.ndarray:
    """The open problem as a closed one: a dummy node m at distance 0 from every node (free
    ends), or, with a ``first`` node, at 0 from it and at M from the others, M longer than
    any open path, so that a shortest closed tour runs first ... last, dummy, first. Every
    closed solver then solves the open problem; ``_cut_open`` reads the path back."""
    m = Ds.shape[0]
    A = np.zeros((m + 1, m + 1))
    A[:m, :m] = Ds
    if first is not None:
        big = 2.0 * (m * (float(Ds.max()) if m else 1.0) + 1.0)
        A[m, :m] = big
        A[:m, m] = big
        A[m, first] = A[first, m] = 0.0
    return A


def _cut_open(cycle: Sequence[int], m: int, first: int | None, Ds: np.ndarray) -> list[int]:
    """The open path of a closed tour over m + 1 nodes whose node m is the dummy: the cycle
    cut at the dummy. With a ``first`` node that is not next to the dummy (an unpolished
    tour), the cycle without the dummy is cut next to ``first`` instead, on the cheaper side.
    Free ends: walked from the lower-index end."""
    c = list(cycle)
    k = c.index(m)
    path = c[k + 1:] + c[:k]
    if first is not None:
        if path[0] != first:
            if path[-1] == first:
                path = path[::-1]
            else:
                i = path.index(first)
                fwd = path[i:] + path[:i]
                bwd = [fwd[0]] + fwd[:0:-1]
                path = fwd if open_length(Ds, fwd) <= open_length(Ds, bwd) else bwd
    elif len(path) > 1 and path[0] > path[-1]:
        path = path[::-1]
    return path


def _uses_surrogate(Ds: np.ndarray, order: Sequence[int], big: float, open_: bool) -> bool:
    o = np.asarray(order, dtype=np.intp)
    nxt = o[1:] if open_ else np.roll(o, -1)
    return bool((Ds[o[: len(nxt)], nxt] >= big).any())


def solve_tsp(D: np.ndarray, params: Params, first: int | None = 0,
              deadline: float | None = None, *, open_tour: bool | None = None,
              initial_order: Sequence[int] | None = None) -> TSPResult:
    """Shortest tour over the symmetric length matrix ``D`` (np.inf: unreachable).

    Closed by default; open (no return leg) with ``open_tour`` (default: the parameter
    ``tour.open``): the path from ``first``, or with ``first=None`` between two free ends.
    Strategy from ``params``: ``tsp.solver`` ('hopfield' = network + repair + polish,
    'held_karp' exact, 'nearest' = nearest neighbour + polish), ``tsp.polish``,
    ``tsp.exact_below``, ``hopfield.*``. ``initial_order`` (a permutation of 0..m-1; for an
    open tour, the path) warm-starts the polish instead of the first stage, e.g. the
    previous round's tour when the matrix changed. The network sees D scaled to max 1
    (inf pairs as 2, i.e. longer than any real pair); the rest work on D with inf replaced
    by a big-M surrogate. A passed ``deadline`` (time.monotonic()) cuts the network and
    the polish short; the result is still a valid tour.
    """
    t_all = time.perf_counter()
    D = _as_matrix(D)
    m = D.shape[0]
    open_ = bool(params["tour.open"]) if open_tour is None else bool(open_tour)
    if m == 0:
        raise InputError("solve_tsp needs at least one node")
    if first is None and not open_:
        first = 0
    if first is not None and not 0 <= first < m:
        raise InputError(f"first node {first} is outside 0..{m - 1}")
    init = None if initial_order is None else _check_order(initial_order, m)
    Ds, big = big_m_surrogate(D)
    Ds = 0.5 * (Ds + Ds.T)
    solver = params["tsp.solver"]
    method = params["tsp.polish"]
    stages: dict[str, Any] = {
        "solver": solver, "polish": method, "open": open_, "raw_length": None, "raw_valid": None,
        "raw_valid_fraction": 0.0, "repaired_length": None, "polished_length": None,
        "time_s": {}, "deadline_hit": False, "has_unreachable": big is not None,
    }
    times = stages["time_s"]

    def true_len(o: Sequence[int]) -> float:
        return open_length(D, o) if open_ else tour_length(D, o)

    def work_len(o: Sequence[int]) -> float:
        """True length of a tour over the working matrix (with the dummy when open)."""
        return true_len(_cut_open(o, m, first, Ds)) if open_ else tour_length(D, o)

    if m <= 3 and init is None:
        order, _ = held_karp_open(Ds, first) if open_ else (list(range(m)), 0.0)
        stages["solver"] = "trivial"
        stages["repaired_length"] = stages["polished_length"] = true_len(order)
    elif init is None and (solver == "held_karp" or m <= params["tsp.exact_below"]):
        t0 = time.perf_counter()
        order, _ = held_karp_open(Ds, first) if open_ else held_karp(Ds)
        times["held_karp"] = time.perf_counter() - t0
        stages["solver"] = "held_karp"
        stages["polished_length"] = true_len(order)
    else:
        W = _augment(Ds, first) if open_ else Ds
        w_first = m if open_ else first
        if init is not None:
            start = (init if first is None or init[0] == first else _rotate(init, first))
            start = start + [m] if open_ else start
            stages["solver"] = "initial_order"
        elif solver == "nearest":
            t0 = time.perf_counter()
            start = nearest_neighbour(W, w_first)
            times["nearest"] = time.perf_counter() - t0
        else:
            start = _hopfield_stage(W, Ds, big, params, deadline, stages, work_len)
        stages["repaired_length"] = work_len(start)
        t0 = time.perf_counter()
        order = polish(W, start, method, deadline, seed=params["hopfield.seed"])
        times["polish"] = time.perf_counter() - t0
        if open_:
            order = _cut_open(order, m, first, Ds)
        if deadline is not None and time.monotonic() > deadline:
            stages["deadline_hit"] = True
        if big is not None and m <= HELD_KARP_MAX and _uses_surrogate(Ds, order, big, open_):
            # an unreachable pair is still used: settle it exactly
            order = held_karp_open(Ds, first)[0] if open_ else held_karp(Ds)[0]
            stages["exact_recheck"] = True
        stages["polished_length"] = true_len(order)
    if not open_:
        order = _rotate(order, first)
    times["total"] = time.perf_counter() - t_all
    return TSPResult(order=order, length=true_len(order), stages=stages, open=open_)


def _hopfield_stage(W: np.ndarray, Ds: np.ndarray, big: float | None, params: Params,
                    deadline: float | None, stages: dict[str, Any], true_len) -> list[int]:
    """Run the network on the working matrix ``W`` scaled by the largest real pair of ``Ds``
    (surrogates and the open tour's dummy distances clipped to 2) and decode the best
    restart by assignment."""
    m = W.shape[0]
    k = Ds.shape[0]
    hp = params.group("hopfield")
    times = stages["time_s"]
    t0 = time.perf_counter()
    real = Ds[~np.eye(k, dtype=bool)]
    if big is not None:
        real = real[real < big]
    scale = float(real.max()) if real.size and real.max() > 0 else 1.0
    # unreachable pairs become 2 (longer than any real pair) instead of the big-M surrogate
    Dn = np.minimum(W / scale, 2.0)
    steps, restarts = hopfield_budget(m, hp["steps"], hp["restarts"])
    res = hopfield_run(Dn, A=hp["A"], B=hp["B"], C=hp["C"], Dw=hp["D"], u0=hp["u0"], n=hp["n"],
                       tau=hp["tau"], dt=hp["dt"], steps=steps, restarts=restarts,
                       seed=hp["seed"], deadline=deadline)
    times["hopfield"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    best_order: list[int] | None = None
    best_len = math.inf
    best_r = 0
    for r in range(res.V.shape[0]):
        o = repair_assignment(res.V[r])
        ln = tour_length(W, o)
        if ln < best_len - 1e-12 * max(1.0, abs(ln)):
            best_order, best_len, best_r = o, ln, r
    times["repair"] = time.perf_counter() - t0
    assert best_order is not None
    valid_lengths = [true_len(repair_assignment(res.V[r])) for r in np.flatnonzero(res.valid)]
    stages.update({
        "raw_valid": bool(res.valid[best_r]),
        "raw_length": true_len(best_order) if res.valid[best_r] else None,
        "raw_valid_fraction": float(res.valid.mean()),
        "raw_best_valid_length": min(valid_lengths) if valid_lengths else None,
        "hopfield_steps": res.steps, "hopfield_restarts": restarts,
        "hopfield_converged_fraction": float(res.converged.mean()),
        "hopfield_scale": scale,
    })
    if res.deadline_hit:
        stages["deadline_hit"] = True
    return best_order

"""The previous, pure-Python TSP polish of pathcoord_ros (before the compiled local search
of ``pathcoord_ros/core/localsearch.py``), kept unchanged for the side-by-side rows of
bench/tour.py ("old polish"). Not used by the product.

Full neighbour lists (m - 1 per node) as Python lists, a Python tour array; 2-opt,
Or-opt and the iterated local search with segment-local double-bridge kicks.
"""

from __future__ import annotations

import random
import time
from collections import deque
from collections.abc import Sequence

import numpy as np

from pathcoord_ros.core.base.errors import InputError
from pathcoord_ros.core.tour.tsp import _as_matrix, _check_order, big_m_surrogate, tour_length

_EPS = 1e-9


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

"""The TSP stage: Hopfield network -> repair into a permutation -> local-search polish.

The paper solves the tour over the pairwise shortest-path lengths with the Hopfield-Tank
network (``hopfield.py``). Measured, the textbook network alone is not good enough for a
robot (few valid permutations, long tours), so the default pipeline here is

1. ``hopfield_run`` on the distances scaled to max 1 (a batch of restarts, the paper's
   parameters; the work is capped for large m so that it stays bounded), up to
   ``tsp.hopfield_max_goals`` nodes (the network has m^2 neurons and m^3 work per step)
   and for at most ``tsp.hopfield_max_time``; above that size the first tour is the
   greedy-edge one (``greedy_tour``) and ``stages['hopfield']`` says it was skipped;
2. ``repair_assignment``: the best permutation under the final outputs V (a linear
   assignment), so the decoded order is always valid; whether the raw state already was
   a strict permutation is reported;
3. ``polish``: local search (2-opt, Or-opt) and, by default ('lk'), an iterated local
   search with the Lin-Kernighan move (sequential 3-opt steps evaluated before they are
   applied) and double-bridge kicks (the non-sequential 4-opt move those moves cannot
   undo; segment-local and among near nodes, alternated), compiled (``localsearch.py``)
   over k-nearest neighbour lists with don't-look bits, finishing with a sweep over all
   nodes ('or3': the same without the Lin-Kernighan move, segment-local kicks).

``solve_tsp`` reports what every stage contributed (``TSPResult.stages``). Other solvers
are options (``tsp.solver``): 'held_karp' (exact dynamic programme, m <= 13) and 'nearest'
(nearest-neighbour construction + the same polish). ``tsp.exact_below`` switches to
Held-Karp for small m. ``initial_order`` warm-starts the polish from a given tour (the
lazy-legs rounds: the previous tour on a changed matrix).

Open tours (``tour.open`` / ``open_tour``): the shortest path without the return leg,
from ``first`` or between free ends. The heuristics solve it as a closed tour with one
dummy node (at distance 0 from every node, or from ``first`` only and M from the rest):
an augmented (m+1)^2 matrix for the small Hopfield stage, an implicit node without a row
in the compiled polish; ``held_karp_open`` solves it exactly by a dynamic programme over
paths (no dummy), which is also the tests' check.

Memory: the given dense matrix is the only m x m object at size: it is used as it is when
already symmetric and finite (else one fixed copy), checked in row blocks; neighbour lists
are m x k.

Unreachable pairs (``np.inf``) are replaced by a big-M finite surrogate larger than any
finite tour, so a tour with an infinite edge is never preferred to a finite one that a
move can reach; ``solve_tsp`` re-checks small cases exactly (the caller reports any
infinite edge left: ``tour.build_tour``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..base.config import Config
from ..base.errors import InputError
from ..base.params import Params
from ..base.termination import NEVER, Termination
from .hopfield import HopfieldConfig, hopfield_run, is_permutation_matrix
from .localsearch import greedy_edges, ils_run, local_search, neighbour_lists, tour_cost

__all__ = [
    "HELD_KARP_MAX",
    "TSPResult",
    "held_karp",
    "held_karp_open",
    "greedy_tour",
    "hopfield_budget",
    "insert_cheapest",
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

_BLOCK = 256  # side of the square blocks in which the matrix is symmetrised in place


def _rows(m: int) -> int:
    """Rows per block where the whole matrix is scanned: ~64 k entries (512 kB of floats),
    so that no temporary comes near the size of the matrix."""
    return max(1, (1 << 16) // max(m, 1))


DEFAULT_NEIGHBOURS = 10
"""Neighbour-list length of the polish (the k nearest under D; ``tsp.neighbours``)."""



# ----------------------------------------------------------------------------- basics

def _as_matrix(D: np.ndarray) -> np.ndarray:
    """D as a float array (no copy when it is one), checked square, no NaN, no negative
    entry (in row blocks: no m x m temporary)."""
    D = np.asarray(D, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise InputError(f"distance matrix must be square, got shape {D.shape}")
    rb = _rows(D.shape[0])
    for r0 in range(0, D.shape[0], rb):
        blk = D[r0:r0 + rb]
        if np.isnan(blk).any():
            raise InputError("distance matrix contains NaN")
        if (blk < 0).any():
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

def _working_matrix(D: np.ndarray) -> tuple[np.ndarray, float | None]:
    """The one matrix the heuristics search: ``D`` itself when it is already symmetric,
    finite off the diagonal and zero on it (no copy), else ONE copy with inf replaced by
    the big-M surrogate of ``big_m_surrogate``, symmetrised (mean of both directions) and
    a zero diagonal. Checked and fixed in row blocks, so that no other m x m temporary is
    made. Returns (matrix, M or None when nothing was infinite)."""
    m = D.shape[0]
    clean = bool(np.all(np.diagonal(D) == 0.0))
    maxf = 0.0
    any_inf = False
    rb = _rows(m)
    for r0 in range(0, m, rb):
        r1 = min(m, r0 + rb)
        blk = D[r0:r1]
        fin = np.isfinite(blk)
        fin[np.arange(r1 - r0), np.arange(r0, r1)] = True
        if not fin.all():
            any_inf = True
        vals = blk[fin]
        if vals.size:
            maxf = max(maxf, float(vals.max()))
        if clean and not np.array_equal(blk, D[:, r0:r1].T):
            clean = False
    if clean and not any_inf and D.flags.c_contiguous:
        return D, None
    big = 2.0 * (m * maxf + 1.0) if any_inf else None
    W = np.array(D, dtype=float)
    np.fill_diagonal(W, 0.0)
    for r0 in range(0, m, rb):
        r1 = min(m, r0 + rb)
        blk = W[r0:r1]
        blk[~np.isfinite(blk)] = big
    for r0 in range(0, m, _BLOCK):  # symmetrise block pairs in place
        r1 = min(m, r0 + _BLOCK)
        for c0 in range(r0, m, _BLOCK):
            c1 = min(m, c0 + _BLOCK)
            avg = 0.5 * (W[r0:r1, c0:c1] + W[c0:c1, r0:r1].T)
            W[r0:r1, c0:c1] = avg
            W[c0:c1, r0:r1] = avg.T
    return W, big


def _mean_edge(W: np.ndarray) -> float:
    m = W.shape[0]
    return float(W.sum()) / (m * (m - 1)) if m > 1 else 1.0


@dataclass
class _Search:
    """The state of one polish: working matrix W (m x m), the cycle t over N nodes (N = m + 1
    with the open tour's dummy m), pos, neighbour lists and the queue buffers."""

    W: np.ndarray
    m: int
    s: int  # the open tour's fixed first node, -1 for free ends or a closed tour
    big: float  # dummy's distance to the nodes other than s
    t: np.ndarray
    pos: np.ndarray
    nb: np.ndarray
    eps: float
    queue: np.ndarray = field(init=False)
    inq: np.ndarray = field(init=False)
    qstate: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        N = len(self.t)
        self.queue = np.empty(N, dtype=np.int64)
        self.inq = np.zeros(N, dtype=np.bool_)
        self.qstate = np.zeros(3, dtype=np.int64)

    @property
    def N(self) -> int:
        return len(self.t)

    def set(self, cycle: np.ndarray) -> None:
        self.t[:] = cycle
        self.pos[self.t] = np.arange(self.N)

    def cost(self) -> float:
        return float(tour_cost(self.W, self.m, self.s, self.big, self.t))

    def run(self, use2: bool, useor: bool, stop: Termination, *, scan_all: bool = False,
            prune: bool = True, max_seg: int = 3, sweep: bool = False) -> bool:
        """Local search from every node (don't-look bits) until no move of the kinds asked
        improves; in pieces, checking the deadline between them. False if it stopped."""
        N = self.N
        self.queue[:] = np.arange(N)
        self.inq[:] = True
        self.qstate[:] = (0, N, 0)
        per_pop = (N if scan_all else self.nb.shape[1] + 1) * (2 * use2 + 4 * max_seg * useor)
        chunk = max(64, int(4e6 // max(per_pop, 1)))
        while True:
            finished, _ = local_search(self.W, self.m, self.s, self.big, self.t, self.pos, self.nb,
                                       self.queue, self.qstate, self.inq, use2, useor, scan_all,
                                       prune, self.eps, max_seg, sweep, chunk)
            if finished:
                return True
            if stop.should_stop():
                self.inq[:] = False
                return False


def _search(D: np.ndarray, order: Sequence[int], open_tour: bool, first: int | None,
            neighbours: int) -> tuple[_Search, float | None]:
    """Validate, build the working matrix and the search state for ``order`` (a cycle, or
    for an open tour the path, put in front of the dummy)."""
    D = _as_matrix(D)
    m = D.shape[0]
    o = _check_order(order, m)
    W, big_inf = _working_matrix(D)
    eps = _EPS * max(_mean_edge(W), 1e-300)
    if open_tour:
        if first is not None and not 0 <= first < m:
            raise InputError(f"first node {first} is outside 0..{m - 1}")
        s = -1 if first is None else int(first)
        big = 2.0 * (m * (float(W.max()) if m else 1.0) + 1.0)
        cyc = np.array(o + [m], dtype=np.int64)
    else:
        s, big = -1, 0.0
        cyc = np.array(o, dtype=np.int64)
    N = len(cyc)
    k = max(0, min(int(neighbours), m - 1))
    nb_real = neighbour_lists(W, k)
    if k == 0:  # a single node: no neighbours (the kernels stop at -1)
        nb_real = np.full((m, 1), -1, dtype=np.int64)
        k = 1
    if open_tour:  # the dummy is every node's nearest (free ends) or only the start's
        nb = np.full((N, k + 1), -1, dtype=np.int64)
        if s < 0:
            nb[:m, 0] = m
            nb[:m, 1:] = nb_real
            nb[m, :] = np.arange(k + 1)  # all at distance 0: any k + 1 nodes (k < m)
        else:
            nb[:m, :k] = nb_real
            nb[s, 1:] = nb_real[s]
            nb[s, 0] = m
            nb[m, 0] = s
    else:
        nb = nb_real
    pos = np.empty(N, dtype=np.int64)
    pos[cyc] = np.arange(N)
    return _Search(W, m, s, big, cyc, pos, nb, eps), big_inf


def _result(st: _Search, open_tour: bool, first: int | None) -> list[int]:
    cyc = [int(x) for x in st.t]
    return _cut_open(cyc, st.m, first, st.W) if open_tour else cyc


def _length_of(W: np.ndarray, order: Sequence[int], open_tour: bool) -> float:
    return open_length(W, order) if open_tour else tour_length(W, order)


def two_opt(D: np.ndarray, order: Sequence[int], stop: Termination = NEVER, *,
            neighbours: int | None = None, open_tour: bool = False,
            first: int | None = None) -> list[int]:
    """2-opt local optimum from ``order`` (first improvement over neighbour lists with the
    gain criterion, don't-look bits). With ``neighbours=None`` (default) it finishes with
    sweeps over every node, so that no improving 2-opt move remains; with a number, only
    over that many nearest neighbours (faster, not exact). ``open_tour``: ``order`` is an
    open path (from ``first`` when given) and so is the result."""
    st, _ = _search(D, order, open_tour, first, DEFAULT_NEIGHBOURS if neighbours is None
                    else neighbours)
    if st.m < 4 and not open_tour:
        return list(order)
    if st.run(True, False, stop) and neighbours is None:
        st.run(True, False, stop, scan_all=True, sweep=True)
    return _result(st, open_tour, first)


def or_opt(D: np.ndarray, order: Sequence[int], stop: Termination = NEVER, *,
           max_segment: int = 3, exact: bool = False, neighbours: int | None = None,
           open_tour: bool = False, first: int | None = None) -> list[int]:
    """Or-opt local optimum from ``order``: move segments of 1..``max_segment`` consecutive
    nodes elsewhere (either orientation). ``exact`` tries every insertion point (no
    improving Or-opt move remains; O(m^2) per sweep); otherwise neighbour lists with the
    gain criterion d(end, c) < removal gain (all nodes when ``neighbours`` is None)."""
    st, _ = _search(D, order, open_tour, first, DEFAULT_NEIGHBOURS if neighbours is None
                    else neighbours)
    if st.m < 4 and not open_tour:
        return list(order)
    ok = st.run(False, True, stop, max_seg=max_segment)
    if ok and (exact or neighbours is None):
        st.run(False, True, stop, scan_all=True, prune=not exact, max_seg=max_segment,
               sweep=True)
    return _result(st, open_tour, first)


def default_kicks(m: int) -> tuple[int, int]:
    """ILS budget (kicks, stall) for m nodes, measured (bench/tour.py): about 1 % over the
    optimum on TSPLIB at m <= 100 and a few % at 1000 within a few seconds, compiled."""
    kicks = int(min(100000, max(1000, 100 * m)))
    stall = int(min(30000, max(300, 30 * m)))
    return kicks, stall


def _ils(st: _Search, stop: Termination, seed: int, kicks: int, stall: int,
         seg: int = 30, info: dict[str, Any] | None = None, lk: bool = False) -> None:
    """Iterated local search on ``st``: 2-opt + Or-opt to a local optimum, then kicks
    (segment-local double bridge + local search on the touched nodes; a kicked tour is kept
    when it is no longer than the best, else undone) in batches between deadline checks;
    stops after ``kicks`` kicks, ``stall`` kicks without improvement or at the deadline.
    Ends with a sweep over every node (2-opt exact, Or-opt by the gain criterion), so the
    result is a true local optimum. ``info`` receives kicks done and whether it finished.
    ``lk``: the Lin-Kernighan move too, from every node first and after every kick."""
    done = 0
    finished = st.run(True, True, stop)
    if finished and st.N >= 8:
        best_t = st.t.copy()
        c = st.cost()
        fstate = np.array([c, c])
        istate = np.zeros(3, dtype=np.int64)
        rng = np.random.default_rng(int(seed))
        st.inq[:] = False
        batch = 64
        max_pops = 50 * st.N + 1000
        while istate[1] < kicks and not istate[2]:
            if stop.should_stop():
                finished = False
                break
            n = int(min(batch, kicks - istate[1]))
            t0 = time.perf_counter()
            ils_run(st.W, st.m, st.s, st.big, st.t, st.pos, st.nb, st.queue, st.qstate, st.inq,
                    best_t, fstate, istate, st.eps, 3, seg, n, stall, max_pops, lk, rng)
            dt = time.perf_counter() - t0
            if dt < 0.02:  # aim at ~50 ms between deadline checks
                batch = min(batch * 2, 1 << 16)
            elif dt > 0.1 and batch > 1:
                batch //= 2
        st.set(best_t)
        done = int(istate[1])
    if finished:
        finished = st.run(True, True, stop, scan_all=True, sweep=True)
    if info is not None:
        info["kicks"] = done
        info["finished"] = finished


def polish(D: np.ndarray, order: Sequence[int], method: str = "lk",
           stop: Termination = NEVER, seed: int = 0, *, kicks: int | None = None,
           stall: int | None = None, open_tour: bool = False, first: int | None = None,
           neighbours: int | None = None, info: dict[str, Any] | None = None) -> list[int]:
    """Improve a tour by local search: 'none', '2opt', 'oropt' (2-opt + Or-opt to a joint
    local optimum), 'or3' (2-opt + Or-opt + double-bridge kicks, iterated local search) or
    'lk' (the same with the Lin-Kernighan move; the default).

    Compiled (``localsearch.py``), over ``neighbours`` nearest neighbours per node
    (default ``DEFAULT_NEIGHBOURS``) with a final sweep over all nodes. ``open_tour``:
    ``order`` is an open path (from ``first`` when given, else free ends) and so is the
    result. Never returns a longer tour than it was given; deterministic for a seed
    (unless the deadline cuts it short). ``info`` receives what ran (kicks, finished).
    """
    polisher = POLISHERS.get(method)
    if polisher is None:
        raise InputError(f"unknown polish method {method!r} ({', '.join(POLISHERS)})")
    st, _ = _search(D, order, open_tour, first, DEFAULT_NEIGHBOURS if neighbours is None
                    else neighbours)
    o = _check_order(order, st.m)
    if open_tour and first is not None and o and o[0] != first:
        o = _cut_open(o + [st.m], st.m, first, st.W)  # begin at first (an open path)
        st.set(np.array(o + [st.m], dtype=np.int64))
    if method == "none" or (st.m < 4 and not open_tour) or st.m < 2:
        return o
    polisher(st, stop, seed, kicks, stall, info)
    res = _result(st, open_tour, first)
    return res if _length_of(st.W, res, open_tour) <= _length_of(st.W, o, open_tour) else o


def _polish_none(st: _Search, stop: Termination, seed: int, kicks: int | None, stall: int | None,
                 info: dict[str, Any] | None) -> None:
    """No local search."""


def _polish_2opt(st: _Search, stop: Termination, seed: int, kicks: int | None, stall: int | None,
                 info: dict[str, Any] | None) -> None:
    """2-opt to a local optimum (neighbour lists, then a sweep over all nodes)."""
    if st.run(True, False, stop):
        st.run(True, False, stop, scan_all=True, sweep=True)


def _polish_oropt(st: _Search, stop: Termination, seed: int, kicks: int | None, stall: int | None,
                  info: dict[str, Any] | None) -> None:
    """2-opt + Or-opt to a joint local optimum."""
    if st.run(True, True, stop):
        st.run(True, True, stop, scan_all=True, sweep=True)


def _polish_or3(st: _Search, stop: Termination, seed: int, kicks: int | None, stall: int | None,
                info: dict[str, Any] | None) -> None:
    """2-opt + Or-opt + double-bridge kicks: the iterated local search."""
    k0, s0 = default_kicks(st.m)
    _ils(st, stop, seed, k0 if kicks is None else kicks, s0 if stall is None else stall, info=info)


def lk_kicks(m: int) -> tuple[int, int]:
    """ILS budget (kicks, stall) of 'lk' for m nodes: a kick and its Lin-Kernighan search
    cost about 0.1 ms at the sizes measured, so the budget grows slowly with m up to 1000
    nodes: 6 m + 6000 kicks (7680 at a280, 12000 at 1000), and 'or3''s stall (30 m kicks
    without improvement) ends small instances early. Measured (bench/lk_side.py, from the
    greedy tour): TSPLIB ch130-a280 optimal for seeds 0-4; 1000 uniform points x1.0003-
    1.0006 of LKH-3 for seeds 0-2, as with 16000 kicks. Above 1000 nodes each kick finds
    less and 40 more per node are worth their time, up to 100000 at 3000 nodes (3000
    uniform points, seeds 0-2, on an AMD EPYC: 52000 kicks x1.0023-1.0032 of LKH-3 in
    2.8-2.9 s of CPU, 80000 x1.0023-1.0030, 100000 x1.0023-1.0027 in 4.0-4.4 s; on the
    earlier Xeon 24000 kicks gave x1.0032-1.0045 in 3.0-4.2 s)."""
    kicks = int(min(100000, 6 * m + 6000 + 40 * max(0, m - 1000)))
    stall = int(min(30000, max(300, 30 * m)))
    return kicks, stall


def _polish_lk(st: _Search, stop: Termination, seed: int, kicks: int | None, stall: int | None,
               info: dict[str, Any] | None) -> None:
    """The iterated local search with the Lin-Kernighan move (``lk_search``: sequential
    3-opt steps evaluated before they are applied) and double bridges among near nodes."""
    k0, s0 = lk_kicks(st.m)
    _ils(st, stop, seed, k0 if kicks is None else kicks, s0 if stall is None else stall, info=info,
         lk=True)


#: The polish methods (``tsp.polish``) by name.
POLISHERS: dict[str, Callable[..., None]] = {
    "none": _polish_none, "2opt": _polish_2opt, "oropt": _polish_oropt, "or3": _polish_or3,
    "lk": _polish_lk,
}
POLISH_METHODS = tuple(POLISHERS)


def greedy_tour(D: np.ndarray, neighbours: int | None = None) -> list[int]:
    """Greedy-edge construction (the shortest candidate edges first, each taken when it
    keeps degrees <= 2 and closes no cycle; fragments joined end to nearest end): a closed
    tour, typically 15-20 % over the optimum, in O(m k log(m k) + f^2) for f fragments."""
    D = _as_matrix(D)
    m = D.shape[0]
    if m <= 3:
        return list(range(m))
    W, _ = _working_matrix(D)
    k = DEFAULT_NEIGHBOURS if neighbours is None else neighbours
    nb = neighbour_lists(W, max(1, min(k, m - 1)))
    return [int(x) for x in greedy_edges(W, nb)]


def insert_cheapest(D: np.ndarray, order: Sequence[int], open_tour: bool = False,
                    first: int | None = None) -> list[int]:
    """Complete a partial tour: ``order`` (distinct nodes of 0..m-1, e.g. the previous
    plan's tour over the goals still there) keeps its sequence, and every node it misses
    is inserted, in index order, where it lengthens the tour least (between two
    neighbours, or for an open tour also at an end; never before ``first``). Unreachable
    pairs count as longer than any real one. The warm start of a replan."""
    D = _as_matrix(D)
    m = D.shape[0]
    o = [int(x) for x in order]
    if len(set(o)) != len(o) or any(not 0 <= x < m for x in o):
        raise InputError(f"insert_cheapest: the partial tour must hold distinct nodes of 0..{m - 1}")
    finite = D[np.isfinite(D)]
    big = 2.0 * float(finite.max() if finite.size else 1.0) * max(m, 1) + 1.0
    W = np.where(np.isfinite(D), D, big)
    if first is not None and first in o and o[0] != first:
        k = o.index(first)
        o = o[k:] + o[:k] if not open_tour else [first] + [x for x in o if x != first]
    have = set(o)
    for x in range(m):
        if x in have:
            continue
        if not o:
            o = [x]
        else:
            a = np.asarray(o, dtype=np.intp)
            b = np.roll(a, -1)
            cost = W[a, x] + W[x, b] - W[a, b]
            if open_tour:
                cost[-1] = W[a[-1], x]                  # after the last node
            k = int(np.argmin(cost))
            best = float(cost[k])
            if open_tour and (first is None or o[0] != first) and W[x, a[0]] < best:
                o.insert(0, x)                          # before the first node
            else:
                o.insert(k + 1, x)
        have.add(x)
    return o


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


@dataclass(frozen=True)
class TourConfig(Config):
    """The tour's shape: ``open`` (no return leg)."""

    SECTION = "tour"
    open: bool = False


@dataclass(frozen=True)
class TSPConfig(Config):
    """The TSP strategy: the ``solver`` (:data:`SOLVERS`), the ``polish``
    (:data:`POLISHERS`), when to solve exactly, how long the Hopfield network may run and
    over how many nodes, the local search's neighbour lists and kicks, the warm start."""

    SECTION = "tsp"
    solver: str = "hopfield"
    polish: str = "lk"
    exact_below: int = 0
    hopfield_max_goals: int = 400
    hopfield_max_time: float = 1.0
    neighbours: int = 10
    kicks: int = 0
    warm_start: bool = True


def solve_tsp(D: np.ndarray, params: Params, first: int | None = 0,
              stop: Termination = NEVER, *, open_tour: bool | None = None,
              initial_order: Sequence[int] | None = None) -> TSPResult:
    """Shortest tour over the symmetric length matrix ``D`` (np.inf: unreachable).

    Closed by default; open (no return leg) with ``open_tour`` (default: the parameter
    ``tour.open``): the path from ``first``, or with ``first=None`` between two free ends.
    Strategy from ``params`` (:class:`TSPConfig`): the solver of :data:`SOLVERS` ('hopfield'
    = network + repair + polish, 'held_karp' exact, 'nearest' = nearest neighbour +
    polish), the polish of :data:`POLISHERS`, ``tsp.exact_below``, ``tsp.neighbours``,
    ``hopfield.*``. The network (m^2 neurons) runs only up to ``tsp.hopfield_max_goals``
    nodes and for at most ``tsp.hopfield_max_time``; above, the first tour is the
    greedy-edge one and ``stages['hopfield']`` says it was skipped. ``initial_order`` (a
    permutation of 0..m-1; for an open tour, the path) warm-starts the polish instead of
    the first stage, e.g. the previous round's tour when the matrix changed. The network
    sees D scaled to max 1 (inf pairs as 2); the rest work on D with inf replaced by a
    big-M surrogate (D itself when it is already symmetric and finite: no copy). ``stop``
    cuts the network and the polish short; the result is still a valid tour.
    """
    t_all = time.perf_counter()
    pb = _problem(D, params, first, stop, open_tour)
    init = None if initial_order is None else _check_order(initial_order, pb.m)
    cfg, stages = pb.cfg, pb.stages
    if pb.m <= 3 and init is None:
        order, _ = held_karp_open(pb.Ds, pb.first) if pb.open_ else (list(range(pb.m)), 0.0)
        stages["solver"] = "trivial"
        stages["repaired_length"] = stages["polished_length"] = pb.true_len(order)
    elif init is None and (SOLVERS[cfg.solver].exact or pb.m <= cfg.exact_below):
        t0 = time.perf_counter()
        order = _exact(pb)
        stages["time_s"]["held_karp"] = time.perf_counter() - t0
        stages["solver"] = "held_karp"
        stages["polished_length"] = pb.true_len(order)
    else:
        order = _polished(pb, _first_tour(pb, init))
    if not pb.open_:
        order = _rotate(order, pb.first)
    stages["time_s"]["total"] = time.perf_counter() - t_all
    return TSPResult(order=order, length=pb.true_len(order), stages=stages, open=pb.open_)


@dataclass
class _Problem:
    """One TSP instance as the stages see it: the true matrix ``D``, the working matrix
    ``Ds`` (unreachable pairs as the big-M surrogate ``big``), the tour's shape, the
    configuration and the stages' record (the result's ``stages``)."""

    D: np.ndarray
    Ds: np.ndarray
    big: float | None
    first: int | None
    open_: bool
    params: Params
    cfg: TSPConfig
    stop: Termination
    stages: dict[str, Any]

    @property
    def m(self) -> int:
        return int(self.D.shape[0])

    def true_len(self, o: Sequence[int]) -> float:
        """The length of a tour (an open path when open) over the true matrix."""
        return open_length(self.D, o) if self.open_ else tour_length(self.D, o)

    def work_len(self, o: Sequence[int]) -> float:
        """True length of a tour over the augmented matrix (with the dummy when open)."""
        return self.true_len(_cut_open(o, self.m, self.first, self.Ds)) if self.open_ else tour_length(self.D, o)


def _problem(D: np.ndarray, params: Params, first: int | None, stop: Termination,
             open_tour: bool | None) -> _Problem:
    """The validated instance of :func:`solve_tsp`'s arguments."""
    D = _as_matrix(D)
    m = D.shape[0]
    open_ = params.config(TourConfig).open if open_tour is None else bool(open_tour)
    if m == 0:
        raise InputError("solve_tsp needs at least one node")
    if first is None and not open_:
        first = 0
    if first is not None and not 0 <= first < m:
        raise InputError(f"first node {first} is outside 0..{m - 1}")
    Ds, big = _working_matrix(D)
    cfg = params.config(TSPConfig)
    stages: dict[str, Any] = {
        "solver": cfg.solver, "polish": cfg.polish, "open": open_, "raw_length": None, "raw_valid": None,
        "raw_valid_fraction": 0.0, "repaired_length": None, "polished_length": None,
        "time_s": {}, "deadline_hit": False, "has_unreachable": big is not None,
    }
    return _Problem(D, Ds, big, first, open_, params, cfg, stop, stages)


def solved_exactly(params: Params, m: int) -> bool:
    """Whether :func:`solve_tsp` solves a tour of ``m`` nodes exactly (Held-Karp, or a
    tour of 3 nodes or fewer) under ``params``: no warm start or polish applies then."""
    cfg = params.config(TSPConfig)
    return SOLVERS[cfg.solver].exact or m <= max(cfg.exact_below, 3)


def _exact(pb: _Problem) -> list[int]:
    """Held-Karp's optimal tour (or open path)."""
    return held_karp_open(pb.Ds, pb.first)[0] if pb.open_ else held_karp(pb.Ds)[0]


def _first_hopfield(pb: _Problem) -> list[int] | None:
    """The paper's first tour: the Hopfield-Tank network, repaired (None above
    ``tsp.hopfield_max_goals``: the greedy tour then)."""
    if pb.m > pb.cfg.hopfield_max_goals:
        pb.stages["hopfield"] = f"skipped (n={pb.m} > tsp.hopfield_max_goals={pb.cfg.hopfield_max_goals})"
        return None
    W = _augment(pb.Ds, pb.first) if pb.open_ else pb.Ds  # small: m <= tsp.hopfield_max_goals
    cyc = _hopfield_stage(W, pb.Ds, pb.big, pb.params, pb.stop, pb.stages, pb.work_len)
    pb.stages["hopfield"] = "ran"
    return _cut_open(cyc, pb.m, pb.first, pb.Ds) if pb.open_ else cyc


def _first_nearest(pb: _Problem) -> list[int]:
    """Nearest neighbour from ``first`` (or 0)."""
    return nearest_neighbour(pb.Ds, 0 if pb.first is None else pb.first)


def _first_greedy(pb: _Problem) -> list[int]:
    """Greedy edges; an open tour is the greedy cycle cut at its longest leg (next to
    ``first``, if given)."""
    start = greedy_tour(pb.Ds, pb.cfg.neighbours)
    return _open_from_cycle(pb.Ds, start, pb.first) if pb.open_ else start


@dataclass(frozen=True)
class Solver:
    """A ``tsp.solver``: ``first_tour`` builds the tour the polish starts from (None from
    it: fall back to the greedy tour); an ``exact`` solver's answer is final."""

    first_tour: Callable[[_Problem], list[int] | None] | None
    exact: bool = False


#: The TSP solvers (``tsp.solver``) by name.
SOLVERS: dict[str, Solver] = {
    "hopfield": Solver(_first_hopfield),
    "held_karp": Solver(None, exact=True),
    "nearest": Solver(_first_nearest),
}


def _first_tour(pb: _Problem, init: list[int] | None) -> list[int]:
    """The tour the polish starts from: the given one (a warm start), or the solver's
    construction, or the greedy tour where the solver gives none; recorded in stages."""
    t0 = time.perf_counter()
    if init is not None:
        start, how = (init if pb.first is None or init[0] == pb.first else _rotate(init, pb.first)), "given"
    else:
        make = SOLVERS[pb.cfg.solver].first_tour
        start, how = (make(pb) if make is not None else None), pb.cfg.solver
        if start is None:
            start, how = _first_greedy(pb), "greedy"
        if how != "hopfield":
            pb.stages["time_s"][how] = time.perf_counter() - t0
    pb.stages["initial"] = how
    pb.stages["repaired_length"] = pb.stages["initial_length"] = pb.true_len(start)
    return start


def _polished(pb: _Problem, start: list[int]) -> list[int]:
    """The polish from ``start`` (anytime under ``stop``), then an exact recheck when a
    small tour still uses an unreachable pair."""
    stages = pb.stages
    t0 = time.perf_counter()
    info: dict[str, Any] = {}
    order = polish(pb.Ds, start, pb.cfg.polish, pb.stop, seed=pb.params.config(HopfieldConfig).seed,
                   kicks=pb.cfg.kicks or None, open_tour=pb.open_, first=pb.first, neighbours=pb.cfg.neighbours,
                   info=info)
    stages["time_s"]["polish"] = time.perf_counter() - t0
    stages["neighbours"] = int(min(pb.cfg.neighbours, pb.m - 1))
    if "kicks" in info:
        stages["polish_kicks"] = info["kicks"]
    if pb.stop.should_stop():
        stages["deadline_hit"] = True
    if pb.big is not None and pb.m <= HELD_KARP_MAX and _uses_surrogate(pb.Ds, order, pb.big, pb.open_):
        order = _exact(pb)   # an unreachable pair is still used: settle it exactly
        stages["exact_recheck"] = True
    stages["polished_length"] = pb.true_len(order)
    return order


def _open_from_cycle(Ds: np.ndarray, cycle: list[int], first: int | None) -> list[int]:
    """An open path from a closed tour: without the longest leg (free ends), or without
    the longer of the two legs at ``first``."""
    m = len(cycle)
    if first is not None:
        return _cut_open(cycle + [m], m, first, Ds)
    o = np.asarray(cycle, dtype=np.intp)
    legs = Ds[o, np.roll(o, -1)]
    k = int(np.argmax(legs))  # drop the leg cycle[k] -> cycle[k + 1]
    path = cycle[k + 1:] + cycle[:k + 1]
    return path if path[0] < path[-1] else path[::-1]


def _hopfield_stage(W: np.ndarray, Ds: np.ndarray, big: float | None, params: Params,
                    stop: Termination, stages: dict[str, Any], true_len) -> list[int]:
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
    cap = Termination.at(time.monotonic() + params.config(TSPConfig).hopfield_max_time)
    res = hopfield_run(Dn, A=hp["A"], B=hp["B"], C=hp["C"], Dw=hp["D"], u0=hp["u0"], n=hp["n"],
                       tau=hp["tau"], dt=hp["dt"], steps=steps, restarts=restarts,
                       seed=hp["seed"], stop=stop | cap)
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
        if stop.should_stop():
            stages["deadline_hit"] = True
        else:
            stages["hopfield_time_capped"] = True  # stopped by tsp.hopfield_max_time
    return best_order

"""The lazy tour search: plan exactly only the legs a tour can use.

The number of pairs grows with the square of the goals, but a tour uses only m of them.
Every pair gets a cheap **lower bound** of its leg's length; exact legs are planned only
where the tour search needs them:

1. visibility of every pair (one batched segment test): a visible pair's leg is the
   straight segment, exact at once;
2. for a blocked pair the bound is, over every obstacle the segment crosses, the
   shortest path with one bend on that obstacle's edges (:func:`one_bend_bounds`, closed
   form per edge): any path around all obstacles is no shorter than the shortest path
   around that one obstacle alone, which bends on its edges at least once;
3. first round: the blocked pairs among every goal's ``planning.lazy_candidates``
   nearest goals under the bound (candidate sets, as LKH keeps them) are planned;
4. the TSP runs on the mixed matrix (exact where planned, bound elsewhere); every leg of
   the resulting tour that is still a bound is planned; the tour is improved again on the
   new matrix, warm-started from the last one; repeat until every leg of the tour is
   exact. Then final polishes (the full iterated local search, other seeds) run on the
   all-exact tour, and any bound they bring in is planned the same way.

Since bounds never exceed true lengths, a tour whose legs are all exact and that is
optimal on the mixed matrix is optimal on the true one; with the heuristic TSP the
result is a local optimum of the true matrix for the same moves (any improving move on
the true matrix would improve on the mixed one too).

Memory: one dense m x m float matrix of lengths and one of booleans; legs are kept in a
dict of the pairs actually planned, never an m x m array of paths.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from ..base.config import Config
from ..base.params import Params
from ..base.progress import Reporter
from ..base.termination import NEVER, Termination
from ..legs.avoidance import PairPath
from ..tour.hopfield import HopfieldConfig
from ..tour.tsp import (
    TourConfig,
    TSPConfig,
    TSPResult,
    insert_cheapest,
    open_length,
    solve_tsp,
    solved_exactly,
    tour_length,
)
from ..world.clearance import growth_overshoot
from ..world.world import World

__all__ = ["LazyResult", "candidate_pairs", "close_blocked_legs", "count_pairs", "distance_matrix", "lazy_tour_search",
           "lower_bounds", "nearest", "one_bend_bounds", "upper_pairs", "visibility"]

Pair = tuple[int, int]

_VIS_CHUNK = 100_000  # pairs per chunk of the visibility test
BOUND_PAIRS = 50_000  # most blocked pairs that get the one-bend bound (the nearest ones first)


def upper_pairs(m: int, chunk: int = _VIS_CHUNK) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The pairs ``(i, j)``, ``i < j < m``, in chunks of whole rows of about ``chunk`` pairs
    (int32 index arrays), so that no all-pairs index array is ever held: 3000 points have
    4.5 M pairs, 72 MB as two int64 arrays."""
    i0 = 0
    while i0 < m - 1:
        lens = m - 1 - np.arange(i0, m - 1)
        i1 = i0 + max(1, int(np.searchsorted(np.cumsum(lens), chunk, side="right")))
        rows = np.arange(i0, min(i1, m - 1), dtype=np.int32)
        cnt = m - 1 - rows
        first = np.cumsum(cnt) - cnt
        a = np.repeat(rows, cnt)
        b = (np.arange(int(cnt.sum()), dtype=np.int32) - np.repeat(first, cnt).astype(np.int32)
             + np.repeat(rows + 1, cnt))
        yield a, b
        i0 = int(rows[-1]) + 1


def visibility(world: World, points: np.ndarray) -> np.ndarray:
    """(m, m) bool: True where the segment between two points is free (diagonal True)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    m = len(P)
    vis = np.ones((m, m), dtype=bool)
    for a, b in upper_pairs(m):
        blk = world.segments_blocked(P[a], P[b])
        vis[a[blk], b[blk]] = False
        vis[b[blk], a[blk]] = False
    return vis


def distance_matrix(points: np.ndarray, rows: int = 256) -> np.ndarray:
    """(m, m) Euclidean distances between the points, a block of rows at a time (the same
    floating-point operations as one broadcast, without its (m, m, 3) temporary)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    m = len(P)
    D = np.empty((m, m))
    for r0 in range(0, m, rows):
        D[r0:r0 + rows] = np.linalg.norm(P[r0:r0 + rows, None, :] - P[None, :, :], axis=2)
    return D


def count_pairs(mask: np.ndarray) -> int:
    """Pairs i < j where the symmetric (m, m) bool ``mask`` holds (its diagonal True)."""
    return (int(np.count_nonzero(mask)) - mask.shape[0]) // 2


def nearest(D: np.ndarray, k: int, rows: int = 256) -> np.ndarray:
    """(m, k) int32: every point's ``k`` nearest other points under ``D`` (any order within
    a row), a block of rows at a time."""
    m = D.shape[0]
    out = np.empty((m, k), dtype=np.int32)
    for r0 in range(0, m, rows):
        blk = np.array(D[r0:r0 + rows], dtype=float)
        r = np.arange(len(blk))
        blk[r, r0 + r] = np.inf
        if k < m - 1:
            out[r0:r0 + rows] = np.argpartition(blk, k - 1, axis=1)[:, :k]
        else:
            out[r0:r0 + rows] = np.argsort(blk, axis=1)[:, :k]
    return out


@njit(cache=True, inline="always")
def _bend_min(P: np.ndarray, Q: np.ndarray, i: int, ea: np.ndarray, eb: np.ndarray, e0: int, e1: int) -> float:
    """min over the edges e0..e1-1 of min over x on the edge of |P[i] - x| + |x - Q[i]|."""
    best = np.inf
    for e in range(e0, e1):
        d0, d1, d2 = eb[e, 0] - ea[e, 0], eb[e, 1] - ea[e, 1], eb[e, 2] - ea[e, 2]
        ln = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        inv = 1.0 / max(ln, 1e-300)
        u0, u1, u2 = d0 * inv, d1 * inv, d2 * inv
        p0, p1, p2 = P[i, 0] - ea[e, 0], P[i, 1] - ea[e, 1], P[i, 2] - ea[e, 2]
        q0, q1, q2 = Q[i, 0] - ea[e, 0], Q[i, 1] - ea[e, 1], Q[i, 2] - ea[e, 2]
        sp = p0 * u0 + p1 * u1 + p2 * u2
        sq = q0 * u0 + q1 * u1 + q2 * u2
        rp = np.sqrt(max(p0 * p0 + p1 * p1 + p2 * p2 - sp * sp, 0.0))
        rq = np.sqrt(max(q0 * q0 + q1 * q1 + q2 * q2 - sq * sq, 0.0))
        den = rp + rq
        gamma = rp / den if den > 0 else 0.5
        s = min(max((1 - gamma) * sp + gamma * sq, 0.0), ln)
        v = np.sqrt(rp * rp + (sp - s) ** 2) + np.sqrt(rq * rq + (sq - s) ** 2)
        if v < best:
            best = v
    return best


@njit(cache=True, nogil=True)
def _one_bend_kernel(P: np.ndarray, Q: np.ndarray, ea: np.ndarray, eb: np.ndarray,
                     out: np.ndarray) -> None:
    """out[i] = min over all the edges of the one-bend length of P[i] -> Q[i]."""
    for i in range(P.shape[0]):
        out[i] = _bend_min(P, Q, i, ea, eb, 0, ea.shape[0])


@njit(cache=True, nogil=True)
def _crossing_bounds_kernel(P: np.ndarray, Q: np.ndarray, by: np.ndarray, edge_start: np.ndarray,
                            ea: np.ndarray, eb: np.ndarray, out: np.ndarray) -> None:
    """out[i] = max(out[i], max over the obstacles j with by[i, j] of the one-bend length
    over j's edges edge_start[j]..edge_start[j+1]-1)."""
    for i in range(P.shape[0]):
        for j in range(by.shape[1]):
            if by[i, j]:
                v = _bend_min(P, Q, i, ea, eb, edge_start[j], edge_start[j + 1])
                if v > out[i]:
                    out[i] = v


def one_bend_lengths(P: np.ndarray, Q: np.ndarray, ea: np.ndarray, eb: np.ndarray) -> np.ndarray:
    """(k,) min over the edges (ea[e], eb[e]) of the shortest P[i] -> x -> Q[i] with x on
    the edge: the one-node RCA in closed form (as :func:`.pairwise.ellipse_sums`: along
    the edge the two distances unfold into a plane), compiled; inf without edges."""
    P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
    Q = np.ascontiguousarray(Q, dtype=np.float64).reshape(-1, 3)
    out = np.full(len(P), np.inf)
    if len(ea) == 0 or len(P) == 0:
        return out
    _one_bend_kernel(P, Q, np.ascontiguousarray(ea, dtype=np.float64).reshape(-1, 3),
                     np.ascontiguousarray(eb, dtype=np.float64).reshape(-1, 3), out)
    return out


def _own_edges(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every obstacle's own edges, whole (the world's edge arrays are clipped where
    obstacles overlap): CSR starts (n + 1,) and end points (E, 3) x 2, kept by the world."""

    def make(w: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b, k = [], [], [0]
        for o in w.obstacles:
            V = np.asarray(o.vertices, dtype=np.float64)
            Ei = np.asarray(o.edges, dtype=np.int64).reshape(-1, 2)
            a.append(V[Ei[:, 0]])
            b.append(V[Ei[:, 1]])
            k.append(k[-1] + len(Ei))
        return (np.asarray(k, dtype=np.int64), np.ascontiguousarray(np.vstack(a) if a else np.zeros((0, 3))),
                np.ascontiguousarray(np.vstack(b) if b else np.zeros((0, 3))))

    return world.derive("lazy_own_edges", make)


def one_bend_bounds(world: World, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(k,) lower bounds of the legs P[i] -> Q[i] whose straight segment is blocked.

    For every obstacle O whose interior the segment crosses: a path avoiding all
    obstacles avoids O, so it is no shorter than the shortest path around O alone, which
    bends on O's edges at least once, so no shorter than min over O's edges of the
    one-bend path p -> x -> q (x on the edge). The bound is the largest of these over
    the crossing obstacles. With ``World.block_seams`` (a segment in a seam is blocked
    although it crosses no single obstacle) the weaker, always valid form is used:
    one bend on any edge of the world."""
    P = np.asarray(P, dtype=float).reshape(-1, 3)
    Q = np.asarray(Q, dtype=float).reshape(-1, 3)
    out = np.linalg.norm(Q - P, axis=1)
    if len(P) == 0 or world.n_obstacles == 0:
        return out
    if getattr(world, "_seams_on", False):
        ea = np.asarray(world.edge_a, dtype=float).reshape(-1, 3)
        eb = np.asarray(world.edge_b, dtype=float).reshape(-1, 3)
        return np.maximum(out, np.where(np.isfinite(b := one_bend_lengths(P, Q, ea, eb)), b, out))
    starts, ea, eb = _own_edges(world)
    P, Q = np.ascontiguousarray(P), np.ascontiguousarray(Q)
    for c in range(0, len(P), _VIS_CHUNK):
        by = world.segments_blocked_by(P[c:c + _VIS_CHUNK], Q[c:c + _VIS_CHUNK])
        blk = out[c:c + _VIS_CHUNK].copy()
        _crossing_bounds_kernel(P[c:c + _VIS_CHUNK], Q[c:c + _VIS_CHUNK], np.ascontiguousarray(by), starts,
                                ea, eb, blk)
        out[c:c + _VIS_CHUNK] = blk
    return out


def lower_bounds(world: World, points: np.ndarray, visible: np.ndarray,
                 max_pairs: int = BOUND_PAIRS) -> np.ndarray:
    """(m, m) lower bounds of every leg: the straight-line length where the pair is
    visible (exact there), :func:`one_bend_bounds` where it is blocked (symmetric, 0 on
    the diagonal). The bound is lowered by the world's tolerance and a relative 1e-9, so
    that a leg planned to the RCA's tolerance is never shorter than its bound; with a
    robot radius they are taken in the inner world of :func:`_inner`.

    With more than ``max_pairs`` blocked pairs, the one-bend bound is computed for the
    blocked pairs among every point's nearest ``max(10, max_pairs // m)`` points only (a
    tour's legs are short); the others keep the straight-line length, a weaker bound.
    Memory: the (m, m) matrix itself and arrays of the bounded pairs, nothing else m x m."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    m = len(P)
    D = distance_matrix(P)
    if m * (m - 1) // 2 - count_pairs(visible) > max_pairs:
        k = min(m - 1, max(10, max_pairs // max(m, 1)))
        nb = nearest(D, k)
        a = np.repeat(np.arange(m, dtype=np.int32), k)
        b = nb.ravel()
        key = np.unique(np.minimum(a, b).astype(np.int64) * m + np.maximum(a, b))
        iu, ju = key // m, key % m
        keep = ~visible[iu, ju]
        iu, ju = iu[keep], ju[keep]
    else:
        iu, ju = np.nonzero(np.triu(~visible, 1))
    if len(iu):
        b = one_bend_bounds(_inner(world), P[iu], P[ju])
        b = np.maximum(D[iu, ju], b * (1 - 1e-9) - world.tol)
        D[iu, ju] = b
        D[ju, iu] = b
    np.fill_diagonal(D, 0.0)
    return D


def _inner(world: World) -> World:
    """The world whose one-bend bounds hold for legs tightened against the TRUE rounded
    obstacles (:mod:`..world.clearance`): with a robot radius r whose growth overshoots the
    true sum by at most e r, the originals grown by r / (1 + e) lie inside the true sum,
    so a path clear of the true sum is clear of them and no shorter than their bound.
    Without a radius, the world itself (the bounds exactly as before)."""
    if world.originals is None or world.radius <= 0:
        return world

    def make(w: World) -> World:
        r = w.radius
        over = growth_overshoot(w.originals or [], r)
        return World([o.grown(r * r / (r + over)) for o in w.originals or []], tol=w.tol,
                     block_seams=w.block_seams)

    return world.derive("inner_world", make)


def candidate_pairs(D: np.ndarray, k: int) -> list[Pair]:
    """Every point's ``k`` nearest other points under ``D``, as pairs i < j (sorted)."""
    m = D.shape[0]
    k = max(0, min(int(k), m - 1))
    if k == 0:
        return []
    nb = nearest(D, k)
    rows = np.repeat(np.arange(m), k)
    cols = nb.ravel().astype(np.int64)
    key = np.unique(np.minimum(rows, cols) * m + np.maximum(rows, cols))
    return [(int(x), int(y)) for x, y in zip(key // m, key % m) if x != y]


@dataclass(frozen=True)
class LazyConfig(Config):
    """The lazy tour search's first round: the blocked legs to each goal's
    ``lazy_candidates`` nearest goals (under the lower bound)."""

    SECTION = "planning"
    lazy_candidates: int = 5


@dataclass
class LazyResult:
    """What the lazy search produced.

    ``lengths`` (m, m): exact where ``computed``, a lower bound elsewhere; ``legs``: the
    planned blocked legs (visible pairs are computed but need no stored path);
    ``tsp``: the final tour (``order`` begins at ``first``) with the stages of the first
    TSP solve and the search's own figures in ``stages['lazy']``; ``unreachable_used``:
    the final tour still needs a pair without a path (the caller falls back to all pairs
    for a precise error)."""

    lengths: np.ndarray
    computed: np.ndarray
    legs: dict[Pair, PairPath]
    tsp: TSPResult
    rounds: int = 0
    unreachable_used: bool = False
    stats: dict[str, Any] = field(default_factory=dict)


def _tour_edges(order: list[int], open_: bool = False) -> list[Pair]:
    nxt = order[1:] if open_ else order[1:] + order[:1]
    return [(min(a, b), max(a, b)) for a, b in zip(order, nxt) if a != b]


class LazyLegs:
    """The bound matrix of a lazy search and the legs planned so far.

    ``D`` (m, m; changed in place) is exact where ``computed`` (m, m bool), a lower bound
    elsewhere; :meth:`plan_pairs` plans the pairs an answer uses that are still bounds
    with ``plan`` and writes their lengths into ``D``. A tour search (:func:`lazy_tour_search`,
    or a fleet's) alternates it with solving over ``D`` until every pair it uses is exact."""

    def __init__(self, D: np.ndarray, computed: np.ndarray, plan: Callable[[list[Pair]], dict[Pair, PairPath]],
                 reporter: Reporter | None = None) -> None:
        self.D, self.computed, self.plan, self.reporter = D, computed, plan, reporter
        self.legs: dict[Pair, PairPath] = {}
        self.time_s = 0.0

    def plan_pairs(self, pairs: Iterable[Pair]) -> int:
        """Plan the pairs of ``pairs`` (either order) that are still bounds; how many."""
        need = sorted({(min(i, j), max(i, j)) for i, j in pairs if i != j and not self.computed[i, j]})
        if not need:
            return 0
        if self.reporter is not None:
            self.reporter("legs", legs_total=self.reporter.legs_total + len(need))
        t0 = time.monotonic()
        res = self.plan(need)
        self.time_s += time.monotonic() - t0
        for (i, j), pp in res.items():
            self.D[i, j] = self.D[j, i] = pp.length
            self.computed[i, j] = self.computed[j, i] = True
            self.legs[(i, j)] = pp
        return len(need)

    def bounds_in(self, order: list[int], open_: bool) -> list[Pair]:
        """The legs of the tour ``order`` that are still bounds."""
        return [e for e in _tour_edges(order, open_) if not self.computed[e]]


class _TourSearch:
    """One lazy tour search's TSP side: solves over the bound matrix, counted and timed."""

    def __init__(self, lz: LazyLegs, params: Params, first: int | None, stop: Termination) -> None:
        self.lz, self.params, self.first, self.stop = lz, params, first, stop
        self.open_ = params.config(TourConfig).open
        m = lz.D.shape[0]
        self.resolve_each = solved_exactly(params, m) or params.config(TSPConfig).polish == "none"
        # between rounds a warm-started 2-opt + Or-opt suffices (the full polish runs once
        # every leg of the tour is exact)
        self.quick = (params if params.config(TSPConfig).polish in ("none", "2opt", "oropt")
                      else params.with_values({"tsp.polish": "oropt"}))
        self.time_s = 0.0

    def length(self, o: list[int]) -> float:
        return open_length(self.lz.D, o) if self.open_ else tour_length(self.lz.D, o)

    def solve(self, init: list[int] | None, p: Params | None = None) -> TSPResult:
        """A TSP solve over the matrix as it is (warm-started from ``init`` unless every
        solve is exact anyway)."""
        if self.lz.reporter is not None:
            self.lz.reporter("tsp")
        t0 = time.monotonic()
        r = solve_tsp(self.lz.D, self.params if p is None else p, first=self.first, stop=self.stop,
                      open_tour=self.open_, initial_order=None if self.resolve_each else init)
        self.time_s += time.monotonic() - t0
        return r

    def with_seed(self, k: int) -> Params:
        """The parameters of the k-th final search (``hopfield.seed + k``)."""
        seed = self.params.config(HopfieldConfig).seed
        return self.params.with_values({"hopfield.seed": (seed + k) % (2**31 - 1)})


FINAL_SEARCHES = 3
"""The lazy search's final searches up to ``MANY_POINTS`` points (see :func:`final_searches`)."""
MANY_POINTS = 2000
"""Above this many points the lazy search ends with one final search, the polish from the
best tour: each is a full polish, 100 000 kicks at 3000 points. Measured on 3000 goals among
100 shelves (bench/scenegen.py seed 3, AMD EPYC, one run each at load 4): one final search
gave a tour 0.013 % longer than three (1396.37 against 1396.19) in 6.1 s of the plan's CPU
instead of 14.8 (three at 52 000 kicks, before: 1396.17 in 12.5 s)."""


def final_searches(m: int) -> int:
    """How many final searches the lazy search of ``m`` points runs."""
    return FINAL_SEARCHES if m <= MANY_POINTS else 1


def lazy_tour_search(D: np.ndarray, computed: np.ndarray, plan: Callable[[list[Pair]], dict[Pair, PairPath]],
                     params: Params, first: int | None = 0, stop: Termination = NEVER,
                     reporter: Reporter | None = None, force: Iterable[Pair] = (),
                     max_final: int | None = None, initial_order: Sequence[int] | None = None) -> LazyResult:
    """Run the lazy search (module docstring) on the bound matrix ``D`` (m, m; modified
    in place: exact lengths replace bounds as legs are planned) and ``computed`` (m, m
    bool, True where ``D`` is already exact, e.g. visible pairs).

    ``plan(pairs)`` plans legs (i < j) exactly and returns them keyed as asked (e.g.
    :meth:`.executor.LegExecutor.plan`); ``force``: pairs planned in the first round
    whatever the candidates (``--trace-mga``). ``first``: the tour's first point (None:
    an open tour between free ends; ``tour.open`` says whether the tour is open).
    Every TSP solve after the first is warm-started from the last tour
    (``solve_tsp(initial_order=...)``) with 2-opt + Or-opt; once the tour is all exact,
    the final searches (``max_final`` of them, default :func:`final_searches`; seeds
    ``hopfield.seed + 1, + 2, ...``): fresh
    ``solve_tsp`` runs on the matrix as it is then (the heuristic TSP lands in different
    basins for different seeds), the last one a polish from the best tour.
    ``reporter`` hears ``legs_total`` grow round by round and ``tsp`` before every tour
    search. ``initial_order`` (a replan's warm start: the previous tour, completed over
    ``D`` by :func:`~.tsp.insert_cheapest`) replaces the first fresh search by a polish from
    it, and the final searches by one polish from the best tour."""
    t_all = time.monotonic()
    if max_final is None:
        max_final = final_searches(D.shape[0])
    lz = LazyLegs(D, computed, plan, reporter)
    ts = _TourSearch(lz, params, first, stop)
    n_first = lz.plan_pairs(set(candidate_pairs(D, params.config(LazyConfig).lazy_candidates)) | set(force))
    warm = None
    if initial_order is not None and not ts.resolve_each:
        warm = insert_cheapest(D, initial_order, ts.open_, first)
        max_final = 1
    res = ts.solve(warm)
    best, rounds, finals, per_round = _search_rounds(lz, ts, list(res.order), max_final, warm is not None)
    stages = dict(res.stages)
    tour_len = ts.length(best)
    stages["polished_length"] = tour_len
    stages["deadline_hit"] = bool(stages.get("deadline_hit")) or stop.should_stop()
    m = D.shape[0]
    stats = {"rounds": rounds, "final_polishes": finals, "warm_start": warm is not None, "first_round_legs": n_first,
             "legs_per_round": per_round, "bent_planned": len(lz.legs),
             "pairs_computed": count_pairs(computed), "pairs": m * (m - 1) // 2,
             "time_s": {"legs": lz.time_s, "tsp": ts.time_s, "total": time.monotonic() - t_all}}
    stages["lazy"] = stats
    return LazyResult(lengths=D, computed=computed, legs=lz.legs,
                      tsp=TSPResult(order=best, length=tour_len, stages=stages), rounds=rounds,
                      unreachable_used=not np.isfinite(tour_len), stats=stats)


def _search_rounds(lz: LazyLegs, ts: _TourSearch, order: list[int], max_final: int,
                   warm: bool) -> tuple[list[int], int, int, list[int]]:
    """The rounds of the lazy search from the first tour ``order``: plan the tour's bounds
    and re-solve until every leg is exact, then the final searches (other seeds; a shorter
    tour on the mixed matrix brings in bounds, which the next rounds plan). Returns the
    shortest all-exact tour, the rounds, the final searches and the legs per round."""
    rounds = finals = 0
    per_round: list[int] = []
    best: tuple[float, list[int]] | None = None   # the shortest all-exact tour seen
    while True:
        need = lz.bounds_in(order, ts.open_)
        if need:
            per_round.append(lz.plan_pairs(need))
            rounds += 1
            order = list(ts.solve(order, ts.quick).order)
            continue
        cur = ts.length(order)
        if best is None or cur < best[0]:
            best = (cur, list(order))
        if ts.resolve_each or finals >= max_final or ts.stop.should_stop():
            break
        if warm and rounds == 0:
            break   # the warm start's full polish ran on this very matrix: nothing left to polish
        finals += 1
        # a fresh search (another seed) on the matrix as it is now; the last: a polish from the best tour
        new = list(ts.solve(None if finals < max_final else order, ts.with_seed(finals)).order)
        if ts.length(new) < cur * (1 - 1e-12):
            order = new            # shorter on the mixed matrix: plan its bounds, polish again
    assert best is not None
    return best[1], rounds, finals, per_round


def close_blocked_legs(points: np.ndarray, legs: dict[Pair, PairPath], lengths: np.ndarray,
                       computed: np.ndarray, passes: int = 4) -> int:
    """Make the planned blocked legs a metric over the computed legs, in place: where the
    path through another point k (over computed legs) is shorter than a blocked leg
    (i, j), the concatenated path replaces it (method ``closure``).

    The same closure as :func:`.legs.close_legs`, restricted to what can change: a
    visible pair's straight segment is already shortest, so only the blocked legs in
    ``legs`` are improved, each by one hop per pass over ``lengths`` where ``computed``
    (passes repeat while anything changes, so chains of hops are found too): O(m) per
    leg instead of a Floyd-Warshall over all m points. Returns the number of legs replaced."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    L = np.where(computed, lengths, np.inf)
    np.fill_diagonal(L, 0.0)
    changed = 0

    def seg(a: int, b: int) -> np.ndarray | None:
        pp = legs.get((min(a, b), max(a, b)))
        if pp is not None:
            if pp.points is None:
                return None
            return pp.points if a < b else pp.points[::-1]
        return P[[a, b]]                            # a computed visible pair

    for _ in range(passes):
        moved = False
        for (i, j) in sorted(legs):
            pp = legs[(i, j)]
            via = L[i] + L[:, j]
            via[i] = via[j] = np.inf
            k = int(np.argmin(via))
            if not via[k] < L[i, j] * (1 - 1e-12):
                continue
            a, b = seg(i, k), seg(k, j)
            if a is None or b is None:
                continue
            path = np.vstack([a, b[1:]])
            ln = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
            if ln < L[i, j] * (1 - 1e-12):
                legs[(i, j)] = PairPath(i, j, ln, path, method="closure", candidates=pp.candidates,
                                        generations=pp.generations, found_generation=pp.found_generation,
                                        evaluations=pp.evaluations, graph_length=pp.graph_length,
                                        time_s=pp.time_s)
                L[i, j] = L[j, i] = ln
                changed += 1
                moved = True
        if not moved:
            break
    return changed

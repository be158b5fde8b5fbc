"""Fleets: k robots share the goals; each goal is visited by exactly one robot.

``solve_fleet`` is a pure function of a length matrix over points (the goals and the
robots' starts) and the start indices. Objectives:

* ``makespan`` (MIN_MAKESPAN): the longest robot tour as short as possible (then the
  total as tie-break);
* ``total`` (MIN_TOTAL): the sum of the robot tours as short as possible.

``return_to_start``: every robot's tour ends back at its start (closed), or at its last
goal (open). A robot may get no goals (its tour is empty, length 0).

The search (compiled moves in ``fleet_moves.py``):

1. the single tour of robot 0 through every goal (``solve_tsp``, as a one-robot plan
   makes it; under a time budget from the greedy tour, without the Hopfield stage, and
   in a quarter of the budget at most), kept as the answer if nothing better
   is found, so the fleet is never worse than one robot alone; then a first fleet
   solution by cheapest insertion of the goals in that tour's order, each where the
   objective grows least (a search resumed from ``initial`` routes starts from them
   instead, no single tour);
2. the fleet local search: segment exchanges between routes (relocate, swap,
   cross-exchange of up to 3 goals each way), 2-opt* (tail exchange), and 2-opt + Or-opt
   inside every route changed, over neighbour lists;
3. ruin and recreate (simulated annealing over ruin-and-recreate steps): a goal and its
   nearest goals removed (for the makespan, half the time beginning at a goal of the
   longest route) and inserted back where the objective grows least, the local search on
   what changed; the result becomes the current solution when its score (the makespan
   plus 0.3 / k x the total, or the total) is no worse, or with the annealing
   probability, whose temperature falls from 2 (makespan) or 0.3 (total) mean edges of
   the first solution to 0 over the budget (a search resumed from ``initial`` routes: a descent); the best solution is
   kept apart; until the iteration budget, ``stall`` steps without improvement of the
   best, or the deadline;
4. every route polished by the single-tour search (``tsp.polish``: 2-opt, Or-opt,
   Lin-Kernighan moves, double-bridge kicks) with its start fixed; optionally
   (``hopfield_seed``) the Hopfield network's tour of the route as a second start,
   the better kept (``stages`` reports what each stage gave).

One robot is the single tour: ``solve_tsp`` on the goals and the start, exactly as one
robot's plan is made.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.errors import InputError
from ..base.params import Params
from ..base.termination import NEVER, Termination
from .fleet_moves import fleet_ils, fleet_local_search, set_routes
from .tsp import _working_matrix, open_length, polish, solve_tsp, tour_length

__all__ = ["OBJECTIVES", "FleetResult", "fleet_lengths", "solve_fleet"]

OBJECTIVES = ("makespan", "total")

FLEET_NEIGHBOURS = 12
"""Neighbour-list length of the fleet moves."""

RUIN_TARGET = 0.5
"""Makespan: the share of ruins that begin at a goal of the longest route."""

ANNEAL_START = {"makespan": 2.0, "total": 0.3}
"""The ruin-and-recreate's starting temperature per objective, in mean edges of the first
solution (its total length over its goals plus robots): a step changes a few edges
whatever the size of the fleet, so the temperature scales with an edge, not with the
objective. Measured at a fixed step budget, search seeds alternated in one process:
3 x 50 makespan best at 2 (closed seeds 0-7 median 28.21 against 28.80 at 1.25 and 29.32
at 0.8; open worst 24.57 against 24.83 at 1.25), 10 x 500 makespan 28.90 at 2 against
29.48 at 0.5 (2500 steps); the total at 10 x 500 open 247.21 at 0.3 against 248.06 at
1.25 and 248.57 at 2 (3000 steps), at 3 x 50 the same at 0.3 and 1.25."""

MAKESPAN_TOTAL_WEIGHT = 0.3
"""Makespan: the acceptance scores max + this / k x the total (k robots)."""


@dataclass
class FleetResult:
    """The robots' tours. ``routes[r]``: point indices of the goals robot r visits, in
    order after its start (empty: no goals); ``lengths[r]``: its tour's length (with the
    return leg when ``closed``); ``makespan`` = max, ``total`` = sum; ``stages``: what each
    stage of the search gave (objective after it, times, steps)."""

    routes: list[list[int]]
    lengths: list[float]
    makespan: float
    total: float
    objective: str
    closed: bool
    stages: dict[str, Any] = field(default_factory=dict)


def fleet_lengths(D: np.ndarray, starts: Sequence[int], routes: Sequence[Sequence[int]],
                  closed: bool) -> list[float]:
    """Length of every robot's tour over D (start, its goals, and back when closed)."""
    out = []
    for s, r in zip(starts, routes):
        o = [int(s)] + [int(x) for x in r]
        out.append(tour_length(D, o) if closed else open_length(D, o))
    return out


def _check(D: np.ndarray, starts: Sequence[int], objective: str) -> tuple[np.ndarray, list[int], list[int]]:
    """The matrix as floats, the starts and the goals (every point that is no start)."""
    D = np.asarray(D, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise InputError(f"the length matrix must be square, got shape {D.shape}")
    if np.isnan(D).any() or (D < 0).any():
        raise InputError("the length matrix contains NaN or negative lengths")
    if objective not in OBJECTIVES:
        raise InputError(f"unknown fleet objective {objective!r} ({', '.join(OBJECTIVES)})")
    M = D.shape[0]
    S = [int(s) for s in starts]
    if not S:
        raise InputError("a fleet needs at least one robot start")
    for r, s in enumerate(S):
        if not 0 <= s < M:
            raise InputError(f"robot {r}: start index {s} is outside 0..{M - 1}")
    is_start = np.zeros(M, dtype=bool)
    is_start[S] = True
    return D, S, [int(x) for x in np.flatnonzero(~is_start)]


def _score(lengths: Sequence[float], objective: str) -> tuple[float, float]:
    mx = max(lengths) if lengths else 0.0
    tot = float(sum(lengths))
    return (mx, tot) if objective == "makespan" else (tot, mx)


class _Fleet:
    """The arrays of one fleet solution (``fleet_moves``' layout) over the working matrix."""

    def __init__(self, W: np.ndarray, starts: list[int], goals: list[int], closed: bool) -> None:
        self.W = W
        self.closed = closed
        self.S = np.array(starts, dtype=np.int64)
        self.goals = np.array(goals, dtype=np.int64)
        k, n, M = len(starts), max(len(goals), 1), W.shape[0]
        self.R = np.zeros((k, n + 1), dtype=np.int64)
        self.cnt = np.zeros(k, dtype=np.int64)
        self.L = np.zeros(k)
        self.cum = np.zeros((k, n + 1))
        self.rt = np.full(M, -1, dtype=np.int64)
        self.ps = np.full(M, -1, dtype=np.int64)

    def set(self, routes: Sequence[Sequence[int]]) -> None:
        self.cnt[:] = 0
        for r, route in enumerate(routes):
            self.R[r, :len(route)] = route
            self.cnt[r] = len(route)
        set_routes(self.W, self.R, self.S, self.cnt, self.L, self.cum, self.rt, self.ps,
                   self.closed)

    def routes(self) -> list[list[int]]:
        return [[int(x) for x in self.R[r, :self.cnt[r]]] for r in range(len(self.S))]


def _insertion(W: np.ndarray, fl: _Fleet, objective: str, order: list[int]) -> list[list[int]]:
    """Cheapest insertion of the goals, in the order of one tour through them (``order``),
    each where the objective grows least."""
    k = len(fl.S)
    routes: list[list[int]] = [[] for _ in range(k)]
    L = np.zeros(k)
    for x in order:
        best = None
        for r in range(k):
            nodes = [int(fl.S[r])] + routes[r] + ([int(fl.S[r])] if fl.closed else [])
            a = np.array(nodes)
            inc = W[a[:-1], x] + W[x, a[1:]] - W[a[:-1], a[1:]]
            if not fl.closed:
                inc = np.append(inc, W[a[-1], x])
            p = int(np.argmin(inc))
            key = ((max(L.max(), L[r] + inc[p]), inc[p]) if objective == "makespan"
                   else (inc[p], L[r] + inc[p]))
            if best is None or key < best[0]:
                best = (key, r, p, inc[p])
        _, r, p, inc = best
        routes[r].insert(p, int(x))
        L[r] += inc
    return routes


def _route_tsp(W: np.ndarray, start: int, route: list[int], closed: bool, params: Params,
               stop: Termination, hopfield: bool) -> tuple[list[int], float, float]:
    """The route polished by the single-tour search from its current order (start fixed);
    with ``hopfield``, also solved from the Hopfield network's tour (``solve_tsp``), the
    shorter kept. Returns (route, its length, the gain of the Hopfield start: 0 if none)."""
    nodes = route + [start]
    sub = W[np.ix_(nodes, nodes)]
    m = len(nodes)
    first = m - 1
    init = [first] + list(range(len(route)))
    order = polish(sub, init, "lk", stop, seed=params["hopfield.seed"], open_tour=not closed,
                   first=first, neighbours=params["tsp.neighbours"])
    ln = tour_length(sub, order) if closed else open_length(sub, order)
    gain = 0.0
    if hopfield and m >= 4:
        res = solve_tsp(sub, params, first=first, stop=stop, open_tour=not closed)
        if res.length < ln - 1e-9 * max(ln, 1.0):
            gain = ln - res.length
            order, ln = res.order, res.length
    k = order.index(first)
    order = order[k:] + order[:k] if closed else order
    return [nodes[i] for i in order[1:]], ln, gain


def solve_fleet(D: np.ndarray, starts: Sequence[int], params: Params | None = None, *,
                objective: str = "makespan", return_to_start: bool = True,
                stop: Termination = NEVER, iterations: int | None = None,
                stall: int | None = None, hopfield_seed: bool = False,
                initial: Sequence[Sequence[int]] | None = None) -> FleetResult:
    """The robots' tours over the symmetric length matrix ``D`` (points: the goals and the
    starts; ``starts[r]`` = robot r's start point, several robots may share one; every
    other point is a goal, visited by exactly one robot).

    ``objective``: 'makespan' or 'total'; ``return_to_start``: closed tours (else each
    ends at its last goal). ``iterations`` / ``stall``: ruin-and-recreate steps at most /
    without improvement (defaults grow with the goals, and are larger under a deadline,
    which then bounds the search: anytime); ``stop`` (its deadline or a cancel) cuts the
    search short, the result is still a valid assignment. ``initial``: routes to
    start from (e.g. the previous round's on a changed matrix; the search is then a
    descent from them, no annealing). One robot: the single tour
    (``solve_tsp``), as a one-robot plan makes it. Unreachable pairs (inf) count as longer
    than any tour (the caller checks the legs used)."""
    params = params if params is not None else Params()
    D, S, goals = _check(D, starts, objective)
    closed = bool(return_to_start)
    t_all = time.perf_counter()
    stages: dict[str, Any] = {"objective": objective, "robots": len(S), "goals": len(goals),
                              "time_s": {}}
    if not goals:
        return FleetResult([[] for _ in S], [0.0] * len(S), 0.0, 0.0, objective, closed, stages)
    if len(S) == 1:
        return _single(D, S[0], goals, closed, params, stop, objective, stages)
    W, _ = _working_matrix(D)
    fl = _Fleet(W, S, goals, closed)
    eps = 1e-9 * float(np.mean(W[np.ix_(goals, goals)])) if len(goals) > 1 else 1e-12
    times = stages["time_s"]
    t0 = time.perf_counter()
    giant = _giant(D, S, goals, closed, params, stop, objective) if initial is None else None
    times["single_tour"] = time.perf_counter() - t0
    stages["single_tour"] = giant.makespan if giant is not None else None
    t0 = time.perf_counter()
    fl.set(initial if giant is None else _insertion(W, fl, objective, giant.routes[0]))
    stages["initial"] = _score(list(fl.L), objective)[0]
    times["initial"] = time.perf_counter() - t0
    nb = _neighbours(W, S, goals)
    obj = 0 if objective == "makespan" else 1
    t0 = time.perf_counter()
    fleet_local_search(W, fl.R, fl.S, fl.cnt, fl.L, fl.cum, fl.rt, fl.ps, nb, fl.goals, closed,
                       obj, eps, 100)
    stages["local_search"] = _score(list(fl.L), objective)[0]
    times["local_search"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = len(goals)
    timed = stop.deadline is not None  # anytime: with a budget, search on until it (or a long stall)
    iters = iterations if iterations is not None else int(min(10**6 if timed else 200_000,
                                                               (2000 if timed else 400) * n))
    stall_n = stall if stall is not None else int(min(200_000 if timed else 50_000,
                                                      max(5_000 if timed else 2_000, (200 if timed else 60) * n)))
    steps, _ = _ruin_recreate(fl, nb, obj, eps, iters, stall_n, stop,
                              int(params["hopfield.seed"]), anneal=initial is None)
    stages["ruin_recreate"] = _score(list(fl.L), objective)[0]
    stages["ruin_recreate_steps"] = steps
    times["ruin_recreate"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    routes, hop_gain = _polish_routes(W, fl, params, stop, hopfield_seed)
    times["route_polish"] = time.perf_counter() - t0
    lengths = fleet_lengths(D, S, routes, closed)
    stages["route_polish"] = _score(lengths, objective)[0]
    if hopfield_seed:
        stages["hopfield_seed_gain"] = hop_gain
    if giant is not None and (_score(giant.lengths + [0.0] * (len(S) - 1), objective)
                              < _score(lengths, objective)):
        routes = giant.routes + [[] for _ in S[1:]]  # never worse than one robot alone
        lengths = giant.lengths + [0.0] * (len(S) - 1)
        stages["single_tour_kept"] = True
    stages["deadline_hit"] = stop.should_stop()
    times["total"] = time.perf_counter() - t_all
    return FleetResult(routes, lengths, max(lengths), float(sum(lengths)), objective, closed,
                       stages)


def _giant(D: np.ndarray, S: list[int], goals: list[int], closed: bool, params: Params,
           stop: Termination, objective: str) -> FleetResult:
    """Robot 0's single tour through every goal: the order the insertion follows, and the
    answer when no fleet solution beats it. Under a budget from the greedy tour, without
    the Hopfield stage, in a quarter of the budget at most: with the Hopfield stage it took
    0.36-0.52 s of a 2 s budget (3 x 50), from the greedy tour 0.09-0.14 s, for an order
    that only seeds the insertion."""
    share, gp = stop, params
    if stop.deadline is not None:
        share = stop | Termination.after(0.25 * stop.remaining())
        gp = params.with_values({"tsp.hopfield_max_goals": 0})
    return _single(D, S[0], goals, closed, gp, share, objective, {})


def _single(D: np.ndarray, start: int, goals: list[int], closed: bool, params: Params,
            stop: Termination, objective: str, stages: dict[str, Any]) -> FleetResult:
    """One robot: the single tour over the goals and the start (the start last, as a
    one-robot plan orders its points)."""
    nodes = goals + [start]
    sub = D[np.ix_(nodes, nodes)]
    res = solve_tsp(sub, params, first=len(goals), stop=stop, open_tour=not closed)
    route = [nodes[i] for i in res.order if i != len(goals)]
    stages["tsp"] = res.stages
    return FleetResult([route], [res.length], res.length, res.length, objective, closed, stages)


def _neighbours(W: np.ndarray, S: list[int], goals: list[int]) -> np.ndarray:
    """(M, k) the nearest other points of every goal (goals and starts; -1 padded)."""
    M = W.shape[0]
    k = min(FLEET_NEIGHBOURS, M - 1)
    nb = np.full((M, max(k, 1)), -1, dtype=np.int64)
    g = np.array(goals)
    rows = np.array(W[g], dtype=float)
    rows[np.arange(len(g)), g] = np.inf
    part = np.argsort(rows, axis=1, kind="stable")[:, :k]
    nb[g] = part
    return nb


def _ruin_recreate(fl: _Fleet, nb: np.ndarray, obj: int, eps: float, iters: int, stall: int,
                   stop: Termination, seed: int, anneal: bool = True) -> tuple[int, bool]:
    """Ruin-and-recreate steps (``fleet_ils``) in batches between deadline checks (~50 ms
    each, fewer steps as the deadline nears), under a simulated-annealing temperature that falls linearly from
    ``ANNEAL_START`` mean edges to 0 over the budget: the deadline's time or the step
    horizon (the step budget or the stall count, the smaller), whichever is reached first
    (a long deadline would otherwise end by stalling while still hot), so that the search
    ends as a descent from the best region it found.
    Without ``anneal`` (a search resumed from given routes: the lazy legs' rounds) a
    descent throughout, which keeps to the legs those routes use unless others are
    shorter."""
    rng = np.random.default_rng(seed)
    best = (fl.R.copy(), fl.cnt.copy())
    current = (fl.R.copy(), fl.cnt.copy())
    s = _score(list(fl.L), "makespan" if obj == 0 else "total")
    fstate = np.array([s[0], s[1], s[0], s[1]])
    istate = np.zeros(3, dtype=np.int64)
    max_ruin = int(min(12, max(2, len(fl.goals) // max(2, len(fl.S)))))
    weight = MAKESPAN_TOTAL_WEIGHT / len(fl.S) if obj == 0 else 0.0
    total = float(fl.L.sum())
    start = ANNEAL_START["makespan" if obj == 0 else "total"]
    t0_temp = start * total / (len(fl.goals) + len(fl.S)) if anneal else 0.0
    t_start = time.monotonic()
    span = None if stop.deadline is None else max(stop.deadline - t_start, 1e-9)
    horizon = max(1, min(iters, stall))
    batch = 16
    while istate[1] < iters and not istate[2]:
        if stop.should_stop():
            break
        frac = istate[1] / horizon
        if span is not None:
            frac = max(frac, (time.monotonic() - t_start) / span)
        temp = t0_temp * max(0.0, 1.0 - frac)
        t0 = time.perf_counter()
        n = int(min(batch, iters - istate[1]))
        fleet_ils(fl.W, fl.R, fl.S, fl.cnt, fl.L, fl.cum, fl.rt, fl.ps, nb, fl.goals, fl.closed,
                  obj, eps, best, current, fstate, istate, n, stall, max_ruin, RUIN_TARGET, temp, weight, rng)
        dt = time.perf_counter() - t0
        batch = min(batch * 2, 1 << 14) if dt < 0.02 else (max(1, batch // 2) if dt > 0.1 else batch)
        if stop.deadline is not None:
            # no batch past the deadline: the last ones shrink to the steps left before it
            # (a 2 s search ended up to 24 ms late, a 20 s one up to 70 ms)
            per_step = dt / max(n, 1)
            batch = max(1, min(batch, int(stop.remaining() / max(per_step, 1e-9))))
    fl.R[:] = best[0]
    fl.cnt[:] = best[1]
    set_routes(fl.W, fl.R, fl.S, fl.cnt, fl.L, fl.cum, fl.rt, fl.ps, fl.closed)
    return int(istate[1]), bool(istate[2])


def _polish_routes(W: np.ndarray, fl: _Fleet, params: Params, stop: Termination,
                   hopfield: bool) -> tuple[list[list[int]], float | None]:
    """Every route polished by the single-tour search (never longer than it was); with
    ``hopfield`` also the total the Hopfield starts saved over the polish alone."""
    routes = fl.routes()
    saved = 0.0
    for r, route in enumerate(routes):
        if len(route) < 3:
            continue
        new, ln, gain = _route_tsp(W, int(fl.S[r]), route, fl.closed, params, stop, hopfield)
        if ln < float(fl.L[r]):
            routes[r] = new
        saved += gain
    return routes, (saved if hopfield else None)

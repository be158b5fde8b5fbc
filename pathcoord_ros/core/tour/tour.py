"""The tour itself: visiting order over the pairwise paths, expanded into one path.

``build_tour`` takes the goals (plus the robot's start as the last point when it is
known), the pairwise shortest collision-free path lengths (``np.inf`` where no path
exists) and the pairwise paths, solves the TSP (``tsp.solve_tsp``) and expands every
tour edge into its pair path (reversed when walked from the higher to the lower index).
The result follows the interface contract (README): ``order`` is a permutation of the goal
indices that begins with goal 0, or, with a start, the goals in visiting order after
the start (the tour begins and ends at the start); ``path`` is closed (first point ==
last point); ``length`` is the length of that path.

Open tours (parameter ``tour.open``): no return leg. The path begins at the start when
there is one, else at one end of the shortest open path through the goals (``order``
then begins at its lower-index end goal, not necessarily goal 0); ``path`` ends at the
last goal visited (first point != last point), ``length`` and ``leg_lengths`` have no
return leg.

Unreachable pairs are reported (``Tour.unreachable``), never silently bridged: if the
goals fall into groups with no path between them, or if every tour would need a pair
without a path, ``PlanningError`` says which goals are concerned.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..base.errors import InputError, PlanningError, UnreachableError
from ..base.params import Params
from ..base.termination import NEVER, Termination
from .tsp import TourConfig, TSPResult, solve_tsp

__all__ = ["Tour", "build_tour"]


@dataclass
class Tour:
    """A planned tour, closed unless ``open``.

    ``order``: goal indices in visiting order (a permutation of 0..n-1; a closed tour
    without a start begins with 0). ``node_cycle``: point indices in visiting order,
    beginning at the first point (the start, if any), not repeated at the end. ``length``:
    length of ``path``. ``path`` (k, 3): the whole tour, first == last when closed, ending
    at the last goal when open. ``leg_lengths``: the pair length of every leg in walking
    order (leg k from the k-th visited point to the next; with the return leg unless
    open). ``stages``: what the TSP stages contributed (``TSPResult.stages`` plus
    ``pair_length_sum``). ``unreachable``: all pairs (i < j) of points with no
    collision-free path.
    """

    order: list[int]
    node_cycle: list[int]
    length: float
    path: np.ndarray
    stages: dict[str, Any] = field(default_factory=dict)
    unreachable: list[tuple[int, int]] = field(default_factory=list)
    leg_lengths: list[float] = field(default_factory=list)
    open: bool = False


def _name(i: int, start_index: int | None) -> str:
    return "the start" if i == start_index else f"goal {i}"


def _names(idx: list[int], start_index: int | None) -> str:
    """'the start and goals 1, 4' / 'goal 3' / 'goals 1, 4'."""
    parts = []
    if start_index is not None and start_index in idx:
        parts.append("the start")
    goals = sorted(i for i in idx if i != start_index)
    if goals:
        parts.append(("goal " if len(goals) == 1 else "goals ") + ", ".join(map(str, goals)))
    return " and ".join(parts)


def _polyline_length(P: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()) if len(P) > 1 else 0.0


def _edge_path(a: int, b: int, points: np.ndarray, lengths: np.ndarray,
               pair_paths: dict[tuple[int, int], np.ndarray], tol: float,
               start_index: int | None) -> np.ndarray:
    """The stored path from point a to point b (reversed if stored as b -> a), with its end
    points snapped to the exact points. A missing entry is accepted only for a pair whose
    length is the straight-line distance (then the straight segment)."""
    i, j = (a, b) if a < b else (b, a)
    P = pair_paths.get((i, j))
    if P is None and (j, i) in pair_paths:
        P = np.asarray(pair_paths[(j, i)], dtype=float)[::-1]
    if P is None:
        straight = float(np.linalg.norm(points[j] - points[i]))
        if abs(straight - float(lengths[i, j])) <= tol:
            P = np.array([points[i], points[j]])
        else:
            raise PlanningError(
                f"no path stored between {_name(i, start_index)} and {_name(j, start_index)} "
                f"although their length is {float(lengths[i, j]):.6g}")
    P = np.array(P, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 1 or not np.all(np.isfinite(P)):
        raise PlanningError(f"path between {_name(i, start_index)} and {_name(j, start_index)} "
                            f"is not a finite (k, 3) array")
    if np.linalg.norm(P[0] - points[i]) > tol or np.linalg.norm(P[-1] - points[j]) > tol:
        raise PlanningError(f"path between {_name(i, start_index)} and {_name(j, start_index)} "
                            f"does not run from one to the other")
    if len(P) == 1:
        P = np.vstack([P, P])
    P[0], P[-1] = points[i], points[j]
    return P if a < b else P[::-1]


def _check_components(finite: np.ndarray, start_index: int | None) -> None:
    """Raise PlanningError if the points fall into groups with no path between them."""
    ncomp, labels = connected_components(csr_matrix(finite), directed=False)
    if ncomp <= 1:
        return
    groups = [list(np.flatnonzero(labels == c)) for c in range(ncomp)]
    first = start_index if start_index is not None else 0
    main = next(g for g in groups if first in g)
    others = [g for g in groups if g is not main]
    cut = sorted(int(i) for g in others for i in g)
    if len(others) == 1:
        msg = (f"no collision-free tour exists: {_names(cut, start_index)} cannot be reached "
               f"from {_names([int(i) for i in main], start_index)}")
    else:
        listed = "; ".join("{" + _names([int(i) for i in g], start_index) + "}" for g in groups)
        msg = (f"no collision-free tour exists: the points fall into {ncomp} groups with no path "
               f"between them: {listed} ({_names(cut, start_index)} cut off)")
    raise UnreachableError(msg)


def _symmetric_lengths(lengths: np.ndarray, block: int = 256) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """One copy of the lengths, symmetric (the longer direction; a pair missing in one
    direction has no path), zero diagonal, made in square blocks so that no other m x m
    temporary exists; and the unreachable pairs (i < j)."""
    L = np.array(lengths, dtype=float)
    np.fill_diagonal(L, 0.0)
    m = L.shape[0]
    unreachable: list[tuple[int, int]] = []
    for r0 in range(0, m, block):
        r1 = min(m, r0 + block)
        for c0 in range(r0, m, block):
            c1 = min(m, c0 + block)
            A = L[r0:r1, c0:c1]
            B = L[c0:c1, r0:r1].T
            fin = np.isfinite(A) & np.isfinite(B)
            val = np.where(fin, np.maximum(A, B), np.inf)
            L[r0:r1, c0:c1] = val
            L[c0:c1, r0:r1] = val.T
            for i, j in zip(*np.nonzero(~fin)):
                if r0 + i < c0 + j:
                    unreachable.append((int(r0 + i), int(c0 + j)))
    unreachable.sort()
    return L, unreachable


def build_tour(points: np.ndarray, lengths: np.ndarray,
               pair_paths: dict[tuple[int, int], np.ndarray], params: Params,
               start_index: int | None = None, stop: Termination = NEVER, *,
               initial_order: list[int] | None = None, tsp: TSPResult | None = None) -> Tour:
    """Plan the tour through ``points`` (m, 3): goals, then the start as the last row
    when ``start_index`` (= m - 1) is given; open (no return leg) when ``tour.open``.

    ``lengths`` (m, m): pairwise path lengths, ``np.inf`` where no path exists;
    ``pair_paths[(i, j)]`` (i < j): the path from point i to point j. A closed tour begins
    and ends at the start, else at goal 0; an open one begins at the start, else at a free
    end. ``initial_order`` (point indices, e.g. a previous ``node_cycle``) warm-starts the
    TSP polish. ``tsp``: a tour already searched over ``lengths`` (the lazy search's),
    expanded as it is instead of solving the TSP here. Raises PlanningError when no tour
    avoids the unreachable pairs (naming the goals), InputError on malformed input.
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 1:
        raise InputError(f"points must be an (m, 3) array with m >= 1, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError("points contain non-finite coordinates")
    m = P.shape[0]
    L = np.asarray(lengths, dtype=float)
    if L.shape != (m, m):
        raise InputError(f"lengths must be ({m}, {m}) for {m} points, got {L.shape}")
    for r0 in range(0, m, 256):  # row blocks: no m x m temporary
        blk = L[r0:r0 + 256]
        if np.isnan(blk).any() or (blk < 0).any():
            raise InputError("lengths contain NaN or negative values")
    if start_index is not None and start_index != m - 1:
        raise InputError(f"the start must be the last point (index {m - 1}), got {start_index}")
    L, unreachable = _symmetric_lengths(L)
    open_ = bool(params.config(TourConfig).open)
    first = start_index if start_index is not None else (None if open_ else 0)
    scale = float(np.ptp(P, axis=0).max()) if m > 1 else 1.0
    tol = 1e-6 * max(scale, 1.0)

    if m == 1:
        path = np.array([P[0]]) if open_ else np.array([P[0], P[0]])
        return Tour(order=[] if start_index is not None else [0], node_cycle=[0], length=0.0,
                    path=path, stages={"solver": "trivial", "open": open_, "pair_length_sum": 0.0},
                    unreachable=[], leg_lengths=[] if open_ else [0.0], open=open_)

    if unreachable:
        _check_components(np.isfinite(L), start_index)
    res = tsp if tsp is not None else solve_tsp(L, params, first=first, stop=stop, open_tour=open_,
                                                initial_order=initial_order)
    cycle = res.order
    edges = list(zip(cycle, cycle[1:] if open_ else cycle[1:] + cycle[:1]))
    bad = [(a, b) for a, b in edges if not np.isfinite(L[a, b])]
    if bad:
        nodes = sorted({x for e in bad for x in e})
        lines = []
        for x in nodes:
            partners = [int(y) for y in np.flatnonzero(~np.isfinite(L[x])) if y != x]
            lines.append(f"{_name(x, start_index)} cannot reach {_names(partners, start_index)}")
        raise UnreachableError("no tour avoids the pairs without a collision-free path: "
                            + "; ".join(lines))
    pieces = [_edge_path(a, b, P, L, pair_paths, tol, start_index) for a, b in edges]
    path = np.vstack([pieces[0]] + [p[1:] for p in pieces[1:]])
    if not open_:
        path[-1] = path[0]
    legs = [float(L[a, b]) for a, b in edges]
    stages = dict(res.stages)
    stages["pair_length_sum"] = float(sum(legs))
    order = [x for x in cycle if x != start_index]
    return Tour(order=order, node_cycle=list(cycle), length=_polyline_length(path), path=path,
                stages=stages, unreachable=unreachable, leg_lengths=legs, open=open_)

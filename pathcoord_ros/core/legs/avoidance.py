"""The obstacle-avoidance strategy: the shortest collision-free path between every pair.

For each pair of points (goals, and the start when there is one):

- if one sees the other (the segment enters no grown obstacle), the straight segment;
- otherwise the path bends over obstacle edges: the modified Genetic Algorithm selects
  the edges (:mod:`.mga`) and the Recursive Compensation Algorithm places the optimal
  node on each (:mod:`.rca`). By default the MGA's first generation is seeded from a
  visibility graph over edge sample points (:mod:`.vgraph`), whose path is feasible and
  so also bounds the answer from above; candidate edges are pruned to those that can lie
  on a path no longer than that bound (the ellipsoid with the two points as foci).

``pairwise.method = exhaustive`` replaces the MGA by a search over all edge subsets up to
``pairwise.exhaustive_max_edges`` edges (the paper's method for "fewer than 4
obstacles"); the tests use it as an independent check of the MGA.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from ..base.config import Config
from ..base.params import Params
from ..base.termination import NEVER, Termination
from ..world.world import World
from .certificate import certify
from .mga import BatchEvaluator, MGAConfig, ModifiedGA, PairProblem, PathEvaluator, guide_keys
from .rca import RCAConfig, rca_batch
from .vgraph import GraphPath, VGraphConfig, VisibilityGraph


@dataclass(frozen=True)
class AvoidanceConfig(Config):
    """How a blocked leg's edges are selected: ``method`` 'mga' (the paper's) or
    'exhaustive' (every subset up to ``exhaustive_max_edges`` edges); ``repair_rounds``:
    edges inserted where a seed's path cuts an obstacle (:func:`repair_orders`);
    ``certify``: every leg gets a certified lower bound (:mod:`.certificate`), refined up
    to ``certify_rounds`` times until it is within ``certify_gap`` of the leg's length;
    ``exact_clearance``: tighten bent legs against the true rounded obstacles
    (:mod:`.world.clearance`)."""

    SECTION = "pairwise"
    method: str = "mga"
    exhaustive_max_edges: int = 3
    repair_rounds: int = 4
    certify: bool = False
    certify_gap: float = 1e-3
    certify_rounds: int = 8
    exact_clearance: bool = True


@dataclass
class PairPath:
    """The shortest path found between points ``i`` and ``j``."""

    i: int
    j: int
    length: float                  # inf when no path exists
    points: np.ndarray | None      # (k, 3) from point i to point j
    edges: tuple[int, ...] = ()    # global obstacle-edge ids the path bends on, in order
    method: str = "straight"       # straight | mga | exhaustive | seed | descent | vgraph | unreachable
    candidates: int = 0            # chromosome length (candidate edges after pruning)
    generations: int = 0
    found_generation: int = 0
    evaluations: int = 0
    graph_length: float | None = None   # the seeding visibility-graph path's length
    time_s: float = 0.0
    lower_bound: float | None = None    # certified: no collision-free path is shorter (None: not certified)

    @property
    def gap_bound(self) -> float | None:
        """How much longer than the shortest path this leg can be at most (``length -
        lower_bound``, 0 for a straight leg; None where no lower bound was certified)."""
        if self.method == "straight":
            return 0.0
        if self.lower_bound is None or not np.isfinite(self.length):
            return None
        return max(float(self.length - self.lower_bound), 0.0)

    def record(self) -> dict[str, Any]:
        """The leg as its JSON record: length, method, bends, and the certificate."""
        ok = bool(np.isfinite(self.length))
        return {"length": float(self.length) if ok else None, "method": self.method,
                "bends": 0 if self.points is None else max(len(self.points) - 2, 0),
                "lower_bound": None if self.lower_bound is None else float(self.lower_bound),
                "gap_bound": self.gap_bound}


def edge_labels(world: World, ids: np.ndarray) -> list[str]:
    """Human-readable labels ``obstacle:e<k>`` (k 1-based within the obstacle;
    ``obstacle[i]:e<k>`` for piece i of an obstacle made of several convex pieces)."""
    owner = np.asarray(world.edge_owner)
    first = {}
    for g, o in enumerate(owner):
        first.setdefault(int(o), g)
    names = [getattr(ob, "name", str(k)) for k, ob in enumerate(world.obstacles)]
    count: dict[str, int] = {}
    for n in names:
        count[n] = count.get(n, 0) + 1
    seen: dict[str, int] = {}
    for k, n in enumerate(names):
        if count[n] > 1:
            seen[n] = seen.get(n, -1) + 1
            names[k] = f"{n}[{seen[n]}]"
    return [f"{names[int(owner[g])]}:e{int(g) - first[int(owner[g])] + 1}" for g in ids]


@njit(cache=True, nogil=True)
def _ellipse_sums(ea, eb, p, q, out):
    """:func:`ellipse_sums` over edges ``ea -> eb`` (E, 3) into ``out`` (E,)."""
    for e in range(ea.shape[0]):
        d0 = eb[e, 0] - ea[e, 0]
        d1 = eb[e, 1] - ea[e, 1]
        d2 = eb[e, 2] - ea[e, 2]
        ln = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        m = max(ln, 1e-300)
        u0, u1, u2 = d0 / m, d1 / m, d2 / m
        a0, a1, a2 = p[0] - ea[e, 0], p[1] - ea[e, 1], p[2] - ea[e, 2]
        b0, b1, b2 = q[0] - ea[e, 0], q[1] - ea[e, 1], q[2] - ea[e, 2]
        sp = a0 * u0 + a1 * u1 + a2 * u2                 # the two points along the edge's line
        sq = b0 * u0 + b1 * u1 + b2 * u2
        x0, x1, x2 = a0 - sp * u0, a1 - sp * u1, a2 - sp * u2
        y0, y1, y2 = b0 - sq * u0, b1 - sq * u1, b2 - sq * u2
        rp = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)        # ... and their distances from it
        rq = np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
        den = rp + rq
        gamma = rp / den if den > 0 else 0.5
        s = min(max((1 - gamma) * sp + gamma * sq, 0.0), ln)
        X0, X1, X2 = ea[e, 0] + s * u0, ea[e, 1] + s * u1, ea[e, 2] + s * u2
        f0, f1, f2 = X0 - p[0], X1 - p[1], X2 - p[2]
        g0, g1, g2 = q[0] - X0, q[1] - X1, q[2] - X2
        out[e] = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2) + np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    return out


def ellipse_sums(world: World, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """min over each edge's points x of |p x| + |x q|, for every obstacle edge (E,).

    This is a one-node RCA in closed form: unfold about the edge's line, the minimiser is
    s* = (1 - gamma) s_p + gamma s_q with gamma = r_p / (r_p + r_q) (eq. 15-16), clamped.
    (Compiled; the same formula as the former numpy form, bench/reference/pairwise_numpy.py,
    whose sums it matches to a few ulps.)
    """
    ea = np.ascontiguousarray(world.edge_a, dtype=float).reshape(-1, 3)
    eb = np.ascontiguousarray(world.edge_b, dtype=float).reshape(-1, 3)
    return _ellipse_sums(ea, eb, np.ascontiguousarray(p, dtype=float).reshape(3),
                         np.ascontiguousarray(q, dtype=float).reshape(3), np.empty(len(ea)))


def ellipsoid_candidates(world: World, p: np.ndarray, q: np.ndarray, bound: float) -> np.ndarray:
    """Edges that can lie on a path from p to q no longer than ``bound``.

    An edge is kept when min over its points x of |p x| + |x q| <= bound, i.e. it meets
    the ellipsoid with foci p and q (:func:`ellipse_sums`).
    """
    n_edges = len(np.asarray(world.edge_a))
    if not np.isfinite(bound) or n_edges == 0:
        return np.arange(n_edges)
    return np.flatnonzero(ellipse_sums(world, p, q) <= bound * (1 + 1e-9) + world.tol)


def seed_edges(world: World, graph: VisibilityGraph, gp: GraphPath) -> list[int]:
    """The obstacle edges a graph path bends on, in order (see :func:`seed_sequences`)."""
    return [int(e) for e in seed_sequences(world, graph, [gp])[0][0]]


def seed_edges_t(world: World, graph: VisibilityGraph, gp: GraphPath) -> tuple[list[int], list[float]]:
    """:func:`seed_edges` plus each edge's parameter t at the graph node (0/1 at a vertex)."""
    e, t = seed_sequences(world, graph, [gp])[0]
    return [int(x) for x in e], [float(x) for x in t]


def _vertex_edge_csr(world: World) -> tuple[np.ndarray, np.ndarray]:
    """``world.vertex_edges`` as CSR arrays ``(ptr, idx)``, built once per world."""

    def make(w: World) -> tuple[np.ndarray, np.ndarray]:
        ve = w.vertex_edges
        ptr = np.r_[0, np.cumsum([len(x) for x in ve])].astype(np.int64)
        idx = np.concatenate(ve).astype(np.int64) if len(ve) and ptr[-1] else np.zeros(0, np.int64)
        return ptr, idx

    return world.derive("vertex_edge_csr", make)


def seed_sequences(world: World, graph: VisibilityGraph | None, paths: list[GraphPath]
                   ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per graph path, the obstacle edges it bends on in order and each edge's parameter t
    at the graph node (0/1 at a vertex); all paths in one batch. The nodes' edges,
    parameters and vertices come with the paths (their graphs may differ) or, for paths
    without them, from ``graph``.

    An edge sample lies on its edge. At a vertex v the path could slide along any incident
    edge; it is taken along the edge d that shortens it fastest: the derivative of
    |v - prev| + |next - v| along d is d . (a - b), with a, b the unit directions in and
    out, so the most negative wins (ties: the first incident edge). Repeats of one edge in
    a row count once.
    """
    if not paths:
        return []
    lens = np.fromiter((len(gp.nodes) for gp in paths), dtype=np.int64, count=len(paths))
    ln = np.maximum(lens - 2, 0)
    if ln.sum() == 0:
        return [(np.zeros(0, np.int64), np.zeros(0)) for _ in paths]
    own = np.repeat(np.arange(len(paths)), ln)
    # the interior nodes of every path, as positions in the paths' concatenation
    pos = np.repeat(np.cumsum(lens) - lens + 1, ln) + (np.arange(int(ln.sum())) - np.repeat(np.cumsum(ln) - ln, ln))
    all_pts = np.concatenate([gp.points for gp in paths])
    node = np.concatenate([gp.nodes for gp in paths]).astype(np.int64)[pos]
    cur, prev, nxt = all_pts[pos], all_pts[pos - 1], all_pts[pos + 1]
    if all(gp.edge is not None for gp in paths):
        e = np.concatenate([gp.edge for gp in paths]).astype(np.int64)[pos]
        t = np.concatenate([gp.t for gp in paths])[pos]
        v = np.concatenate([gp.vertex for gp in paths]).astype(np.int64)[pos]
    else:
        e = np.asarray(graph.node_edge)[node].copy()
        t = np.asarray(graph.node_t)[node].copy()
        v = np.asarray(graph.node_vertex)[node]
    at_v = np.flatnonzero((e < 0) & (v >= 0))
    if len(at_v):
        ptr, idx = _vertex_edge_csr(world)
        vv = v[at_v]
        cnt = ptr[vv + 1] - ptr[vv]
        grp = np.repeat(np.arange(len(at_v)), cnt)
        inc = idx[np.repeat(ptr[vv], cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt))]
        a = cur[at_v] - prev[at_v]
        b = nxt[at_v] - cur[at_v]
        a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-300)[:, :]
        b /= np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-300)
        ev = np.asarray(world.edge_vertex_ids)
        ea = np.asarray(world.edge_a, dtype=float)
        eb = np.asarray(world.edge_b, dtype=float)
        first = ev[inc, 0] == vv[grp]
        away = np.where(first[:, None], eb[inc] - ea[inc], ea[inc] - eb[inc])     # from the vertex out
        away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-300)
        score = np.einsum("ij,ij->i", away, (a - b)[grp])
        o = np.lexsort((score, grp))
        head = np.ones(len(o), dtype=bool)
        head[1:] = grp[o][1:] != grp[o][:-1]
        pick = o[head]                                   # best incident edge per vertex node
        got = np.zeros(len(at_v), dtype=bool)
        got[grp[pick]] = True
        e[at_v[grp[pick]]] = inc[pick]
        t[at_v[grp[pick]]] = np.where(first[pick], 0.0, 1.0)
        e[at_v[~got]] = -1                               # a vertex without edges: skipped
    ok = e >= 0
    own, e, t = own[ok], e[ok], t[ok]
    new = np.ones(len(e), dtype=bool)
    new[1:] = (own[1:] != own[:-1]) | (e[1:] != e[:-1])
    own, e, t = own[new], e[new], t[new]
    sp = np.searchsorted(own, np.arange(len(paths) + 1)).tolist()
    return [(e[a:b], t[a:b]) for a, b in zip(sp, sp[1:])]


def feasible_descent(world: World, starts: np.ndarray, goals: np.ndarray, seqs: list[np.ndarray],
                     t_graph: list[np.ndarray], tol: float, steps: int = 24) -> list[tuple[float, np.ndarray] | None]:
    """Shorten collision-free graph paths without leaving free space.

    The length is convex in the edge parameters t, so along the straight line from the
    graph path's t_g to the RCA optimum t* of the same edges, every point is no longer
    than the graph path: L(t_g + a (t* - t_g)) <= (1 - a) L(t_g) + a L(t*). The largest
    step ``a`` (on a geometric grid down to 2^-steps) whose path is collision-free is
    taken. Returns per sequence ``(length, points)`` or None (nothing better found).
    Everything is batched: one RCA call, one collision call.
    """
    B = len(seqs)
    if B == 0:
        return []
    L = max(len(s) for s in seqs)
    ea = np.zeros((B, L, 3))
    eb = np.zeros((B, L, 3))
    mask = np.zeros((B, L), dtype=bool)
    t0 = np.zeros((B, L))
    for r, (sq, tg) in enumerate(zip(seqs, t_graph)):
        ea[r, :len(sq)] = world.edge_a[sq]
        eb[r, :len(sq)] = world.edge_b[sq]
        mask[r, :len(sq)] = True
        t0[r, :len(sq)] = tg
    res = rca_batch(starts, goals, ea, eb, mask, tol=tol, t0=t0)
    alphas = np.r_[1.0, 0.5 ** np.arange(1, steps + 1) * 1.0]
    alphas = np.unique(np.r_[alphas, np.linspace(0.05, 0.95, 19)])[::-1]
    A = len(alphas)
    t = t0[:, None, :] + alphas[None, :, None] * (res.t - t0)[:, None, :]       # (B, A, L)
    nodes = ea[:, None] + t[..., None] * (eb - ea)[:, None]                      # (B, A, L, 3)
    chain = np.concatenate([np.broadcast_to(starts[:, None, None], (B, A, 1, 3)), nodes,
                            np.broadcast_to(goals[:, None, None], (B, A, 1, 3))], axis=2)
    n = mask.sum(axis=1)
    out: list[tuple[float, np.ndarray] | None] = []
    P0, P1, own = [], [], []
    for r in range(B):
        c = np.concatenate([chain[r, :, :n[r] + 1], goals[r][None, None].repeat(A, axis=0)], axis=1)
        P0.append(c[:, :-1].reshape(-1, 3))
        P1.append(c[:, 1:].reshape(-1, 3))
        own.append(np.repeat(r * A + np.arange(A), n[r] + 1))
    blocked = world.segments_blocked(np.vstack(P0), np.vstack(P1))
    bad = np.bincount(np.concatenate(own)[blocked], minlength=B * A).reshape(B, A) > 0
    for r in range(B):
        ok = np.flatnonzero(~bad[r])
        if not len(ok):
            out.append(None)
            continue
        a = int(ok[0])                                   # alphas descend: largest feasible step
        c = np.concatenate([chain[r, a, :n[r] + 1], goals[r][None]], axis=0)
        out.append((float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()), c))
    return out


def _obstacle_edges(world: World) -> np.ndarray:
    """(n + 1,) CSR starts of every obstacle's edges in the world's edge arrays (the edges
    are stored obstacle by obstacle, clipped pieces too)."""
    return world.derive("obstacle_edge_starts", lambda w: np.searchsorted(
        np.asarray(w.edge_owner), np.arange(w.n_obstacles + 1)).astype(np.int64))


def repair_orders(world: World, evaluator: BatchEvaluator, starts: np.ndarray, goals: np.ndarray,
                  seqs: list[np.ndarray], ts: list[np.ndarray], rounds: int = 4
                  ) -> list[tuple[float, np.ndarray, np.ndarray] | None]:
    """Repair edge sequences whose RCA path enters an obstacle: where a segment of the path
    cuts obstacle O, the edge of O with the shortest one-bend detour between that
    segment's ends is inserted there (the path must go around O, over one of its edges),
    and the sequence is compensated again; up to ``rounds`` times. The active-set step an
    edge sequence chosen on a coarse graph lacks: the shortest path often grazes an edge
    the graph's route passed at a sample (all batched: one RCA call and one collision
    call per round). Returns per sequence ``(length, global edge ids, t)`` of its first
    collision-free repair, or None."""
    out: list[tuple[float, np.ndarray, np.ndarray] | None] = [None] * len(seqs)
    todo = list(range(len(seqs)))
    cur = [np.asarray(q, dtype=np.int64) for q in seqs]
    tcur = [np.asarray(t, dtype=float) for t in ts]
    est = _obstacle_edges(world)
    ea_all = np.asarray(world.edge_a, dtype=float)
    eb_all = np.asarray(world.edge_b, dtype=float)
    for _ in range(rounds):
        if not todo:
            break
        nxt = []
        for r in todo:
            pts = np.vstack([starts[r], ea_all[cur[r]] + tcur[r][:, None] * (eb_all[cur[r]] - ea_all[cur[r]]),
                             goals[r]])
            hit = world.segment_blockers(pts[:-1], pts[1:])
            ins: list[tuple[int, int]] = []
            for k in np.flatnonzero(hit >= 0):
                o = int(hit[k])
                e0, e1 = int(est[o]), int(est[o + 1])
                if e1 <= e0:
                    continue
                d = _ellipse_sums(ea_all[e0:e1], eb_all[e0:e1], pts[k], pts[k + 1], np.empty(e1 - e0))
                # the segment's own end edges are no detour (a point on one is its own minimum)
                ends = cur[r][max(k - 1, 0):k + 1]
                ends = ends[(ends >= e0) & (ends < e1)] - e0
                d[ends] = np.inf
                if np.isfinite(d).any():
                    ins.append((k, e0 + int(np.argmin(d))))
            if not ins:
                continue
            sq = cur[r].tolist()
            for k, e in sorted(ins, reverse=True):
                sq.insert(k, e)
            cur[r] = np.asarray(sq, dtype=np.int64)
            nxt.append(r)
        if not nxt:
            break
        items = [(PairProblem(world, starts[r], goals[r], cur[r], np.zeros(len(cur[r]))), np.arange(len(cur[r])))
                 for r in nxt]
        lens, coll, tt = evaluator.evaluate_orders(items)
        todo = []
        for x, r in enumerate(nxt):
            tcur[r] = tt[x]
            if coll[x] == 0 and np.isfinite(lens[x]):
                out[r] = (float(lens[x]), cur[r], tt[x])
            else:
                todo.append(r)
    return out


def exhaustive_search(evaluator: PathEvaluator, max_edges: int, chunk: int = 4096) -> tuple[np.ndarray, bool]:
    """Best chromosome over all subsets of at most ``max_edges`` candidate edges."""
    C = evaluator.n_candidates
    best_bits = np.zeros(C, dtype=bool)
    best_len = np.inf
    buf: list[np.ndarray] = []

    def flush() -> None:
        nonlocal best_bits, best_len
        if not buf:
            return
        chroms = np.array(buf, dtype=bool)
        ev = evaluator.evaluate(chroms)
        ok = (ev.collisions == 0) & np.isfinite(ev.length)
        if ok.any():
            k = int(np.flatnonzero(ok)[np.argmin(ev.length[ok])])
            if ev.length[k] < best_len:
                best_len, best_bits = float(ev.length[k]), chroms[k].copy()
        buf.clear()

    for r in range(1, min(max_edges, C) + 1):
        for comb in itertools.combinations(range(C), r):
            c = np.zeros(C, dtype=bool)
            c[list(comb)] = True
            buf.append(c)
            if len(buf) >= chunk:
                flush()
    flush()
    return best_bits, bool(np.isfinite(best_len))


@dataclass
class _PairWork:
    """One blocked leg as it goes through the pipeline of :func:`bent_paths`."""

    i: int
    j: int
    p: np.ndarray
    q: np.ndarray
    graph: VisibilityGraph | None = None                    # its seeding graph, where the leg's points are
    gi: int = 0                                             # ... points gi and gj
    gj: int = 1
    graph_path: GraphPath | None = None
    seqs: list[np.ndarray] = field(default_factory=list)   # seed sequences, global edge ids
    explicit: tuple[float, np.ndarray, np.ndarray] | None = None   # best seed: (length, global ids, t)
    cand: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sums: np.ndarray | None = None                          # ellipse_sums of the two points, once
    problem: PairProblem | None = None
    seed_bits: list[np.ndarray] = field(default_factory=list)
    bits: np.ndarray | None = None                          # the edge selector's best chromosome
    generations: int = 0
    found_generation: int = 0
    best: tuple[float, np.ndarray, tuple[int, ...], str] | None = None   # (length, points, edges, method)
    lower_bound: float | None = None                        # certified (pairwise.certify)


def _deadline(stop: Termination, w: _PairWork, stage: str) -> None:
    """Stop (BudgetExceeded / PlanCanceled) naming the pair and the stage once ``stop`` holds."""
    stop.check(f"while planning the path between points {w.i} and {w.j} ({stage})")


@dataclass
class _Stages:
    """What every stage of :func:`bent_paths` shares: the world, the seeding graph, the
    parameters, the two RCA evaluators (loose for the search, tight for the answer)."""

    world: World
    graph: VisibilityGraph | None
    params: Params
    loose: BatchEvaluator
    tight: BatchEvaluator
    stop: Termination
    mga: MGAConfig
    vgraph: VGraphConfig
    avoid: AvoidanceConfig


def _seeds(st: _Stages, work: list[_PairWork]) -> None:
    """1. Seeds: the via-node paths of the graph, their edge sequences (inside the graph
    path's ellipsoid) compensated by RCA in one batch; the best collision-free one is the
    leg's ``explicit`` seed and bounds the answer."""
    world = st.world
    n_edges = len(np.asarray(world.edge_a))
    vias_of: list[list[GraphPath]] = []
    for w in work:
        _deadline(st.stop, w, "seeding")
        vias = w.graph.via_paths(w.gi, w.gj, slack=st.vgraph.via_slack, max_paths=st.vgraph.via_paths)
        w.graph_path = vias[0] if vias else None
        vias_of.append(vias)
    flat = [v for vias in vias_of for v in vias]
    seqs = iter(seed_sequences(world, None, flat))
    items: list[tuple[PairProblem, np.ndarray]] = []
    owners: list[_PairWork] = []
    all_ids = np.arange(n_edges)
    for w, vias in zip(work, vias_of):
        got = [next(seqs)[0] for _ in vias]
        if w.graph_path is None:
            continue
        w.sums = ellipse_sums(world, w.p, w.q)
        ok = w.sums <= w.graph_path.length * (1 + 1e-9) + world.tol
        seen: set[bytes] = set()
        whole = PairProblem(world, w.p, w.q, all_ids, np.zeros(n_edges))
        for e in got:
            sq = np.ascontiguousarray(e[ok[e]], dtype=np.int64)
            key = sq.tobytes()
            if len(sq) and key not in seen:
                seen.add(key)
                w.seqs.append(sq)
                items.append((whole, sq))
                owners.append(w)
    # compensated in chunks, so that a deadline is noticed between them; a seed whose path
    # cuts an obstacle is repaired (repair_orders)
    for c0 in range(0, len(items), 2048):
        _deadline(st.stop, owners[c0], "seeding")
        part = items[c0:c0 + 2048]
        lens, coll, ts = st.loose.evaluate_orders(part)
        bad = [r for r in range(len(lens)) if coll[r] != 0] if st.avoid.repair_rounds else []
        fixed = repair_orders(world, st.loose, np.array([owners[c0 + r].p for r in bad]).reshape(-1, 3),
                              np.array([owners[c0 + r].q for r in bad]).reshape(-1, 3),
                              [part[r][1] for r in bad], [ts[r] for r in bad], st.avoid.repair_rounds)
        found = {r: f for r, f in zip(bad, fixed) if f is not None}
        for r in range(len(lens)):
            w = owners[c0 + r]
            cand = (float(lens[r]), part[r][1], ts[r]) if coll[r] == 0 else found.get(r)
            if cand is not None and (w.explicit is None or cand[0] < w.explicit[0]):
                if coll[r] != 0:
                    w.seqs.append(cand[1])          # the repaired sequence seeds the MGA too
                w.explicit = cand


def _candidates(st: _Stages, work: list[_PairWork]) -> None:
    """2. Candidates: the edges inside the ellipsoid of the best bound (foci: the two
    points), the decoding guide (best seed, else graph path, else the segment) and the
    seed chromosomes."""
    world = st.world
    n_edges = len(np.asarray(world.edge_a))
    ea_all = np.asarray(world.edge_a, dtype=float)
    eb_all = np.asarray(world.edge_b, dtype=float)
    for w in work:
        _deadline(st.stop, w, "candidate edges")
        bound = np.inf
        if w.graph_path is not None:
            bound = w.graph_path.length
        if w.explicit is not None:
            bound = min(bound, w.explicit[0])
        if not st.mga.prune_ellipsoid:
            w.cand = np.arange(n_edges)
        elif w.sums is not None and np.isfinite(bound):
            w.cand = np.flatnonzero(w.sums <= bound * (1 + 1e-9) + world.tol)    # as ellipsoid_candidates
        else:
            w.cand = ellipsoid_candidates(world, w.p, w.q, bound)
        pos = np.full(n_edges, -1, dtype=np.int64)
        pos[w.cand] = np.arange(len(w.cand))
        if w.explicit is not None:
            tmp = PairProblem(world, w.p, w.q, w.explicit[1], np.zeros(len(w.explicit[1])))
            guide = tmp.points(np.arange(len(w.explicit[1])), w.explicit[2])
        elif w.graph_path is not None:
            guide = w.graph_path.points
        else:
            guide = np.vstack([w.p, w.q])
        keys = guide_keys(guide, ea_all[w.cand], eb_all[w.cand]) if len(w.cand) else np.zeros(0)
        w.problem = PairProblem(world, w.p, w.q, w.cand, keys)
        ranked = sorted(w.seqs, key=lambda sq: 0 if w.explicit is not None and sq is w.explicit[1] else 1)
        for sq in ranked[: max(1, st.mga.population // 4)]:
            if np.all(pos[sq] >= 0):
                sb = np.zeros(len(w.cand), dtype=bool)
                sb[pos[sq]] = True
                w.seed_bits.append(sb)


def _select_edges(st: _Stages, work: list[_PairWork], traces: dict[tuple[int, int], list] | None,
                  chunk_pairs: int) -> None:
    """3. The edge selector: the MGA over every leg in lockstep (first generation seeded),
    or the exhaustive search; sets each leg's best chromosome."""
    world = st.world
    if st.avoid.method == "exhaustive":
        for w in work:
            _deadline(st.stop, w, "exhaustive search")
            pe = PathEvaluator(world, w.p, w.q, w.cand, w.problem.keys, st.loose.rca_tol, st.loose.rca_max_iter,
                               st.loose.accelerate)
            w.bits, _ = exhaustive_search(pe, st.avoid.exhaustive_max_edges)
            w.problem = pe
        return
    mga = ModifiedGA(st.loose, st.mga)
    for c0 in range(0, len(work), chunk_pairs):
        part = work[c0:c0 + chunk_pairs]
        _deadline(st.stop, part[0], "MGA")
        trs = [traces.get((w.i, w.j)) if traces else None for w in part]
        labels = [edge_labels(world, w.cand) if tr is not None else None for w, tr in zip(part, trs)]
        rngs = [leg_rng(st.mga.seed, w.p, w.q) for w in part]
        res = mga.run([w.problem for w in part], rngs, seeds=[w.seed_bits for w in part], traces=trs,
                      labels=labels, stop=st.stop)
        for w, r in zip(part, res):
            w.bits, w.generations, w.found_generation = (r.bits if r.feasible else None), r.generations, \
                r.found_generation


def _final(st: _Stages, work: list[_PairWork]) -> None:
    """4. Final tight compensation of each leg's best chromosome and best seed; the MGA's
    answer is kept unless the seed is strictly shorter."""
    if not work:
        return
    _deadline(st.stop, work[-1], "final compensation")
    method = st.avoid.method
    items: list[tuple[PairProblem, np.ndarray]] = []
    own: list[tuple[_PairWork, str]] = []
    for w in work:
        if w.bits is not None and w.bits.any():
            items.append((w.problem, w.problem.decode(w.bits)))
            own.append((w, method))
            if st.tight.decoding == "best" and method == "mga":    # the chromosome's other decoding
                alt = w.problem.decode_insertion(w.bits)
                if not np.array_equal(alt, items[-1][1]):
                    items.append((w.problem, alt))
                    own.append((w, method))
        if w.explicit is not None:
            whole = PairProblem(st.world, w.p, w.q, w.explicit[1], np.zeros(len(w.explicit[1])))
            items.append((whole, np.arange(len(w.explicit[1]))))
            own.append((w, "seed"))
    lens, coll, _, paths = st.tight.evaluate_paths(items)
    for r, (w, how) in enumerate(own):
        if coll[r] != 0 or not np.isfinite(lens[r]):
            continue
        pr, order = items[r]
        if w.best is None or lens[r] < w.best[0] * (1 - 1e-12):
            w.best = (float(lens[r]), paths[r], tuple(int(g) for g in pr.cand_ids[order]), how)


def _descent(st: _Stages, work: list[_PairWork]) -> None:
    """5. Where nothing beat the graph path itself: a feasible descent from it."""
    lag = [w for w in work if w.graph_path is not None
           and (w.best[0] if w.best is not None else np.inf) > w.graph_path.length * (1 - 1e-9)]
    if not lag:
        return
    _deadline(st.stop, lag[0], "feasible descent")
    got = seed_sequences(st.world, None, [w.graph_path for w in lag])
    keep = [k for k, (sq, _) in enumerate(got) if len(sq)]
    fd = feasible_descent(st.world, np.array([lag[k].p for k in keep]), np.array([lag[k].q for k in keep]),
                          [got[k][0] for k in keep], [got[k][1] for k in keep], tol=st.tight.rca_tol)
    for k, r in zip(keep, fd):
        w = lag[k]
        if r is not None and r[0] < w.graph_path.length and r[0] < (w.best[0] if w.best is not None else np.inf):
            w.best = (r[0], r[1], tuple(int(e) for e in got[k][0]), "descent")


def _certify(st: _Stages, work: list[_PairWork]) -> None:
    """6. (``pairwise.certify``) Every leg's certified lower bound (:func:`.certificate.certify`);
    where the bound's own route, compensated (and repaired), is collision-free and shorter,
    it becomes the leg (method ``certified``): the bound holds for every path."""
    cfg = st.avoid
    for w in work:
        if w.best is None or not np.isfinite(w.best[0]):
            continue
        _deadline(st.stop, w, "certificate")
        if w.sums is None:
            w.sums = ellipse_sums(st.world, w.p, w.q)
        c = certify(st.world, w.p, w.q, w.best[0], w.sums, gap=cfg.certify_gap, rounds=cfg.certify_rounds,
                    samples=st.vgraph.samples_per_edge, stop=st.stop)
        w.lower_bound = c.lower_bound if np.isfinite(c.lower_bound) else None   # no round within its links
        if c.route is None:
            continue
        pts, edge, t, vertex = c.route
        gp = GraphPath(nodes=np.arange(len(pts)), points=pts, length=float(np.linalg.norm(np.diff(pts, axis=0),
                                                                                          axis=1).sum()),
                       edge=edge, t=t, vertex=vertex)
        seq, tg = seed_sequences(st.world, None, [gp])[0]
        if not len(seq):
            continue
        pr = PairProblem(st.world, w.p, w.q, seq, np.zeros(len(seq)))
        lens, coll, ts = st.tight.evaluate_orders([(pr, np.arange(len(seq)))])
        got = (float(lens[0]), seq, ts[0]) if coll[0] == 0 else repair_orders(
            st.world, st.tight, w.p[None], w.q[None], [seq], [ts[0]], max(cfg.repair_rounds, 1))[0]
        if got is not None and got[0] < w.best[0] * (1 - 1e-12):
            pr = PairProblem(st.world, w.p, w.q, got[1], np.zeros(len(got[1])))
            lens, coll, _, paths = st.tight.evaluate_paths([(pr, np.arange(len(got[1])))])
            if coll[0] == 0 and lens[0] < w.best[0] * (1 - 1e-12):
                w.best = (float(lens[0]), paths[0], tuple(int(g) for g in got[1]), "certified")


def _checked_answers(st: _Stages, work: list[_PairWork]) -> None:
    """Every answer's polyline tested once more, all in one call: one the world's test
    finds blocked (it never should: each was tested as it was made) gives way to the
    graph path, which is collision-free link by link."""
    have = [w for w in work if w.best is not None and w.best[1] is not None]
    if not have:
        return
    P0 = np.vstack([w.best[1][:-1] for w in have])
    P1 = np.vstack([w.best[1][1:] for w in have])
    own = np.repeat(np.arange(len(have)), [len(w.best[1]) - 1 for w in have])
    bad = np.bincount(own[st.world.segments_blocked(P0, P1)], minlength=len(have)) > 0
    for w in np.asarray(have, dtype=object)[bad]:
        w.best = None


def bent_paths(world: World, points: np.ndarray, pairs: list[tuple[int, int]], params: Params,
               graph: VisibilityGraph | None = None, traces: dict[tuple[int, int], list] | None = None,
               stop: Termination = NEVER, scale: float | None = None,
               chunk_pairs: int = 96, graphs: dict[tuple[int, int], VisibilityGraph] | None = None
               ) -> dict[tuple[int, int], PairPath]:
    """MGA + RCA paths for blocked pairs: one pipeline per leg, every stage batched across
    the legs (``graph``: the seeding graph with ``points`` connected, or None; ``graphs``:
    instead, each leg's own graph, its two points as the graph's points 0 and 1).

    1. seeds (:func:`_seeds`) -> 2. candidate edges (:func:`_candidates`) -> 3. the MGA
    (:func:`_select_edges`) -> 4. final RCA (:func:`_final`) -> 5. feasible descent from
    the graph path where nothing beat it (:func:`_descent`). The answer is never worse
    than the best seed or the graph path itself (both collision-free).
    """
    t_start = time.monotonic()
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    scale = scale if scale is not None else _scene_scale(world, pts)
    mga, rca = params.config(MGAConfig), params.config(RCAConfig)
    seeded = mga.seed_from_vgraph and (graph is not None or bool(graphs))
    st = _Stages(world, graph if seeded else None, params,
                 BatchEvaluator(world, max(rca.tolerance, 1e-7) * scale, rca.max_iterations, rca.accelerate,
                                decoding=mga.decoding),
                 BatchEvaluator(world, rca.tolerance * scale, max(rca.max_iterations, 10000), rca.accelerate,
                                decoding=mga.decoding), stop,
                 mga, params.config(VGraphConfig), params.config(AvoidanceConfig))
    work = [_PairWork(i, j, pts[i], pts[j]) for i, j in pairs]
    for w in work:
        if graphs:
            w.graph = graphs[(w.i, w.j)]
        else:
            w.graph, w.gi, w.gj = graph, w.i, w.j
    if seeded:
        _seeds(st, work)
    _candidates(st, work)
    _select_edges(st, work, traces, chunk_pairs)
    _final(st, work)
    if seeded:
        _descent(st, work)
    if st.avoid.certify:
        _certify(st, work)
    _checked_answers(st, work)
    out: dict[tuple[int, int], PairPath] = {}
    elapsed = (time.monotonic() - t_start) / max(len(work), 1)
    for w in work:
        length, pts_w, edges, how = w.best if w.best is not None else (np.inf, None, (), "unreachable")
        if w.graph_path is not None and w.graph_path.length < length:
            # the graph path itself is collision-free: never answer worse than it
            length, pts_w, edges, how = w.graph_path.length, w.graph_path.points.copy(), (), "vgraph"
        out[(w.i, w.j)] = PairPath(w.i, w.j, float(length), pts_w, edges=edges, method=how,
                                   candidates=len(w.cand), generations=w.generations,
                                   found_generation=w.found_generation,
                                   evaluations=w.problem.evaluations if w.problem is not None else 0,
                                   graph_length=None if w.graph_path is None else w.graph_path.length,
                                   time_s=elapsed,
                                   lower_bound=None if w.lower_bound is None else min(w.lower_bound, float(length)))
    return out


def graph_samples(world: World, params: Params) -> int:
    """Interior samples per edge for the seeding graph: ``vgraph.samples_per_edge``, lowered
    (down to 0, vertices only) while the graph would have more than ``vgraph.max_nodes``
    obstacle nodes, since its visibility test grows with the square of the node count."""
    vg = params.config(VGraphConfig)
    k = vg.samples_per_edge
    n_v = int(np.count_nonzero(np.asarray(world.vertex_free)))
    n_e = len(np.asarray(world.edge_a))
    while k > 0 and n_v + k * n_e > vg.max_nodes:
        k -= 1
    return k


def leg_rng(seed: int, p: np.ndarray, q: np.ndarray) -> np.random.Generator:
    """The MGA's random generator of the leg from ``p`` to ``q``: seeded by ``mga.seed`` and
    the two points' coordinates, so that a leg's answer does not depend on the indices the
    points have in a plan, nor on the other legs of its batch."""
    words = np.frombuffer(np.ascontiguousarray(np.r_[p, q], dtype=np.float64).tobytes(), dtype=np.uint32)
    return np.random.default_rng([int(seed), *(int(x) for x in words)])


def _scene_scale(world: World, points: np.ndarray) -> float:
    pts = np.vstack([np.asarray(points, float).reshape(-1, 3), np.asarray(world.vertex_points, float).reshape(-1, 3)])
    return float(max(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)), 1e-9))



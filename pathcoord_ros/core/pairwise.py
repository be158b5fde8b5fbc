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

import numpy as np

from .errors import BudgetExceeded
from .mga import MGAConfig, ModifiedGA, PathEvaluator, guide_keys
from .params import Params
from .rca import rca_batch
from .vgraph import GraphPath, VisibilityGraph
from .world import World


@dataclass
class PairPath:
    """The shortest path found between points ``i`` and ``j``."""

    i: int
    j: int
    length: float                  # inf when no path exists
    points: np.ndarray | None      # (k, 3) from point i to point j
    edges: tuple[int, ...] = ()    # global obstacle-edge ids the path bends on, in order
    method: str = "straight"       # straight | mga | exhaustive | seed | vgraph | unreachable
    candidates: int = 0            # chromosome length (candidate edges after pruning)
    generations: int = 0
    found_generation: int = 0
    evaluations: int = 0
    graph_length: float | None = None   # the seeding visibility-graph path's length
    time_s: float = 0.0


@dataclass
class PairwiseResult:
    """All pairwise paths of one plan."""

    lengths: np.ndarray                                   # (m, m), inf where no path
    paths: dict[tuple[int, int], np.ndarray]              # i < j: points from i to j
    info: dict[tuple[int, int], PairPath]
    stats: dict = field(default_factory=dict)


def edge_labels(world: World, ids: np.ndarray) -> list[str]:
    """Human-readable labels ``obstacle:e<k>`` (k 1-based within the obstacle)."""
    owner = np.asarray(world.edge_owner)
    first = {}
    for g, o in enumerate(owner):
        first.setdefault(int(o), g)
    names = [getattr(ob, "name", str(k)) for k, ob in enumerate(world.obstacles)]
    return [f"{names[int(owner[g])]}:e{int(g) - first[int(owner[g])] + 1}" for g in ids]


def ellipsoid_candidates(world: World, p: np.ndarray, q: np.ndarray, bound: float) -> np.ndarray:
    """Edges that can lie on a path from p to q no longer than ``bound``.

    An edge is kept when min over its points x of |p x| + |x q| <= bound, i.e. it meets
    the ellipsoid with foci p and q; that minimum is exactly a one-node RCA.
    """
    ea = np.asarray(world.edge_a, dtype=float)
    eb = np.asarray(world.edge_b, dtype=float)
    if not np.isfinite(bound) or len(ea) == 0:
        return np.arange(len(ea))
    res = rca_batch(p, q, ea[:, None, :], eb[:, None, :], None, tol=1e-9 * max(bound, 1e-9),
                    max_iterations=4, accelerate=False)
    return np.flatnonzero(res.lengths <= bound * (1 + 1e-9) + world.tol)


def seed_edges(world: World, graph: VisibilityGraph, gp: GraphPath) -> list[int]:
    """The obstacle edges a graph path bends on, in order (a vertex picks one incident edge).

    At a vertex v the path could slide along any incident edge; it is taken along the
    edge d that shortens it fastest: the derivative of |v - prev| + |next - v| along d
    is d . (a - b), with a, b the unit directions in and out, so the most negative wins.
    """
    out: list[int] = []
    ev = np.asarray(world.edge_vertex_ids)
    ea = np.asarray(world.edge_a, dtype=float)
    eb = np.asarray(world.edge_b, dtype=float)
    pts = gp.points
    for k in range(1, len(gp.nodes) - 1):
        node = int(gp.nodes[k])
        e = int(graph.node_edge[node])
        if e < 0:
            v = int(graph.node_vertex[node])
            if v < 0:
                continue
            inc = np.asarray(world.vertex_edges[v], dtype=np.int64)
            if len(inc) == 0:
                continue
            a = pts[k] - pts[k - 1]
            b = pts[k + 1] - pts[k]
            a = a / max(np.linalg.norm(a), 1e-300)
            b = b / max(np.linalg.norm(b), 1e-300)
            # direction of each incident edge pointing away from the vertex
            away = np.where((ev[inc, 0] == v)[:, None], eb[inc] - ea[inc], ea[inc] - eb[inc])
            away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-300)
            e = int(inc[np.argmin(away @ (a - b))])
        if not out or out[-1] != e:
            out.append(e)
    return out


def _polyline_length(pts: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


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


def shortest_path(world: World, points: np.ndarray, i: int, j: int, params: Params,
                  graph: VisibilityGraph | None = None, trace: list | None = None,
                  deadline: float | None = None, scale: float | None = None) -> PairPath:
    """The shortest collision-free path from ``points[i]`` to ``points[j]`` (MGA + RCA)."""
    t_start = time.monotonic()
    p = np.asarray(points[i], dtype=float)
    q = np.asarray(points[j], dtype=float)
    if not bool(world.segments_blocked(p[None], q[None])[0]):
        return PairPath(i, j, float(np.linalg.norm(q - p)), np.vstack([p, q]), method="straight",
                        time_s=time.monotonic() - t_start)
    scale = scale if scale is not None else _scene_scale(world, points)
    seeded = params["mga.seed_from_vgraph"]
    vias: list[GraphPath] = []
    if seeded:
        if graph is None:
            graph = VisibilityGraph(world, points, params["vgraph.samples_per_edge"], deadline=deadline)
        vias = graph.via_paths(i, j, slack=params["vgraph.via_slack"], max_paths=params["vgraph.via_paths"])
    gp = vias[0] if vias else None
    bound = gp.length if gp is not None else np.inf
    if params["mga.prune_ellipsoid"] and np.isfinite(bound):
        cand = ellipsoid_candidates(world, p, q, bound)
    else:
        cand = np.arange(len(np.asarray(world.edge_a)))
    loose_tol = max(params["rca.tolerance"], 1e-7) * scale
    pos = {int(g): k for k, g in enumerate(cand)}
    # The seeds: every via path's edge sequence (edges outside the ellipsoid cannot be on
    # a path shorter than the bound, so they are dropped), compensated by RCA in one batch.
    seqs: list[np.ndarray] = []
    seen: set[tuple[int, ...]] = set()
    for v in vias:
        sq = tuple(pos[e] for e in seed_edges(world, graph, v) if e in pos)
        if sq and sq not in seen:
            seen.add(sq)
            seqs.append(np.asarray(sq, dtype=np.int64))
    guide = np.vstack([p, q])
    explicit: tuple[float, np.ndarray, np.ndarray] | None = None
    seed_order: list[np.ndarray] = []
    if seqs:
        probe = PathEvaluator(world, p, q, cand, np.zeros(len(cand)), rca_tol=loose_tol,
                              rca_max_iter=params["rca.max_iterations"], accelerate=params["rca.accelerate"])
        lens, coll, ts = probe.evaluate_orders(seqs)
        rank = np.lexsort((lens, coll > 0))
        seed_order = [seqs[r] for r in rank if coll[r] == 0] or [seqs[r] for r in rank]
        r0 = int(rank[0])
        if coll[r0] == 0:
            explicit = (float(lens[r0]), seqs[r0], ts[r0])
            guide = probe.points(seqs[r0], ts[r0])
        elif gp is not None:
            guide = gp.points
    ea = np.asarray(world.edge_a, dtype=float)[cand]
    eb = np.asarray(world.edge_b, dtype=float)[cand]
    keys = guide_keys(guide, ea, eb) if len(cand) else np.zeros(0)
    seed_bits: list[np.ndarray] = []
    for sq in seed_order[: max(1, params["mga.population"] // 4)]:
        sb = np.zeros(len(cand), dtype=bool)
        sb[sq] = True
        seed_bits.append(sb)
    evaluator = PathEvaluator(world, p, q, cand, keys, rca_tol=loose_tol,
                              rca_max_iter=params["rca.max_iterations"], accelerate=params["rca.accelerate"])
    method = params["pairwise.method"]
    gens = found = 0
    if len(cand) == 0:
        bits, feasible = np.zeros(0, dtype=bool), False
    elif method == "exhaustive":
        bits, feasible = exhaustive_search(evaluator, params["pairwise.exhaustive_max_edges"])
    else:
        cfg = MGAConfig(population=params["mga.population"], generations=params["mga.generations"],
                        crossover_probability=params["mga.crossover_probability"],
                        mutation_probability=params["mga.mutation_probability"],
                        elitism=params["mga.elitism"], d_fitness=params["mga.d_fitness"],
                        local_search=params["mga.local_search"],
                        initial_density=params["mga.initial_density"])
        rng = np.random.default_rng([params["mga.seed"], i, j])
        labels = edge_labels(world, cand) if trace is not None else None
        res = ModifiedGA(evaluator, cfg, rng, labels=labels).run(seeds=seed_bits, trace=trace,
                                                                deadline=deadline)
        bits, feasible, gens, found = res.bits, res.feasible, res.generations, res.found_generation
    length, pts, edges = np.inf, None, ()
    if feasible:
        # final compensation to the tight tolerance on the chosen edge sequence
        tight = PathEvaluator(world, p, q, cand, keys, rca_tol=params["rca.tolerance"] * scale,
                              rca_max_iter=max(params["rca.max_iterations"], 10000),
                              accelerate=params["rca.accelerate"])
        ev = tight.evaluate(bits[None])
        if ev.collisions[0] == 0:
            length, pts = float(ev.length[0]), tight.points(ev.order[0], ev.t[0])
        else:
            ev = evaluator.evaluate(bits[None])
            length, pts = float(ev.length[0]), evaluator.points(ev.order[0], ev.t[0])
        edges = tuple(int(g) for g in cand[ev.order[0]])
    if explicit is not None and explicit[0] < length * (1 - 1e-12):
        # a seed in its own order beat what the decoding reached: polish and take it
        tight = PathEvaluator(world, p, q, cand, keys, rca_tol=params["rca.tolerance"] * scale,
                              rca_max_iter=max(params["rca.max_iterations"], 10000),
                              accelerate=params["rca.accelerate"])
        lens, coll, ts = tight.evaluate_orders([explicit[1]])
        if coll[0] == 0 and lens[0] < length:
            length, pts = float(lens[0]), tight.points(explicit[1], ts[0])
            edges = tuple(int(g) for g in cand[explicit[1]])
            method = "seed"
    if gp is not None and gp.length < length:
        # the graph path itself is feasible: never answer worse than it
        length, pts, edges, method = gp.length, gp.points.copy(), (), "vgraph"
    if pts is None:
        method = "unreachable"
    return PairPath(i, j, float(length), pts, edges=edges, method=method, candidates=len(cand),
                    generations=gens, found_generation=found, evaluations=evaluator.evaluations,
                    graph_length=None if gp is None else gp.length, time_s=time.monotonic() - t_start)


def _scene_scale(world: World, points: np.ndarray) -> float:
    pts = np.vstack([np.asarray(points, float).reshape(-1, 3), np.asarray(world.vertex_points, float).reshape(-1, 3)])
    return float(max(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)), 1e-9))


def all_pairs(world: World, points: np.ndarray, params: Params, deadline: float | None = None,
              trace: dict[tuple[int, int], list] | None = None) -> PairwiseResult:
    """Shortest collision-free paths between every pair of ``points`` (m, 3)."""
    t0 = time.monotonic()
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    m = len(pts)
    lengths = np.zeros((m, m))
    paths: dict[tuple[int, int], np.ndarray] = {}
    info: dict[tuple[int, int], PairPath] = {}
    iu, ju = np.triu_indices(m, k=1)
    blocked = world.segments_blocked(pts[iu], pts[ju]) if len(iu) else np.zeros(0, bool)
    timing = {"visibility": time.monotonic() - t0}
    for a, b in zip(iu[~blocked], ju[~blocked]):
        d = float(np.linalg.norm(pts[b] - pts[a]))
        lengths[a, b] = lengths[b, a] = d
        paths[(int(a), int(b))] = np.vstack([pts[a], pts[b]])
        info[(int(a), int(b))] = PairPath(int(a), int(b), d, paths[(int(a), int(b))])
    graph = None
    if blocked.any() and params["mga.seed_from_vgraph"]:
        t1 = time.monotonic()
        graph = VisibilityGraph(world, pts, params["vgraph.samples_per_edge"], deadline=deadline)
        graph.solve()
        timing["vgraph"] = time.monotonic() - t1
    scale = _scene_scale(world, pts)
    t1 = time.monotonic()
    for a, b in zip(iu[blocked], ju[blocked]):
        if deadline is not None and time.monotonic() > deadline:
            raise BudgetExceeded(f"time budget exceeded while planning the path between points {a} and {b}")
        tr = None
        if trace is not None and (int(a), int(b)) in trace:
            tr = trace[(int(a), int(b))]
        pp = shortest_path(world, pts, int(a), int(b), params, graph=graph, trace=tr, deadline=deadline,
                           scale=scale)
        lengths[a, b] = lengths[b, a] = pp.length
        info[(int(a), int(b))] = pp
        if pp.points is not None:
            paths[(int(a), int(b))] = pp.points
    timing["mga_rca"] = time.monotonic() - t1
    methods = [p.method for p in info.values()]
    stats = {
        "pairs": len(info),
        "straight": methods.count("straight"),
        "bent": sum(1 for x in methods if x in ("mga", "exhaustive", "vgraph", "seed")),
        "vgraph_fallback": methods.count("vgraph"),
        "unreachable": methods.count("unreachable"),
        "evaluations": int(sum(p.evaluations for p in info.values())),
        "max_candidates": int(max([p.candidates for p in info.values()] + [0])),
        "graph_links": 0 if graph is None else int(graph.n_links),
        "timing": timing,
    }
    return PairwiseResult(lengths=lengths, paths=paths, info=info, stats=stats)

"""One leg: the shortest collision-free path between two points of a prepared scene.

A *leg* is what the paper's obstacle-avoidance strategy produces for one pair of goals:
the straight segment when one sees the other, otherwise the path over obstacle edges
selected by the MGA and placed by the RCA (:mod:`.pairwise`). Planning a leg is a pure
function of three things:

- the scene **prepared once** (:class:`PreparedScene`: the grown obstacles and what is
  derived from them, above all the obstacle part of the seeding visibility graph), built
  by :func:`prepare_scene` per obstacle set and robot radius;
- the two points;
- the parameters.

:func:`plan_leg` plans one leg; :func:`plan_legs` plans many legs over one point set,
batched for speed, with the same answer per leg (the MGA's random generator is seeded
from the two points, not from their indices, and each leg's seeding graph is its own,
below), planned alone or among others. Everything that decides *which* legs to
plan — all pairs, the lazy tour search, worker pools, a cluster executor, the leg cache
of a replanning node — is a layer around these two functions and never reaches inside
them. :func:`leg_params_key` names the parameters a leg depends on, so that a cache can
tell when a stored leg is still valid. :func:`close_legs` makes computed legs a metric
(no leg longer than the path through another point).

Seeding graph, per leg: every blocked leg gets a graph over the scene's edge nodes inside
its own ellipsoid (bounded first by a vertices-only graph near the leg), linked where a
path within the leg's bound can use the link (:func:`.vgraph.leg_graph`). The link tests
are shared by the legs of a scene: a pair memo remembers every answer, and once the legs
a call is about to plan would spend longer looking at their node pairs than testing the
pairs the memo does not know yet, the scene's whole link table is built and the legs read
their links from it (the same links, so the same leg, either way).
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..base.params import Params
from ..base.progress import Reporter
from ..base.termination import NEVER, Termination
from ..world.clearance import ExactPieces
from ..world.geometry import ConvexPolyhedron
from ..world.world import World, forget_grown_worlds, grown_world
from .avoidance import AvoidanceConfig, PairPath, bent_paths, ellipse_sums
from .mga import MGAConfig
from .vgraph import ObstacleGraph, SceneNodes, VGraphConfig, VisibilityGraph, leg_graph

#: Parameter groups a leg depends on (the rest — TSP, node, budget — do not change a leg).
LEG_PARAM_PREFIXES = ("robot_radius", "mga.", "rca.", "vgraph.", "pairwise.")


class PreparedScene:
    """The obstacles of one plan, prepared once and queried per leg.

    ``world``: the grown obstacles stacked for batched segment tests (:class:`.World`);
    ``key``: a content hash of the grown obstacles (their vertices, in order) and the
    world's tolerance — equal keys mean equal legs for equal points and parameters;
    ``scale``: the size of the obstacles' bounding box, the unit of the relative
    tolerances (so that a leg does not depend on which other points share its plan).

    :meth:`nodes`: every obstacle node a leg's seeding graph can use, with the memo of the
    link tests made so far (:class:`.vgraph.SceneNodes`), built once per sampling in
    O(edges). Thread-safe: concurrent callers wait for one build.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        h = hashlib.sha256()
        h.update(np.float64(world.tol).tobytes())
        for o in world.obstacles:
            h.update(o.name.encode())
            h.update(np.ascontiguousarray(o.vertices, dtype=np.float64).tobytes())
        self.key = h.hexdigest()
        v = np.asarray(world.vertex_points, float).reshape(-1, 3)
        self.scale = float(max(np.linalg.norm(v.max(axis=0) - v.min(axis=0)), 1e-9)) if len(v) else 1.0
        self._nodes: dict[tuple[int, float], SceneNodes] = {}
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"PreparedScene({len(self.world.obstacles)} obstacles, key={self.key[:12]})"

    def _nodes_key(self, params: Params) -> tuple[int, float]:
        vg = params.config(VGraphConfig)
        return vg.samples_per_edge, vg.min_spacing * self.scale

    def nodes(self, params: Params) -> SceneNodes:
        """The scene's nodes at the ``vgraph.*`` sampling (and their link memo), built on
        first use."""
        key = self._nodes_key(params)
        with self._lock:
            sn = self._nodes.get(key)
            if sn is None:
                sn = self._nodes[key] = SceneNodes(self.world, key[0], min_spacing=key[1])
            return sn

    def built_nodes(self, params: Params) -> SceneNodes | None:
        """The scene's nodes at these parameters' sampling if they are built, else None."""
        return self._nodes.get(self._nodes_key(params))


def prepare_scene(obstacles: World | Sequence[ConvexPolyhedron], robot_radius: float = 0.0) -> PreparedScene:
    """Prepare a scene once: ``obstacles`` are the ORIGINAL shapes (grown here by
    ``robot_radius``) or an already built :class:`.World` of grown ones.

    The prepared scene is derived from its World once (:meth:`.World.derive`), and worlds
    of original shapes are shared by content (:func:`.world.grown_world`), so that repeated
    queries on one obstacle set (the node's ``plan_path``, a replanning loop) pay for the
    seeding graph once."""
    world = obstacles if isinstance(obstacles, World) else grown_world(obstacles, robot_radius)
    return world.derive("prepared_scene", PreparedScene)


def clear_prepared(keep: Sequence[PreparedScene] = ()) -> None:
    """Forget the prepared scenes of worlds kept by content but those in ``keep``
    (:func:`.world.forget_grown_worlds`)."""
    forget_grown_worlds([ps.world for ps in keep])


def leg_params_key(params: Params) -> str:
    """A hash of the parameter values a leg depends on (see ``LEG_PARAM_PREFIXES``)."""
    items = sorted((k, repr(params[k])) for k in params if k.startswith(LEG_PARAM_PREFIXES))
    return hashlib.sha256(repr(items).encode()).hexdigest()


def plan_leg(prepared: PreparedScene, p: np.ndarray, q: np.ndarray, params: Params,
             stop: Termination = NEVER) -> PairPath:
    """The shortest collision-free path from ``p`` to ``q`` (``PairPath`` with i=0, j=1;
    ``length`` inf and ``points`` None when none exists). Raises
    :class:`~.errors.BudgetExceeded` past ``deadline`` (a ``time.monotonic()`` value)."""
    pts = np.vstack([np.asarray(p, float).reshape(3), np.asarray(q, float).reshape(3)])
    return plan_legs(prepared, pts, [(0, 1)], params, stop=stop)[(0, 1)]


def plan_legs(prepared: PreparedScene, points: np.ndarray, pairs: Sequence[tuple[int, int]], params: Params,
              stop: Termination = NEVER, reporter: Reporter | None = None,
              traces: dict[tuple[int, int], list] | None = None,
              chunk: int = 48) -> dict[tuple[int, int], PairPath]:
    """The legs ``pairs`` (``(i, j)`` indices into ``points`` (m, 3), i != j) of one point
    set, batched; the answer for each pair is keyed as given.

    Visible pairs are straight segments; the blocked ones go to the MGA + RCA in chunks of
    ``chunk`` pairs, and ``reporter`` (if any) hears ``legs`` progress after every chunk
    (it may raise :class:`~.errors.PlanCanceled`). ``traces`` maps pairs to lists that
    receive the MGA's generations (``pathcoord plan --trace-mga``)."""
    world = prepared.world
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pairs = [(int(i), int(j)) for i, j in pairs]
    out: dict[tuple[int, int], PairPath] = {}
    if not pairs:
        return out
    done0 = reporter.legs_done if reporter is not None else 0
    a = np.array([i for i, _ in pairs])
    b = np.array([j for _, j in pairs])
    blocked = world.segments_blocked(pts[a], pts[b])
    for (i, j), blk in zip(pairs, blocked):
        if not blk:
            out[(i, j)] = PairPath(i, j, float(np.linalg.norm(pts[j] - pts[i])), np.vstack([pts[i], pts[j]]))
    if reporter is not None:
        reporter("legs", legs_done=done0 + len(out))
    bent = list(dict.fromkeys(pr for pr, blk in zip(pairs, blocked) if blk))
    if not bent:
        return out
    stop.check(f"before planning the path between points {bent[0][0]} and {bent[0][1]}")
    seeded = params.config(MGAConfig).seed_from_vgraph
    vg = params.config(VGraphConfig)
    for k in range(0, len(bent), chunk):
        part = bent[k:k + chunk]
        graphs: dict[tuple[int, int], VisibilityGraph] = {}
        if seeded:
            # every leg its own graph, over the scene's nodes inside its ellipsoid
            sn = prepared.nodes(params)
            for x, (i, j) in enumerate(part):
                stop.check(f"while building the seeding graph of the path between points {i} and {j}")
                graphs[(i, j)], _ = leg_graph(sn, pts[i], pts[j], ellipse_sums(world, pts[i], pts[j]),
                                              vg.via_slack, vg.max_nodes, stop, upcoming=len(bent) - k - x)
        res = bent_paths(world, pts, part, params, stop=stop, scale=prepared.scale, traces=traces,
                         graphs=graphs or None)
        _tighten(world, res, params)
        out.update(res)
        if reporter is not None:
            reporter("legs", legs_done=done0 + len(out))
    return out


def _exact_pieces(world: World) -> ExactPieces:
    return ExactPieces(world.originals or [], world.radius)


def _tighten(world: World, legs: dict[tuple[int, int], PairPath], params: Params) -> None:
    """With a robot radius, each bent leg tightened in place against the TRUE rounded
    obstacles (:mod:`.world.clearance`: exact clearance >= the radius, no corner bevel's
    detour); ``pairwise.exact_clearance: false`` keeps the legs of the grown world."""
    if world.originals is None or world.radius <= 0 or not params.config(AvoidanceConfig).exact_clearance:
        return
    exact = world.derive("exact_pieces", _exact_pieces)
    for pp in legs.values():
        if pp.points is None or len(pp.points) < 3 or not np.isfinite(pp.length):
            continue
        t0 = time.perf_counter()
        y = exact.tighten(pp.points, slack=world.tol)
        if y is not None:
            pp.points = y
            pp.length = float(np.linalg.norm(np.diff(y, axis=0), axis=1).sum())
        pp.time_s += time.perf_counter() - t0


def close_legs(points: np.ndarray, legs: dict[tuple[int, int], PairPath]) -> int:
    """Make the computed legs a metric, in place: where the path through other points is
    shorter than a leg (L(i,k) + L(k,j) < L(i,j)), the concatenated path replaces it.

    The concatenation of collision-free legs is collision-free, so the replacement is a
    valid path between the same points (method ``closure``). Only the legs given take
    part (a lazy search closes over the legs it computed); legs are undirected (``(i, j)``
    and ``(j, i)`` are the same leg). Floyd-Warshall over the point set; returns the number
    of legs replaced."""
    m = len(np.asarray(points).reshape(-1, 3))
    if m < 3 or not legs:
        return 0
    D = np.full((m, m), np.inf)
    np.fill_diagonal(D, 0.0)
    for (i, j), pp in legs.items():
        if pp.points is not None and np.isfinite(pp.length) and pp.length < D[i, j]:
            D[i, j] = D[j, i] = pp.length
    orig = D.copy()
    hop = np.tile(np.arange(m), (m, 1))           # hop[i, j]: the next point after i towards j
    for k in range(m):
        via = D[:, k:k + 1] + D[k:k + 1, :]
        better = via < D * (1 - 1e-12)
        if better.any():
            D = np.where(better, via, D)
            hop = np.where(better, hop[:, k:k + 1], hop)
    changed = 0

    def seg(a: int, b: int) -> np.ndarray:
        pp = legs.get((a, b))
        if pp is not None and pp.points is not None and pp.length <= orig[a, b]:
            return pp.points
        return legs[(b, a)].points[::-1]

    for (i, j), pp in list(legs.items()):
        if not (D[i, j] < orig[i, j] * (1 - 1e-12)):
            continue
        chain = [i]
        while chain[-1] != j:
            chain.append(int(hop[chain[-1], j]))
        parts = [seg(a, b) for a, b in zip(chain, chain[1:])]
        path = np.vstack([parts[0]] + [p[1:] for p in parts[1:]])
        legs[(i, j)] = PairPath(i, j, float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()), path,
                                method="closure", candidates=pp.candidates, generations=pp.generations,
                                found_generation=pp.found_generation, evaluations=pp.evaluations,
                                graph_length=pp.graph_length, time_s=pp.time_s)
        changed += 1
    return changed


@dataclass
class PairwiseResult:
    """All pairwise paths of one plan."""

    lengths: np.ndarray                                   # (m, m), inf where no path
    paths: dict[tuple[int, int], np.ndarray]              # i < j: points from i to j
    info: dict[tuple[int, int], PairPath]
    stats: dict = field(default_factory=dict)


def shortest_path(world: World, points: np.ndarray, i: int, j: int, params: Params,
                  graph: VisibilityGraph | None = None, trace: list | None = None,
                  stop: Termination = NEVER, scale: float | None = None) -> PairPath:
    """The shortest collision-free path from ``points[i]`` to ``points[j]`` (MGA + RCA).

    A thin wrapper of :func:`.legs.plan_legs` on the world's prepared scene; ``graph``
    (a connected :class:`.VisibilityGraph` over ``points``) and ``scale`` bypass the
    prepared scene (tests and benches that build their own graph)."""
    p = np.asarray(points[i], dtype=float)
    q = np.asarray(points[j], dtype=float)
    if graph is not None:
        if not bool(world.segments_blocked(p[None], q[None])[0]):
            return PairPath(i, j, float(np.linalg.norm(q - p)), np.vstack([p, q]), method="straight")
        traces = {(i, j): trace} if trace is not None else None
        return bent_paths(world, points, [(i, j)], params, graph=graph, traces=traces, stop=stop,
                          scale=scale)[(i, j)]
    traces = {(i, j): trace} if trace is not None else None
    return plan_legs(prepare_scene(world), points, [(i, j)], params, stop=stop, traces=traces)[(i, j)]


def all_pairs(world: World, points: np.ndarray, params: Params, stop: Termination = NEVER,
              trace: dict[tuple[int, int], list] | None = None) -> PairwiseResult:
    """Shortest collision-free paths between every pair of ``points`` (m, 3): the legs
    (:func:`.legs.plan_legs` on the world's prepared scene), closed to a metric
    (:func:`.legs.close_legs`)."""
    t0 = time.monotonic()
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    m = len(pts)
    prepared = prepare_scene(world)
    pairs = [(int(a), int(b)) for a, b in zip(*np.triu_indices(m, k=1))]
    info = plan_legs(prepared, pts, pairs, params, stop=stop, traces=trace)
    timing = {"legs": time.monotonic() - t0}
    t1 = time.monotonic()
    closed = close_legs(pts, info)
    timing["closure"] = time.monotonic() - t1
    res = summarise(m, info, prepared.built_nodes(params), timing)
    res.stats["closure"] = closed
    return res


def summarise(m: int, info: dict[tuple[int, int], PairPath],
              graph: ObstacleGraph | VisibilityGraph | SceneNodes | None = None,
              timing: dict[str, float] | None = None, lengths: np.ndarray | None = None) -> PairwiseResult:
    """The :class:`PairwiseResult` of the legs ``info`` (keys ``(i, j)``, i < j) over ``m``
    points: the symmetric length matrix (0 on the diagonal, inf where no path exists or
    where a pair was not planned; ``lengths``: the caller's, holding the legs' lengths
    already, kept as it is), the paths, and the statistics the JSON reports."""
    paths: dict[tuple[int, int], np.ndarray] = {}
    if lengths is None:
        lengths = np.full((m, m), np.inf)
        np.fill_diagonal(lengths, 0.0)
        for (a, b), pp in info.items():
            lengths[a, b] = lengths[b, a] = pp.length
    for (a, b), pp in info.items():
        if pp.points is not None:
            paths[(a, b)] = pp.points
    methods = [p.method for p in info.values()]
    stats = {
        "pairs": len(info),
        "straight": methods.count("straight"),
        "bent": sum(1 for x in methods if x in ("mga", "exhaustive", "vgraph", "seed", "descent")),
        "descent": methods.count("descent"),
        "vgraph_fallback": methods.count("vgraph"),
        "unreachable": methods.count("unreachable"),
        "evaluations": int(sum(p.evaluations for p in info.values())),
        "max_candidates": int(max([p.candidates for p in info.values()] + [0])),
        "graph_links": 0 if graph is None else int(graph.n_links),
        "graph_nodes": 0 if graph is None else int(len(graph.nodes)),
        "graph_samples_per_edge": None if graph is None else int(graph.samples_per_edge),
        "timing": dict(timing or {}),
    }
    return PairwiseResult(lengths=lengths, paths=paths, info=info, stats=stats)

"""One leg: the shortest collision-free path between two points of a prepared scene.

A *leg* is what the paper's obstacle-avoidance strategy produces for one pair of goals:
the straight segment when one sees the other, otherwise the path over obstacle edges
selected by the MGA and placed by the RCA (:mod:`.pairwise`). Planning a leg is a pure
function of three things:

- the scene **prepared once** (:class:`PreparedScene`: the grown obstacles and what is
  derived from them), built by :func:`prepare_scene` per obstacle set and robot radius;
- the two points;
- the parameters.

:func:`plan_leg` plans one leg; :func:`plan_legs` plans many legs over one point set,
batched for speed, with the same answer per leg. Everything that decides *which* legs
to plan — all pairs, the lazy tour search, worker pools, a cluster executor, the leg
cache of a replanning node — is a layer around these two functions and never reaches
inside them. :func:`leg_params_key` names the parameters a leg depends on, so that a
cache can tell when a stored leg is still valid.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence

import numpy as np

from .errors import BudgetExceeded
from .geometry import ConvexPolyhedron
from .pairwise import PairPath, _scene_scale, bent_paths, make_graph, shortest_path
from .params import Params
from .progress import Reporter
from .world import World

#: Parameter groups a leg depends on (the rest — TSP, node, budget — do not change a leg).
LEG_PARAM_PREFIXES = ("robot_radius", "mga.", "rca.", "vgraph.", "pairwise.")


class PreparedScene:
    """The obstacles of one plan, prepared once and queried per leg.

    ``world``: the grown obstacles stacked for batched segment tests (:class:`.World`);
    ``key``: a content hash of the grown obstacles (their vertices, in order) and the
    world's tolerance — equal keys mean equal legs for equal points and parameters.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        h = hashlib.sha256()
        h.update(np.float64(world.tol).tobytes())
        for o in world.obstacles:
            h.update(o.name.encode())
            h.update(np.ascontiguousarray(o.vertices, dtype=np.float64).tobytes())
        self.key = h.hexdigest()

    def __repr__(self) -> str:
        return f"PreparedScene({len(self.world.obstacles)} obstacles, key={self.key[:12]})"


def prepare_scene(obstacles: World | Sequence[ConvexPolyhedron], robot_radius: float = 0.0) -> PreparedScene:
    """Prepare a scene once: ``obstacles`` are the ORIGINAL shapes (grown here by
    ``robot_radius``) or an already built :class:`.World` of grown ones."""
    if isinstance(obstacles, World):
        return PreparedScene(obstacles)
    return PreparedScene(World([o.grown(float(robot_radius)) for o in obstacles]))


def leg_params_key(params: Params) -> str:
    """A hash of the parameter values a leg depends on (see ``LEG_PARAM_PREFIXES``)."""
    items = sorted((k, repr(params[k])) for k in params if k.startswith(LEG_PARAM_PREFIXES))
    return hashlib.sha256(repr(items).encode()).hexdigest()


def plan_leg(prepared: PreparedScene, p: np.ndarray, q: np.ndarray, params: Params,
             deadline: float | None = None) -> PairPath:
    """The shortest collision-free path from ``p`` to ``q`` (``PairPath`` with i=0, j=1;
    ``length`` inf and ``points`` None when none exists). Raises
    :class:`~.errors.BudgetExceeded` past ``deadline`` (a ``time.monotonic()`` value)."""
    pts = np.vstack([np.asarray(p, float).reshape(3), np.asarray(q, float).reshape(3)])
    return shortest_path(prepared.world, pts, 0, 1, params, deadline=deadline)


def plan_legs(prepared: PreparedScene, points: np.ndarray, pairs: Sequence[tuple[int, int]], params: Params,
              deadline: float | None = None, reporter: Reporter | None = None,
              traces: dict[tuple[int, int], list] | None = None,
              chunk: int = 24) -> dict[tuple[int, int], PairPath]:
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
    bent = [pr for pr, blk in zip(pairs, blocked) if blk]
    if not bent:
        return out
    if deadline is not None and time.monotonic() > deadline:
        i, j = bent[0]
        raise BudgetExceeded(f"time budget exceeded before planning the path between points {i} and {j}")
    graph = None
    if params["mga.seed_from_vgraph"]:
        graph = make_graph(world, pts, params, deadline=deadline)
        graph.solve()
    scale = _scene_scale(world, pts)
    for k in range(0, len(bent), chunk):
        part = bent[k:k + chunk]
        res = bent_paths(world, pts, part, params, graph=graph, deadline=deadline, scale=scale, traces=traces)
        for pr in part:
            out[pr] = res[pr]
        if reporter is not None:
            reporter("legs", legs_done=done0 + len(out))
    return out

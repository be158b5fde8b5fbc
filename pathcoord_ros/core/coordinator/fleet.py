"""A fleet plan on a scene: k robots, each from its own start, share the scene's goals.

The legs are shared by all robots: one point set (the goals, then the robots' starts).
By default (``planning.pairs: lazy``) they are planned lazily, as for one robot: lower
bounds for every pair, exact legs (MGA + RCA) only where some robot's tour uses them
(``lazy.LazyLegs``); with ``planning.pairs: all`` every pair's leg
(``legs.leg.all_pairs``). The fleet search runs over those lengths
(``tour.fleet.solve_fleet``); every robot's tour is expanded into its legs' paths and
checked with python-fcl against the original obstacles (``planning.verify``).

Scene files name the robots and the objective (the contract, INTERFACE.md):

    robots: [{name: r1, start: [x, y, z]}, ...]
    tour: {objective: makespan | total, return_to_start: true | false}

``fleet_from_dict`` reads those keys and returns the rest of the mapping for
``scene_from_dict``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.errors import SceneError, UnreachableError, VerificationError
from ..base.params import Params
from ..base.termination import NEVER, Termination
from ..legs.executor import LegExecutor
from ..legs.leg import all_pairs, prepare_scene
from ..tour.fleet import OBJECTIVES, FleetResult, fleet_lengths, solve_fleet
from ..world.scene import Scene, load_scene, scene_from_dict
from .lazy import LazyConfig, LazyLegs, candidate_pairs, close_blocked_legs, lower_bounds, visibility
from .verify import Verifier

__all__ = ["FleetPlan", "FleetSpec", "RobotTour", "fleet_from_dict", "load_fleet_scene", "plan_fleet"]


@dataclass(frozen=True)
class FleetSpec:
    """The robots (names and start points) and what their tours minimise."""

    names: list[str]
    starts: np.ndarray  # (k, 3)
    objective: str = "makespan"
    return_to_start: bool = True


@dataclass
class RobotTour:
    """One robot's tour: the goals it visits (indices into the scene's goals, in order),
    its path (from its start; back to it when closed; just the start when it has no goals)
    and the path's length."""

    robot: str
    order: list[int]
    path: np.ndarray
    length: float

    def to_json(self) -> dict[str, Any]:
        return {"robot": self.robot, "order": self.order, "path": self.path.tolist(),
                "length": self.length}


@dataclass
class FleetPlan:
    """The robots' tours, their longest (``makespan``) and their sum (``total_length``)."""

    tours: list[RobotTour]
    makespan: float
    total_length: float
    objective: str
    return_to_start: bool
    goals: np.ndarray
    stages: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    verified: bool = False

    def to_json(self) -> dict[str, Any]:
        return {"goals": self.goals.tolist(), "robot_tours": [t.to_json() for t in self.tours],
                "makespan": self.makespan,
                "total_length": self.total_length, "objective": self.objective,
                "return_to_start": self.return_to_start, "verified": self.verified,
                "timing": self.timing, "fleet_stages": self.stages}


def _vec3(x: Any, what: str) -> np.ndarray:
    try:
        v = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SceneError(f"{what} must be 3 finite numbers [x, y, z], got {x!r}")
    return v


def fleet_from_dict(data: Mapping[str, Any]) -> tuple[FleetSpec | None, dict[str, Any]]:
    """The fleet keys of a scene mapping (``robots``; ``objective`` and ``return_to_start``
    under ``tour``) and the mapping without them. (None, data) when there is no
    ``robots`` key; SceneError naming the culprit on a malformed entry."""
    rest = dict(data)
    tour = dict(rest.get("tour") or {}) if isinstance(rest.get("tour"), Mapping) else rest.get("tour")
    raw = rest.pop("robots", None)
    fleet_keys = {}
    if isinstance(tour, dict):
        fleet_keys = {k: tour.pop(k) for k in ("objective", "return_to_start") if k in tour}
        rest["tour"] = tour or None
    if raw is None:
        if fleet_keys:
            raise SceneError(f"tour: {', '.join(fleet_keys)} needs a robots list")
        return None, rest
    if not isinstance(raw, (list, tuple)) or not raw:
        raise SceneError("robots must be a non-empty list of {name, start}")
    names, starts = [], []
    for i, r in enumerate(raw):
        if not isinstance(r, Mapping) or "start" not in r:
            raise SceneError(f"robot {i}: needs a start [x, y, z] (and a name), got {r!r}")
        name = str(r.get("name", f"robot{i}"))
        if name in names:
            raise SceneError(f"robot name {name!r} is used twice (robots {names.index(name)} and {i})")
        names.append(name)
        starts.append(_vec3(r["start"], f"robot {name!r}: start"))
    objective = fleet_keys.get("objective", "makespan")
    if objective not in OBJECTIVES:
        raise SceneError(f"tour: objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    back = fleet_keys.get("return_to_start", True)
    if not isinstance(back, bool):
        raise SceneError(f"tour: return_to_start must be true or false, got {back!r}")
    if rest.get("start") is not None:
        raise SceneError("a scene with robots gives each robot's start, not a top-level start")
    return FleetSpec(names, np.array(starts), objective, back), rest


def load_fleet_scene(path: str, options: Mapping[str, Any] | None = None) -> tuple[Scene, FleetSpec | None]:
    """A scene file with its fleet (None when it names no robots); errors name the file."""
    scene = None
    try:
        import yaml

        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except Exception:  # unreadable or malformed: the scene loader says so, naming the file
        scene = load_scene(path, options)
        data = None
    if not isinstance(data, Mapping) or "robots" not in data:
        return (scene if scene is not None else load_scene(path, options)), None
    try:
        spec, rest = fleet_from_dict(data)
        scene = scene_from_dict(rest, base_dir=os.path.dirname(os.path.abspath(path)), source=path,
                                options=options)
    except SceneError as e:
        raise SceneError(f"{os.path.basename(path)}: {e}") from e
    return scene, spec


def _check_starts(scene: Scene, spec: FleetSpec) -> None:
    """No robot starts inside a (grown) obstacle."""
    if not scene.obstacles:
        return
    inside = scene.world().points_inside(spec.starts)
    for name, k, p in zip(spec.names, inside, spec.starts):
        if k >= 0:
            raise SceneError(f"robot {name!r}: start at {p.round(6).tolist()} lies inside obstacle "
                             f"{scene.obstacles[int(k)].name!r}")


def _expand(points: np.ndarray, paths: Mapping[tuple[int, int], np.ndarray], nodes: list[int]) -> np.ndarray:
    """The polyline through ``nodes`` (point indices), every leg's path oriented to begin
    where the walk is (a planned leg's points may run either way)."""
    if len(nodes) == 1:
        return points[nodes[:1]].copy()
    pieces = []
    for a, b in zip(nodes, nodes[1:]):
        seg = paths.get((min(a, b), max(a, b)))
        seg = np.array([points[a], points[b]]) if seg is None else np.asarray(seg, dtype=float)
        if np.linalg.norm(seg[0] - points[a]) > np.linalg.norm(seg[-1] - points[a]):
            seg = seg[::-1]  # walked from its other end
        pieces.append(seg if not pieces else seg[1:])
    return np.vstack(pieces)


def _lazy_fleet(scene: Scene, points: np.ndarray, starts: list[int], spec: FleetSpec, params: Params,
                stop: Termination) -> tuple[np.ndarray, dict[tuple[int, int], np.ndarray], FleetResult,
                                            dict[str, Any]]:
    """The lazy legs of a fleet (``lazy.LazyLegs``, as the single tour's lazy search):
    lower bounds for every pair, the blocked legs to each point's nearest points planned
    first, then the fleet search on the mixed matrix; the legs of any robot's tour that
    are still bounds are planned and the search resumes from its routes, until every leg
    every robot uses is exact. Returns (lengths, paths of the planned legs, result, stats)."""
    world = scene.world()
    vis = visibility(world, points)
    D = lower_bounds(world, points, vis)
    computed = vis.copy()
    closed = spec.return_to_start
    with LegExecutor(prepare_scene(world), points, params, stop=stop) as ex:
        lz = LazyLegs(D, computed, ex.plan, None)
        first = lz.plan_pairs(candidate_pairs(D, params.config(LazyConfig).lazy_candidates))
        res = solve_fleet(D, starts, params, objective=spec.objective, return_to_start=closed, stop=stop)
        rounds = 0
        while not stop.should_stop():
            need: set[tuple[int, int]] = set()
            for r, route in enumerate(res.routes):
                if route:
                    need.update(lz.bounds_in([starts[r], *route], not closed))
            if not need:
                break
            lz.plan_pairs(need)
            rounds += 1
            res = solve_fleet(D, starts, params, objective=spec.objective, return_to_start=closed,
                              stop=stop, initial=res.routes, iterations=max(200, 20 * len(points)))
    legs = dict(lz.legs)
    close_blocked_legs(points, legs, D, computed)
    for (i, j), pp in legs.items():
        D[i, j] = D[j, i] = pp.length
    paths = {e: pp.points for e, pp in legs.items() if pp.points is not None}
    iu = np.triu_indices(len(points), 1)
    stats = {"rounds": rounds, "first_round_legs": first, "bent_planned": len(legs),
             "pairs_computed": int(np.count_nonzero(computed[iu])), "pairs": len(iu[0])}
    lengths = fleet_lengths(D, starts, res.routes, closed)
    res = FleetResult(res.routes, lengths, max(lengths), float(sum(lengths)), res.objective, closed, res.stages)
    return D, paths, res, stats


def plan_fleet(scene: Scene, spec: FleetSpec, params: Params | None = None,
               stop: Termination = NEVER) -> FleetPlan:
    """The robots' tours over the scene's goals (module doc): lazy legs by default
    (``planning.pairs``), or every pair's leg. Raises UnreachableError when a robot's tour
    would need a pair without a collision-free path (naming the points), VerificationError
    when a path fails the fcl check."""
    params = params if params is not None else Params()
    _check_starts(scene, spec)
    t0 = time.monotonic()
    n, k = len(scene.goals), len(spec.names)
    points = np.vstack([scene.goals, spec.starts])
    starts = list(range(n, n + k))
    stats: dict[str, Any] = {}
    if params["planning.pairs"] == "lazy":
        lengths, paths, res, stats = _lazy_fleet(scene, points, starts, spec, params, stop)
    else:
        pw = all_pairs(scene.world(), points, params, stop)
        lengths, paths = pw.lengths, pw.paths
        res = solve_fleet(lengths, starts, params, objective=spec.objective,
                          return_to_start=spec.return_to_start, stop=stop)
    timing = {"legs_and_fleet": time.monotonic() - t0}
    tours = []
    for r, route in enumerate(res.routes):
        nodes = [starts[r], *route] + ([starts[r]] if spec.return_to_start and route else [])
        bad = [(a, b) for a, b in zip(nodes, nodes[1:]) if not np.isfinite(lengths[a, b])]
        if bad:
            a, b = bad[0]
            raise UnreachableError(f"robot {spec.names[r]!r}: no collision-free path between "
                                   f"{_name(a, n, spec)} and {_name(b, n, spec)}")
        path = _expand(points, paths, nodes)
        tours.append(RobotTour(spec.names[r], [int(x) for x in route], path, float(res.lengths[r])))
    plan = FleetPlan(tours, res.makespan, res.total, spec.objective, spec.return_to_start,
                     np.asarray(scene.goals), {**res.stages, "lazy": stats}, timing)
    if params["planning.verify"]:
        t2 = time.monotonic()
        bad = Verifier(list(scene.obstacles), clearance=scene.robot_radius, tol=scene.tol,
                       meshes=scene.meshes).verify_paths({t.robot: t.path for t in tours if len(t.path) > 1})
        timing["verify"] = time.monotonic() - t2
        if bad:
            raise VerificationError(f"{len(bad)} violation(s), first: {bad[0]}")
        plan.verified = True
    return plan


def _name(i: int, n: int, spec: FleetSpec) -> str:
    return f"goal {i}" if i < n else f"robot {spec.names[i - n]!r}'s start"

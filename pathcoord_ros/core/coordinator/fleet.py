"""A fleet plan on a scene: k robots, each from its own start, share the scene's goals.

The legs are shared by all robots: one point set (the goals, then the robots' starts).
By default (``planning.pairs: lazy``) they are planned lazily, as for one robot: lower
bounds for every pair, exact legs (MGA + RCA) only where some robot's tour uses them
(``lazy.LazyLegs``); with ``planning.pairs: all`` every pair's leg
(``legs.leg.all_pairs``). The fleet search runs over those lengths
(``tour.fleet.solve_fleet``); every robot's tour is expanded into its legs' paths and
checked with python-fcl against the original obstacles (``planning.verify``).

Scene files name the robots and the objective (the contract, INTERFACE.md); the world
room reads them (``world.scene``: ``Scene.fleet``, a :class:`FleetSpec`):

    robots: [{name: r1, start: [x, y, z]}, ...]
    tour: {objective: makespan | total, return_to_start: true | false}

One robot is the single tour: the plan of the scene with that robot's start
(``planner.plan``, an open tour unless it returns), exactly what ``plan_tour`` and
``compute_tour`` give for those goals and that start.

Stopping (one ``Termination``): a cancel stops the plan at its next check
(:class:`~..base.errors.PlanCanceled`); running out of time before the first tours
whose every leg is planned fails it (:class:`~..base.errors.BudgetExceeded`); after that
the plan is anytime (the fleet search keeps its best assignment, the lazy rounds their best
exact tours; ``budget_hit`` and a warning say so). ``progress`` hears the stages as a
single plan's do (``configuration_space``, ``legs`` with its counts, ``tsp`` for the fleet
search, ``verify`` with the objective's value as ``best_length``, ``done``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, TextIO

import numpy as np

from ..base.errors import BudgetExceeded, InputError, InvalidStartError, UnreachableError, VerificationError
from ..base.params import Params
from ..base.progress import ProgressFn, Reporter
from ..base.termination import NEVER, Termination
from ..legs.executor import LegExecutor
from ..legs.leg import all_pairs, prepare_scene
from ..tour.fleet import FleetResult, fleet_lengths, solve_fleet
from ..world.scene import FleetSpec, Scene
from . import planner
from .lazy import LazyConfig, LazyLegs, candidate_pairs, close_blocked_legs, lower_bounds, visibility
from .result import add_extras
from .verify import Verifier

__all__ = ["FleetPlan", "FleetSpec", "RobotTour", "fleet_rounds", "plan_fleet"]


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
    """The robots' tours, their longest (``makespan``) and their sum (``total_length``);
    ``budget_hit``: the search was cut short by the time budget (the tours are valid and
    verified, perhaps not the best), ``warnings`` say so."""

    tours: list[RobotTour]
    makespan: float
    total_length: float
    objective: str
    return_to_start: bool
    goals: np.ndarray
    stages: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    verified: bool = False
    budget_hit: bool = False
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"goals": self.goals.tolist(), "robot_tours": [t.to_json() for t in self.tours],
                "makespan": self.makespan,
                "total_length": self.total_length, "objective": self.objective,
                "return_to_start": self.return_to_start, "verified": self.verified,
                "budget_hit": self.budget_hit, "warnings": list(self.warnings),
                "timing": self.timing, "fleet_stages": self.stages}

    def write_json(self, fh: TextIO, extra: dict[str, Any] | None = None,
                   timing: dict[str, float] | None = None) -> None:
        """Write :meth:`to_json`'s object to ``fh`` (as :meth:`.PlanResult.write_json`:
        ``extra`` keys added unless present, ``timing`` entries into ``timing``)."""
        json.dump(add_extras(self.to_json(), extra, timing), fh, allow_nan=False)

    @property
    def objective_value(self) -> float:
        """What the plan minimised: the makespan or the total length."""
        return self.makespan if self.objective == "makespan" else self.total_length


def _check_starts(scene: Scene, spec: FleetSpec) -> None:
    """No robot starts inside a (grown) obstacle (a spec given apart from the scene)."""
    if not scene.obstacles:
        return
    inside = scene.world().points_inside(np.asarray(spec.starts, dtype=float).reshape(-1, 3))
    for name, k, p in zip(spec.names, inside, spec.starts):
        if k >= 0:
            raise InvalidStartError(f"robot {name!r}: start at {np.round(p, 6).tolist()} lies inside obstacle "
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


RESUME_STEPS = 1
"""Ruin-and-recreate steps per point of a lazy round's search, a descent resumed from the
previous round's routes over the matrix with their legs now exact. 20 per point were
10 200 steps at 10 x 500 goals, about 7 ms each there, over a minute a round; at 4 per
point the 10 x 500 closed makespan among 40 shelves took 12 rounds and 91 s of CPU
(bench/fleet.py), the first search 20 s of it."""


def resume_iterations(points: int) -> int:
    """The step budget of a lazy round's resumed fleet search over ``points`` points."""
    return max(200, RESUME_STEPS * points)


SEARCH_SHARE = 0.75
"""Under a deadline, the share of the time left (after the first round's legs) that the
lazy fleet's first search may take; the rest is for the legs its routes still need and the
searches resumed after them. The search is anytime and would otherwise take the whole
budget, and the plan then ended in BudgetExceeded with bound legs in its routes (3 x 100
goals among 20 shelves, 5 s: always). 10 x 500 among 40 shelves: 1-2 s of rounds after
the first search at load 2 (bench/fleet.py)."""


def first_search_stop(stop: Termination) -> Termination:
    """The stop of a lazy fleet's first search: ``stop``, and under a deadline also
    ``SEARCH_SHARE`` of the time left."""
    if stop.deadline is None:
        return stop
    return stop | Termination.after(SEARCH_SHARE * stop.remaining())


def _objective(lengths: list[float], objective: str) -> float:
    return max(lengths) if objective == "makespan" else float(sum(lengths))


def fleet_rounds(D: np.ndarray, starts: list[int], bounds: Callable[[list[list[int]]], set[tuple[int, int]]],
                 plan: Callable[[set[tuple[int, int]]], Any], params: Params | None, objective: str,
                 closed: bool, stop: Termination) -> tuple[FleetResult, dict[str, Any]]:
    """The lazy fleet's search rounds over the mixed matrix ``D`` (exact lengths and lower
    bounds; ``plan(pairs)`` plans those legs and writes their exact lengths into ``D``;
    ``bounds(routes)``: the legs of ``routes`` that are still bounds).

    The first search (under :func:`first_search_stop`), then round by round: the bounds
    its routes use are planned and the search resumes from those routes, until they use
    none. The answer is the best routes, by their exact objective, of all the rounds (each
    round's routes are exact once their legs are planned; a resumed search on the changed
    matrix may end worse than where it started). Anytime after the first round: when the
    deadline stops a later round (:class:`~..base.errors.BudgetExceeded` while its legs
    are planned) the answer is the best exact routes found by then, marked
    ``deadline_hit`` (10 x 500 among 40 shelves at 20 s: the last round's legs used to end
    0.4 s past the deadline, and the plan failed). Returns (result with exact lengths,
    stats: ``rounds``, ``cut_by_deadline``). Stopped in the first round, or canceled:
    the error propagates."""
    res = solve_fleet(D, starts, params, objective=objective, return_to_start=closed,
                      stop=first_search_stop(stop))
    best: tuple[float, FleetResult] | None = None
    rounds, cut = 0, False
    while True:
        need = bounds(res.routes)
        if need:
            try:
                stop.check("before every leg of the robots' tours was planned")
                plan(need)
            except BudgetExceeded:
                if best is None:
                    raise
                cut = True
                break
        value = _objective(fleet_lengths(D, starts, res.routes, closed), objective)
        if best is None or value < best[0]:
            best = (value, res)
        if not need:
            break
        rounds += 1
        res = solve_fleet(D, starts, params, objective=objective, return_to_start=closed,
                          stop=stop, initial=res.routes, iterations=resume_iterations(len(D)))
    res = best[1]
    lengths = fleet_lengths(D, starts, res.routes, closed)
    stages = {**res.stages, "deadline_hit": bool(res.stages.get("deadline_hit")) or cut}
    out = FleetResult(res.routes, lengths, max(lengths), float(sum(lengths)), res.objective, closed, stages)
    return out, {"rounds": rounds, "cut_by_deadline": cut}


def _lazy_fleet(scene: Scene, points: np.ndarray, starts: list[int], spec: FleetSpec, params: Params,
                stop: Termination, report: Reporter) -> tuple[np.ndarray, dict[tuple[int, int], np.ndarray],
                                                              FleetResult, dict[str, Any]]:
    """The lazy legs of a fleet (``lazy.LazyLegs``, as the single tour's lazy search):
    lower bounds for every pair, the blocked legs to each point's nearest points planned
    first, then the search rounds of :func:`fleet_rounds` on the mixed matrix, until every
    leg every robot uses is exact. Returns (lengths, paths of the planned legs, result,
    stats). Stopped before any round's tours are all exact: BudgetExceeded (or
    PlanCanceled)."""
    world = scene.world()
    vis = visibility(world, points)
    D = lower_bounds(world, points, vis)
    computed = vis.copy()
    closed = spec.return_to_start
    iu = np.triu_indices(len(points), 1)
    n_visible = int(np.count_nonzero(vis[iu]))
    report("legs", legs_done=n_visible, legs_total=n_visible)

    with LegExecutor(prepare_scene(world), points, params, stop=stop, reporter=report) as ex:
        lz = LazyLegs(D, computed, ex.plan, report)

        def bounds_used(routes: list[list[int]]) -> set[tuple[int, int]]:
            need: set[tuple[int, int]] = set()
            for r, route in enumerate(routes):
                if route:
                    need.update(lz.bounds_in([starts[r], *route], not closed))
            return need

        def plan_legs(need: set[tuple[int, int]]) -> None:
            lz.plan_pairs(need)
            report("tsp")

        first = lz.plan_pairs(candidate_pairs(D, params.config(LazyConfig).lazy_candidates))
        report("tsp")
        res, round_stats = fleet_rounds(D, starts, bounds_used, plan_legs, params, spec.objective, closed, stop)
    legs = dict(lz.legs)
    close_blocked_legs(points, legs, D, computed)
    for (i, j), pp in legs.items():
        D[i, j] = D[j, i] = pp.length
    paths = {e: pp.points for e, pp in legs.items() if pp.points is not None}
    stats = {**round_stats, "first_round_legs": first, "bent_planned": len(legs),
             "pairs_computed": int(np.count_nonzero(computed[iu])), "pairs": len(iu[0])}
    lengths = fleet_lengths(D, starts, res.routes, closed)
    res = FleetResult(res.routes, lengths, max(lengths), float(sum(lengths)), res.objective, closed, res.stages)
    return D, paths, res, stats


def _all_pairs_fleet(scene: Scene, points: np.ndarray, starts: list[int], spec: FleetSpec, params: Params,
                     stop: Termination, report: Reporter) -> tuple[np.ndarray, dict[tuple[int, int], np.ndarray],
                                                                   FleetResult, dict[str, Any]]:
    """Every pair's leg (``legs.leg.all_pairs``), then the fleet search over them."""
    pairs = len(points) * (len(points) - 1) // 2
    report("legs", legs_done=0, legs_total=pairs)
    pw = all_pairs(scene.world(), points, params, stop)
    report("legs", legs_done=pairs)
    stop.check("after the legs")
    report("tsp")
    res = solve_fleet(pw.lengths, starts, params, objective=spec.objective,
                      return_to_start=spec.return_to_start, stop=stop)
    return pw.lengths, pw.paths, res, {}


def plan_fleet(scene: Scene, spec: FleetSpec | None = None, params: Params | None = None,
               stop: Termination = NEVER, progress: ProgressFn | None = None) -> FleetPlan:
    """The robots' tours over the scene's goals (module doc): lazy legs by default
    (``planning.pairs``), or every pair's leg; one robot: the single tour. ``spec``: the
    robots (default: the scene's ``robots``). ``progress`` hears the stages (module doc).
    Raises InvalidStartError for a robot starting inside an obstacle, UnreachableError
    when a robot's tour would need a pair without a collision-free path (naming the
    points), VerificationError when a path fails the fcl check, BudgetExceeded or
    PlanCanceled when stopped before every leg of the tours is planned."""
    params = params if params is not None else Params()
    spec = spec if spec is not None else scene.fleet
    if spec is None:
        raise InputError("a fleet plan needs robots: the scene names none (robots:) and none were given")
    _check_starts(scene, spec)
    planner.check_goal_count(len(scene.goals), params)
    if len(spec.names) == 1:
        return _one_robot(scene, spec, params, stop, progress)
    t0 = time.monotonic()
    report = Reporter(progress, t0)
    stop.check("before the configuration space")
    report("configuration_space")
    n, k = len(scene.goals), len(spec.names)
    points = np.vstack([scene.goals, spec.starts])
    starts = list(range(n, n + k))
    search = _lazy_fleet if params["planning.pairs"] == "lazy" else _all_pairs_fleet
    lengths, paths, res, stats = search(scene, points, starts, spec, params, stop, report)
    if stop.canceled:  # the anytime search returned early for a cancel: no answer
        stop.check("during the fleet search")
    timing = {"legs_and_fleet": time.monotonic() - t0}
    tours = _robot_tours(points, lengths, paths, res, starts, spec, n)
    hit = bool(res.stages.get("deadline_hit", False))
    plan = FleetPlan(tours, res.makespan, res.total, spec.objective, spec.return_to_start,
                     np.asarray(scene.goals), {**res.stages, "lazy": stats}, timing, budget_hit=hit,
                     warnings=list(scene.warnings) + ([BUDGET_WARNING] if hit else []))
    report("verify", best_length=plan.objective_value)
    if params["planning.verify"]:
        _verify(scene, plan)
    report("done")
    plan.timing["total"] = time.monotonic() - t0
    return plan


#: The warning of a fleet plan whose search the time budget cut short.
BUDGET_WARNING = ("the time budget ran out during the fleet search: the tours are the best found by then "
                  "(valid and verified, perhaps not the best)")


def _robot_tours(points: np.ndarray, lengths: np.ndarray, paths: Mapping[tuple[int, int], np.ndarray],
                 res: FleetResult, starts: list[int], spec: FleetSpec, n: int) -> list[RobotTour]:
    """Every robot's tour expanded into its legs' paths; UnreachableError naming the first
    leg of a tour without a collision-free path."""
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
    return tours


def _verify(scene: Scene, plan: FleetPlan) -> None:
    """Every robot's path checked with python-fcl against the original obstacles."""
    t2 = time.monotonic()
    bad = Verifier(list(scene.obstacles), clearance=scene.robot_radius, tol=scene.tol,
                   meshes=scene.meshes).verify_paths({t.robot: t.path for t in plan.tours if len(t.path) > 1})
    plan.timing["verify"] = time.monotonic() - t2
    if bad:
        raise VerificationError(f"{len(bad)} violation(s), first: {bad[0]}")
    plan.verified = True


def _one_robot(scene: Scene, spec: FleetSpec, params: Params, stop: Termination,
               progress: ProgressFn | None) -> FleetPlan:
    """One robot: the single tour of the scene from its start (``planner.plan``; open
    unless it returns), so that a fleet of one is exactly today's tour."""
    one = replace(scene, start=np.asarray(spec.starts[0], dtype=float).reshape(3), fleet=None,
                  warnings=list(scene.warnings))
    res = planner.plan(one, params.with_values({"tour.open": not spec.return_to_start}), stop=stop,
                       progress=progress)
    tour = RobotTour(spec.names[0], [int(x) for x in res.order], np.asarray(res.tour_path, dtype=float),
                     float(res.tour_length))
    rj = res.to_json()
    return FleetPlan([tour], tour.length, tour.length, spec.objective, spec.return_to_start,
                     np.asarray(scene.goals), {"single_tour": rj.get("tsp"), "pairwise": rj.get("pairwise")},
                     dict(res.timing), verified=res.verified, budget_hit=res.budget_hit,
                     warnings=list(res.warnings))


def _name(i: int, n: int, spec: FleetSpec) -> str:
    return f"goal {i}" if i < n else f"robot {spec.names[i - n]!r}'s start"

"""The Path Coordinator pipeline: scene in, tour out, as named stages.

This is the one function the ROS node and the ``pathcoord`` command line both call, so
that both plan a scene the same way. :func:`plan` runs the stages of :data:`STAGES` in
order over one :class:`PlanState`; the loop owns the timing (a :class:`.result.StageRecord`
per stage), the progress events and the stop checks, each stage is a function of the
state:

1. ``configuration_space`` (:func:`prepare`): every obstacle grown by ``robot_radius``
   (:mod:`..world`), the points (goals, then the start), which pairs see each other, the
   scene prepared once for its legs, the leg cache brought up to date, a replan's warm start;
2. ``legs`` (:func:`plan_legs_stage`): the paper's obstacle-avoidance strategy, the shortest
   collision-free path between pairs of points, straight when visible, else MGA + RCA
   (:mod:`..legs`). By default (``planning.pairs: lazy``) only the legs the tour search
   needs are planned: every pair has a lower bound, exact legs replace bounds where the
   tour uses them (:mod:`.lazy`); ``all`` plans every pair. Legs are planned in batches
   in this process, in worker processes or on a Ray cluster (:mod:`..legs.executor`; the
   answer does not depend on which), through the leg cache;
3. ``closure`` (:func:`close`): the legs made a metric (a leg longer than the path through
   another point is replaced by that path) and summarised;
4. ``tsp`` (:func:`solve_tour`): the TSP strategy, a Hopfield-Tank network over the leg
   lengths, repaired and polished (:mod:`..tour`), expanded into the tour;
5. ``verify`` (:func:`verify`): every path checked with python-fcl against the original,
   un-grown obstacles (:mod:`.verify`): every planned pair path (with ``all``, the straight
   ones too) and the assembled tour;
6. ``done`` (:func:`answer`): the :class:`.result.PlanResult`, with what ``--reuse`` needs.

Stopping (one :class:`..base.termination.Termination`, default ``planning.time_budget``
from the start): a cancel stops the plan at the next check in any stage
(:class:`~..base.errors.PlanCanceled`, no answer). Running out of time during stages 1-3
FAILS with :class:`~..base.errors.BudgetExceeded` — without every leg there is no tour.
The TSP (stage 4) is an anytime search: when the budget runs out there, the best tour
found so far is kept (a valid tour over collision-free legs, perhaps not the shortest)
and the result is MARKED: ``PlanResult.budget_hit`` is true, ``to_json()["budget_hit"]``
too, and a warning says so. Verification (stage 5) always runs to the end, since no
unverified tour may leave the planner; it is fast (python-fcl GJK per segment: about
0.1-0.2 s for the 780 pair paths of bench.scenegen.generate_scene(40, 40, 'shelf', seed=1)).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.config import Config
from ..base.errors import InputError, UnreachableError, VerificationError
from ..base.params import Params
from ..base.progress import ProgressFn, Reporter
from ..base.termination import Termination
from ..legs.avoidance import PairPath
from ..legs.cache import LegCache
from ..legs.executor import LegExecutor
from ..legs.leg import PairwiseResult, PreparedScene, plan_leg, prepare_scene, summarise
from ..tour.tour import Tour, build_tour
from ..tour.tsp import TourConfig, TSPConfig, TSPResult, insert_cheapest, solved_exactly
from ..world.geometry import ConvexPolyhedron
from ..world.scene import Scene, scene_from_parts
from ..world.world import World
from .lazy import LazyResult, close_blocked_legs, lazy_tour_search, lower_bounds, visibility
from .result import PlanResult, StageRecord
from .verify import Verifier

Pair = tuple[int, int]


@dataclass(frozen=True)
class PlanConfig(Config):
    """The plan's own parameters: its time budget (0 = unlimited), the most goals it
    takes, whether its paths are verified, and which legs it plans ('lazy' or 'all')."""

    SECTION = "planning"
    time_budget: float = 60.0
    max_goals: int = 3000
    verify: bool = True
    pairs: str = "lazy"


def check_goal_count(n: int, params: Params) -> None:
    """Refuse a goal list longer than ``planning.max_goals`` at once (InputError naming the
    count and the parameter), before any work that grows with it."""
    limit = params.config(PlanConfig).max_goals
    if n > limit:
        raise InputError(f"{n} goals are more than planning.max_goals = {limit}; plan them in parts "
                         f"or raise planning.max_goals")


def budget(params: Params, stop: Termination | None = None) -> Termination:
    """``stop`` when given, else the parameters' time budget (``planning.time_budget``,
    0 = unlimited) counted from now: an explicit condition replaces the parameter."""
    return stop if stop is not None else Termination.after(params.config(PlanConfig).time_budget)


@dataclass
class PlanState:
    """What the stages of one plan share: the inputs (scene, parameters, stop, progress,
    leg cache, MGA traces), and what each stage adds for the next."""

    scene: Scene
    params: Params
    stop: Termination
    report: Reporter
    cache: LegCache
    trace: dict[Pair, list] | None
    warnings: list[str]
    timing: dict[str, float] = field(default_factory=dict)
    # configuration space
    world: World | None = None
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    n: int = 0                                 # goals; the start, if any, is point n
    start_index: int | None = None
    first: int | None = None                   # the tour's first point (None: free open ends)
    open_: bool = False
    vis: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    prepared: PreparedScene | None = None
    warm: list[int] | None = None              # a replan's previous tour over these points
    lazy: bool = False
    # legs
    legs: dict[Pair, PairPath] = field(default_factory=dict)
    computed: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    lz: LazyResult | None = None
    tsp: TSPResult | None = None               # the lazy search's tour, when it has one
    executor: tuple[str, int] = ("in-process", 1)
    t_lazy_tsp: float = 0.0                    # the lazy search's TSP time (counted as tsp)
    # closure, tour, verification
    pw: PairwiseResult | None = None
    tour: Tour | None = None
    budget_hit: bool = False
    verified: bool = False

    @property
    def m(self) -> int:
        """Points of the plan: the goals and the start."""
        return len(self.points)

    def blocked_pairs(self) -> list[Pair]:
        """The pairs (i < j) that do not see each other."""
        return [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(~self.vis, 1)))]


def prepare(s: PlanState) -> None:
    """Stage 1: the configuration space, the points, which pairs are visible, the scene
    prepared once for its legs, the leg cache brought up to date, the warm start."""
    t0 = time.monotonic()
    s.world = s.scene.world()
    goals = np.asarray(s.scene.goals, dtype=float)
    s.n = len(goals)
    s.points = goals if s.scene.start is None else np.vstack([goals, np.asarray(s.scene.start, float)[None]])
    s.timing["configuration_space"] = time.monotonic() - t0
    s.start_index = None if s.scene.start is None else s.n
    s.open_ = s.params.config(TourConfig).open
    s.first = s.start_index if s.start_index is not None else (None if s.open_ else 0)
    s.vis = visibility(s.world, s.points)
    s.lazy = s.params.config(PlanConfig).pairs == "lazy" and s.m > 3
    s.prepared = prepare_scene(s.world)
    # the blocked legs go through a leg cache always (a fresh one when none is given), so
    # that the result can say what a later --reuse needs and counts reused / planned legs
    # the same way
    s.cache.update(s.prepared, s.params, frame_id=s.scene.frame_id, robot_radius=s.scene.robot_radius)
    s.cache.retain(s.points)
    # a replan's warm start: the previous tour over the points still there (not when the
    # tour is solved exactly, Held-Karp needs no start; nor without a polish to run from it)
    cfg = s.params.config(TSPConfig)
    fresh = solved_exactly(s.params, s.m) or cfg.polish == "none"
    s.warm = s.cache.previous_tour(s.points, s.open_) if cfg.warm_start and not fresh else None


def plan_legs_stage(s: PlanState) -> None:
    """Stage 2: the legs, lazily (the tour search asks for them) or all pairs, through the
    leg cache and the executor."""
    assert s.world is not None and s.prepared is not None
    iu = np.triu_indices(s.m, 1)
    n_visible = int(np.count_nonzero(s.vis[iu]))
    s.report("legs", legs_done=n_visible, legs_total=n_visible if s.lazy else len(iu[0]))
    with LegExecutor(s.prepared, s.points, s.params, stop=s.stop, reporter=s.report, traces=s.trace) as ex:
        def plan_fn(prs: list[Pair]) -> dict[Pair, PairPath]:
            return s.cache.serve(s.points, prs, ex.plan, reporter=s.report, force=list(s.trace or ()))

        if s.lazy:
            _lazy_legs(s, plan_fn)
        else:
            s.computed = np.ones((s.m, s.m), dtype=bool)
            s.legs = plan_fn(s.blocked_pairs())
        s.executor = (ex.description, ex.workers)


def _lazy_legs(s: PlanState, plan_fn: Callable[[list[Pair]], dict[Pair, PairPath]]) -> None:
    """The lazy tour search's legs (and its tour); where its tour cannot avoid a pair
    without a path, every pair is planned, so that the error names the goals exactly as
    planning all pairs would."""
    assert s.world is not None
    D = lower_bounds(s.world, s.points, s.vis)
    s.computed = s.vis.copy()
    s.lz = lazy_tour_search(D, s.computed, plan_fn, s.params, first=s.first, stop=s.stop, reporter=s.report,
                            force=list(s.trace or ()), initial_order=s.warm)
    s.legs = dict(s.lz.legs)
    s.t_lazy_tsp = s.lz.stats["time_s"]["tsp"]
    if s.lz.unreachable_used:
        rest = [pr for pr in s.blocked_pairs() if not s.computed[pr]]
        s.report("legs", legs_total=s.report.legs_total + len(rest))
        s.legs.update(plan_fn(rest))
        s.computed[:] = True
    else:
        s.tsp = s.lz.tsp


def close(s: PlanState) -> None:
    """Stage 3: the planned blocked legs made a metric over the computed legs (a leg longer
    than the path through other points is replaced by that path), and summarised."""
    assert s.prepared is not None
    t1 = time.monotonic()
    P = np.asarray(s.points, float)
    L = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2) if s.lz is None else s.lz.lengths
    for (i, j), pp in s.legs.items():
        L[i, j] = L[j, i] = pp.length
    closed = close_blocked_legs(s.points, s.legs, L, s.computed)
    t_close = time.monotonic() - t1
    legs_time = t1 - s.report.t_begin - s.timing["configuration_space"] - s.t_lazy_tsp
    s.pw = pw = summarise(s.m, s.legs, s.prepared.built_graph(s.params),
                          timing={"legs": legs_time, "closure": t_close})
    for (i, j), pp in s.legs.items():
        L[i, j] = L[j, i] = pp.length
    np.fill_diagonal(L, 0.0)
    pw.lengths = L
    iu = np.triu_indices(s.m, 1)
    n_visible = int(np.count_nonzero(s.vis[iu]))
    pw.stats.update({
        "closure": closed, "mode": "lazy" if s.lazy else "all", "pairs_total": len(iu[0]),
        "blocked": len(iu[0]) - n_visible, "pairs": n_visible + len(s.legs),
        "straight": n_visible + pw.stats["straight"], "executor": s.executor[0], "workers": s.executor[1],
        "reused": s.cache.reused, "planned": s.cache.planned, "cache": dict(s.cache.last_update),
    })
    if s.lz is not None:
        pw.stats["lazy"] = s.lz.stats


def solve_tour(s: PlanState) -> None:
    """Stage 4: the tour over the leg lengths (the lazy search's, polished from a warm
    start, or a fresh TSP), anytime under the budget."""
    assert s.pw is not None
    initial = None
    if s.warm is not None and s.tsp is None:
        initial = insert_cheapest(s.pw.lengths, s.warm, s.open_, s.first)
    s.tour = build_tour(s.points, s.pw.lengths, s.pw.paths, s.params, start_index=s.start_index, stop=s.stop,
                        tsp=s.tsp, initial_order=initial)
    if s.warm is not None:
        s.tour.stages["warm_start"] = {"previous_points": len(s.warm), "inserted": s.m - len(s.warm)}
    if s.stop.canceled:     # the anytime search returned early for a cancel: no answer
        s.stop.check("during the tour search")
    s.cache.remember_tour(s.points, s.tour.node_cycle, s.open_)
    s.budget_hit = bool(s.tour.stages.get("deadline_hit", False))
    if s.budget_hit:
        s.warnings.append("the time budget ran out during the TSP search: the tour is the best one found "
                          "by then (valid and verified, perhaps not the shortest)")


def verify(s: PlanState) -> None:
    """Stage 5: every path and the tour checked with python-fcl against the original
    obstacles; a leg reused unchanged from the cache only against the obstacles added or
    moved since it passed. A failure is a planner bug (VerificationError) unless the leg
    came from an earlier result's JSON (InputError)."""
    assert s.pw is not None and s.tour is not None
    if not s.params.config(PlanConfig).verify:
        return
    sc, cache = s.scene, s.cache
    verifier = Verifier(sc.obstacles, clearance=sc.robot_radius, meshes=sc.meshes)  # its own, looser tol
    checked: dict[Any, np.ndarray] = dict(s.pw.paths)
    if not s.lazy:  # every pair path, the straight ones too (lazy: the planned legs and the tour)
        for i, j in zip(*np.nonzero(np.triu(s.vis, 1))):
            checked.setdefault((int(i), int(j)), s.points[[i, j]])
    served = {k: s.legs[k].points for k in cache.reused_verified if k in s.legs}
    again = {k: checked.pop(k) for k, pts in served.items()
             if k in checked and s.legs[k].points is pts and cache.added_names is not None}
    bad = verifier.verify_paths({**checked, "tour": s.tour.path})
    if again and cache.added_names and not bad:
        names = set(cache.added_names)
        added = Verifier([o for o in sc.obstacles if o.name in names], clearance=sc.robot_radius, tol=verifier.tol,
                         meshes={k: v for k, v in (sc.meshes or {}).items() if k in names})
        bad = added.verify_paths(again)
    if bad:
        cache.clear()  # a leg that fails the check must not be reused
        from_file = sorted({v.key for v in bad if isinstance(v.key, tuple) and v.key in cache.reused_from_file})
        if from_file:   # not a planner bug: a leg the caller handed in (pathcoord plan --reuse)
            raise InputError(f"the reused leg {from_file[0]} (from the earlier result) fails the "
                             f"independent fcl check: {bad[0]}; plan without reusing it")
        raise VerificationError(_violation_text(bad))
    # the stored legs just checked (a closure's path through other points is not stored)
    cache.mark_verified(s.points, [k for k, pp in s.legs.items() if pp.method != "closure"])
    s.verified = True
    s.pw.stats["verify_reused_against_added"] = len(again)


def answer(s: PlanState) -> PlanResult:
    """Stage 6: the result, with what ``pathcoord plan --reuse`` needs to replan."""
    assert s.pw is not None and s.tour is not None
    n = s.n
    reuse = s.cache.to_json()
    reuse["methods"] = {f"{i}-{j}": pp.method for (i, j), pp in sorted(s.legs.items()) if j < n}
    reuse["legs"] = {f"{i}-{j}": {"length": pp.length if math.isfinite(pp.length) else None,
                                  "path": None if pp.points is None else np.asarray(pp.points).tolist(),
                                  "method": pp.method}
                     for (i, j), pp in sorted(s.legs.items()) if j >= n}
    reuse["tour"] = {"cycle": [int(x) for x in s.tour.node_cycle], "open": s.open_}
    goal_paths = {k: v for k, v in s.pw.paths.items() if k[0] < n and k[1] < n}
    start = None if s.scene.start is None else np.asarray(s.scene.start, float)
    return PlanResult(goals=np.asarray(s.points[:n]), start=start, pair_lengths=s.pw.lengths[:n, :n].copy(),
                      pair_paths=goal_paths, tour=s.tour, timing=s.timing, pairwise=s.pw, verified=s.verified,
                      warnings=s.warnings, budget_hit=s.budget_hit, pair_computed=s.computed[:n, :n].copy(),
                      reuse=reuse)


@dataclass(frozen=True)
class Stage:
    """One stage of :func:`plan`: its name (its record, and the progress event sent when
    it begins if ``reported``), the function, and ``check``: what running out of time
    before it means (None for the stages that run whatever the budget: verification and
    the answer; a cancel stops the plan before any stage)."""

    name: str
    run: Callable[[PlanState], Any]
    check: str | None
    reported: bool = True


#: The stages of a plan, in order.
STAGES: tuple[Stage, ...] = (
    Stage("configuration_space", prepare, "before the configuration space"),
    Stage("legs", plan_legs_stage, "before the legs", reported=False),  # it reports with its counts
    Stage("closure", close, "during pairwise paths", reported=False),
    Stage("tsp", solve_tour, "during pairwise paths"),
    Stage("verify", verify, None),
    Stage("done", answer, None),
)


def plan(scene: Scene, params: Params | None = None, stop: Termination | None = None,
         trace: dict[Pair, list] | None = None, progress: ProgressFn | None = None,
         cache: LegCache | None = None) -> PlanResult:
    """Plan the tour of ``scene``: the stages of :data:`STAGES` (module docstring) in order.

    ``stop`` (a :class:`..base.termination.Termination`, e.g. a deadline combined with a
    cancel) replaces the parameters' ``planning.time_budget`` (0 = unlimited) when given.
    ``trace`` maps goal pairs ``(i, j)`` to a list that receives the MGA's generations for
    that pair (``--trace-mga``). ``progress`` receives a :class:`~..base.progress.Progress`
    at every stage and after every chunk of legs (it only listens; cancel through ``stop``).
    ``cache`` (a :class:`~..legs.cache.LegCache`, e.g. the node's, or one built from an
    earlier result by ``pathcoord plan --reuse``) answers the blocked legs that provably
    stay shortest after the change since its last plan, whichever legs the search asks
    for; only the others are planned, and the cache then holds them too.
    ``pairwise.reused`` / ``pairwise.planned`` of the result's statistics count them;
    ``pairwise.cache`` says what the obstacle diff kept and dropped. Raises
    :class:`~..base.errors.BudgetExceeded` when the budget runs out before the tour,
    :class:`~..base.errors.PlanCanceled` when canceled and
    :class:`~..base.errors.PlanningError` when goals cannot reach each other.
    """
    params = params if params is not None else Params()
    check_goal_count(len(scene.goals), params)
    t_begin = time.monotonic()
    stop = budget(params, stop)
    s = PlanState(scene, params, stop, Reporter(progress, t_begin), cache if cache is not None else LegCache(),
                  trace, list(scene.warnings))
    records: list[StageRecord] = []
    out: Any = None
    for st in STAGES:
        if st.check is not None:
            stop.check(st.check)
        elif stop.canceled:
            stop.check(f"before {st.name}")
        if st.name == "done":
            _legacy_timing(s, records)
        if st.reported:
            s.report(st.name, **({"best_length": s.tour.length} if st.name == "verify" and s.tour else {}))
        t0 = time.monotonic()
        out = st.run(s)
        records.append(StageRecord(st.name, time.monotonic() - t0))
    assert isinstance(out, PlanResult)
    out.records = records
    return out


def _legacy_timing(s: PlanState, records: list[StageRecord]) -> None:
    """``timing`` as the JSON has always had it: ``configuration_space`` (growing the
    obstacles), ``pairwise`` (the legs and their closure, without the lazy search's TSP),
    ``tsp`` (the tour search, the lazy one's included), ``verify`` and ``total`` (up to
    the answer)."""
    by = {r.name: r.seconds for r in records}
    t = s.timing
    t["pairwise"] = by["configuration_space"] - t["configuration_space"] + by["legs"] + by["closure"] - s.t_lazy_tsp
    t["tsp"] = by["tsp"] + s.t_lazy_tsp
    if s.verified:
        t["verify"] = by["verify"]
    t["total"] = time.monotonic() - s.report.t_begin


def _violation_text(bad: Sequence[Any]) -> str:
    more = f" (and {len(bad) - 1} more violations)" if len(bad) > 1 else ""
    return f"independent fcl check failed: {bad[0]}{more} (planner bug; please report)"


def verify_tour_path(obstacles: Sequence[ConvexPolyhedron], robot_radius: float, path: np.ndarray,
                     tol: float | None = None, meshes: Mapping[str, Any] | None = None) -> None:
    """Check one tour polyline with python-fcl against the ORIGINAL obstacles (clearance
    ``robot_radius``); raise :class:`~.errors.VerificationError` on any violation.

    What the node runs before publishing a tour that ``plan`` did not verify (with
    ``planning.verify`` false), so that no published tour skips the independent check."""
    bad = Verifier(list(obstacles), clearance=robot_radius, tol=tol, meshes=meshes).verify_paths({"tour": path})
    if bad:
        raise VerificationError(_violation_text(bad))


def plan_request(obstacles: Sequence[ConvexPolyhedron], goals: np.ndarray, start: np.ndarray | None,
                 params: Params, stop: Termination | None = None,
                 progress: ProgressFn | None = None, meshes: Mapping[str, Any] | None = None,
                 cache: LegCache | None = None) -> PlanResult:
    """Plan from in-memory parts (what the node holds): validates them as a scene first
    (after refusing more than ``planning.max_goals`` goals). ``meshes``: original meshes
    of decomposed obstacles by name (verification); ``cache``: the node's
    :class:`~.legcache.LegCache` of its last plan (see :func:`plan`)."""
    check_goal_count(len(goals) if hasattr(goals, "__len__") else 0, params)
    scene = scene_from_parts(frame_id=params["frame_id"], robot_radius=params["robot_radius"],
                             obstacles=list(obstacles), goals=goals, start=start, meshes=meshes)
    return plan(scene, params, stop=stop, progress=progress, cache=cache)


def plan_single_path(obstacles: Sequence[ConvexPolyhedron], p: np.ndarray, q: np.ndarray, params: Params,
                     stop: Termination | None = None,
                     meshes: Mapping[str, Any] | None = None) -> tuple[float, np.ndarray]:
    """The shortest collision-free path from ``p`` to ``q`` (what ``plan_path`` serves).

    Validates both points like goals (finite, outside every grown obstacle), then runs
    the same MGA + RCA as a tour edge. Returns ``(length, points (k, 3))``; raises
    :class:`~.errors.InputError` for bad points and :class:`~.errors.PlanningError`
    when no path exists.
    """
    stop = budget(params, stop)
    scene = scene_from_parts(frame_id=params["frame_id"], robot_radius=params["robot_radius"],
                             obstacles=list(obstacles), goals=np.vstack([p, q]), start=None, meshes=meshes)
    # scene.world() is the content-cached prepared scene's world: repeated queries on one
    # obstacle set reuse its seeding graph
    pp = plan_leg(prepare_scene(scene.world()), scene.goals[0], scene.goals[1], params, stop=stop)
    if pp.points is None:
        raise UnreachableError("no collision-free path exists between the two poses")
    if params.config(PlanConfig).verify:
        verifier = Verifier(scene.obstacles, clearance=scene.robot_radius, meshes=scene.meshes)
        bad = verifier.verify_paths({(0, 1): pp.points})
        if bad:
            raise VerificationError(_violation_text(bad))
    return pp.length, pp.points

"""The Path Coordinator pipeline: scene in, closed tour out.

This is the one function the ROS node and the ``pathcoord`` command line both call, so
that both plan a scene the same way:

1. configuration space: every obstacle grown by ``robot_radius`` (:mod:`.world`);
2. obstacle-avoidance strategy: the shortest collision-free path between pairs of goals
   (and the start), straight when visible, else MGA + RCA (:mod:`.legs`). By default
   (``planning.pairs: lazy``) only the legs the tour search needs are planned: every pair
   has a lower bound, exact legs replace bounds where the tour uses them (:mod:`.lazy`);
   ``all`` plans every pair. Legs are planned in batches in this process, in worker
   processes or on a Ray cluster (:mod:`.executor`; the answer does not depend on which);
3. TSP strategy: a Hopfield-Tank network over the pairwise lengths, repaired and
   polished (:mod:`.tsp`), expanded into the closed tour (:mod:`.tour`);
4. independent verification of every path with python-fcl against the original,
   un-grown obstacles (:mod:`.verify`): every planned pair path (with ``all``, the
   straight ones too) and the assembled tour.

Time budget (``planning.time_budget``, or an explicit ``deadline``): the stages check
it as they go. Running out during the pairwise paths (stages 1-2) FAILS with
:class:`~.errors.BudgetExceeded` — without every leg there is no tour. The TSP (stage 3)
is an anytime search: when the budget runs out there, the best tour found so far is
kept (a valid closed tour over collision-free legs, perhaps not the shortest) and the
result is MARKED: ``PlanResult.budget_hit`` is true, ``to_json()["budget_hit"]`` too,
and a warning says so. Verification (stage 4) always runs to the end, since no
unverified tour may leave the planner; it is fast (python-fcl GJK per segment: about
0.1-0.2 s for the 780 pair paths of bench.scenegen.generate_scene(40, 40, 'shelf', seed=1)).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.errors import BudgetExceeded, InputError, UnreachableError, VerificationError
from ..base.params import Params
from ..base.progress import ProgressFn, Reporter
from ..legs.avoidance import PairPath
from ..legs.cache import LegCache
from ..legs.executor import LegExecutor
from ..legs.leg import PairwiseResult, plan_leg, prepare_scene, summarise
from ..tour.tour import Tour, build_tour
from ..tour.tsp import insert_cheapest
from ..world.geometry import ConvexPolyhedron
from ..world.scene import Scene, scene_from_parts
from .lazy import close_blocked_legs, lazy_tour_search, lower_bounds, visibility
from .verify import Verifier


@dataclass
class PlanResult:
    """Everything one plan produced; ``to_json`` gives the INTERFACE.md object."""

    goals: np.ndarray
    start: np.ndarray | None
    pair_lengths: np.ndarray
    pair_paths: dict[tuple[int, int], np.ndarray]
    tour: Tour
    timing: dict[str, float]
    pairwise: PairwiseResult
    verified: bool
    warnings: list[str] = field(default_factory=list)
    budget_hit: bool = False
    pair_computed: np.ndarray | None = None
    reuse: dict[str, Any] | None = None

    @property
    def computed(self) -> np.ndarray:
        """(n, n) bool: which goal pairs were planned (all of them unless the search was lazy)."""
        if self.pair_computed is not None:
            return self.pair_computed
        return np.ones(self.pair_lengths.shape, dtype=bool)

    @property
    def order(self) -> list[int]:
        """Visiting order of the goals (a permutation of 0..n-1)."""
        return list(self.tour.order)

    @property
    def tour_length(self) -> float:
        """Length of the tour (closed, or open without the return leg: ``tour.open``)."""
        return float(self.tour.length)

    @property
    def tour_path(self) -> np.ndarray:
        """The tour as points: first equal to last when closed, ending at the last goal
        visited when open."""
        return self.tour.path

    @property
    def open(self) -> bool:
        """The tour is open (no return leg)."""
        return bool(self.tour.open)

    def to_json(self) -> dict[str, Any]:
        """The ``pathcoord plan --json`` object (keys of docs/INTERFACE.md, plus details)."""
        n = len(self.goals)
        comp = self.computed
        L = self.pair_lengths
        lengths = [
            [float(L[i, j]) if comp[i, j] and math.isfinite(float(L[i, j])) else None for j in range(n)]
            for i in range(n)
        ]
        paths: dict[str, Any] = {}
        for i, j in zip(*np.nonzero(np.triu(comp, 1))):
            i, j = int(i), int(j)
            p = self.pair_paths.get((i, j))
            if p is not None:
                paths[f"{i}-{j}"] = np.asarray(p).tolist()
            elif math.isfinite(float(L[i, j])):  # a visible pair: the straight segment
                paths[f"{i}-{j}"] = [self.goals[i].tolist(), self.goals[j].tolist()]
        out: dict[str, Any] = {
            "goals": self.goals.tolist(),
            "pair_lengths": lengths,
            "pair_computed": comp.astype(bool).tolist(),
            "pair_paths": paths,
            "order": self.order,
            "tour_length": self.tour_length,
            "tour_path": np.asarray(self.tour_path).tolist(),
            "open": self.open,
            "leg_lengths": [float(x) for x in self.tour.leg_lengths],
            "timing": {k: round(float(v), 6) for k, v in self.timing.items()},
            "start": None if self.start is None else np.asarray(self.start).tolist(),
            "tsp": _jsonable(self.tour.stages),
            "pairwise": _jsonable(self.pairwise.stats),
            "verified": self.verified,
            "budget_hit": self.budget_hit,
            "warnings": list(self.warnings),
        }
        if self.reuse is not None:
            out["reuse"] = self.reuse
        return out

    def summary(self) -> str:
        """A short human-readable summary (what the CLI prints)."""
        st = self.tour.stages
        ps = self.pairwise.stats
        lz = ps.get("lazy")
        lines = [
            f"goals: {len(self.goals)}" + (("  (tour starts at the start position)" if self.open
                                            else "  (tour starts and ends at the start position)")
                                           if self.start is not None else ""),
            f"legs planned: {ps.get('pairs', 0)} of {ps.get('pairs_total', ps.get('pairs', 0))} pairs"
            f"  straight: {ps.get('straight', 0)}"
            f"  bent (MGA+RCA): {ps.get('bent', 0)}"
            f"  unreachable: {ps.get('unreachable', 0)}",
            f"search: {ps.get('mode', 'all')}"
            + (f" ({lz['rounds']} rounds, {lz['bent_planned']} of {ps.get('blocked', 0)} blocked legs planned)"
               if lz else "")
            + f", legs on {ps.get('executor', 'in-process')}",
            *([f"legs reused: {ps['reused']}  planned: {ps['planned']}  (blocked legs through the leg cache)"]
              if ps.get("reused") else []),
            f"order: {' '.join(str(i) for i in self.order)}",
            f"tour length: {self.tour_length:.9g}" + ("  (open: no return leg)" if self.open else ""),
        ]
        if st:
            raw = st.get("raw_length")
            parts = [f"solver {st.get('solver')}"]
            if raw is not None:
                parts.append(f"raw Hopfield {raw:.6g} ({'valid' if st.get('raw_valid') else 'invalid'})")
            elif st.get("raw_valid") is False:
                frac = st.get("raw_valid_fraction")
                parts.append("raw Hopfield state not a valid tour"
                             + (f" ({frac:.0%} of restarts valid)" if isinstance(frac, int | float) else ""))
            if isinstance(st.get("hopfield"), str) and st["hopfield"] != "ran":
                parts.append(f"hopfield {st['hopfield']}")
            if st.get("repaired_length") is not None:
                kind = st.get("initial", "hopfield")
                label = "repaired" if kind == "hopfield" else f"{kind} first tour"
                parts.append(f"{label} {st['repaired_length']:.6g}")
            if st.get("polished_length") is not None:
                parts.append(f"polished {st['polished_length']:.6g}")
            lines.append("tsp: " + ", ".join(parts))
        lines.append("timing: " + ", ".join(f"{k} {v:.3f}s" for k, v in self.timing.items()))
        lines.append(f"verified with python-fcl: {'yes' if self.verified else 'skipped'}")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def _jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (and nested containers) to plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def check_goal_count(n: int, params: Params) -> None:
    """Refuse a goal list longer than ``planning.max_goals`` at once (InputError naming the
    count and the parameter), before any work that grows with it."""
    limit = params["planning.max_goals"]
    if n > limit:
        raise InputError(f"{n} goals are more than planning.max_goals = {limit}; plan them in parts "
                         f"or raise planning.max_goals")


def _check_deadline(deadline: float | None, stage: str) -> None:
    if deadline is not None and time.monotonic() > deadline:
        raise BudgetExceeded(f"time budget exceeded during {stage}")


def plan(scene: Scene, params: Params | None = None, deadline: float | None = None,
         trace: dict[tuple[int, int], list] | None = None, progress: ProgressFn | None = None,
         cache: LegCache | None = None) -> PlanResult:
    """Plan the closed tour of ``scene`` (the pipeline of the module docstring).

    ``deadline`` is a ``time.monotonic()`` value; when ``None`` it is derived from
    ``planning.time_budget`` (0 = unlimited). ``trace`` maps goal pairs ``(i, j)`` to a
    list that receives the MGA's generations for that pair (``--trace-mga``).
    ``progress`` receives a :class:`~.progress.Progress` at every stage and after every
    chunk of legs; raising :class:`~.errors.PlanCanceled` from it cancels the plan.
    ``cache`` (a :class:`~.legcache.LegCache`, e.g. the node's, or one built from an
    earlier result by ``pathcoord plan --reuse``) answers the blocked legs that provably
    stay shortest after the change since its last plan, whichever legs the search asks
    for (all pairs or the lazy search's subsets); only the others are planned, and the
    cache then holds them too. ``pairwise.reused`` / ``pairwise.planned`` of the result's
    statistics count them (visible pairs are straight segments, neither);
    ``pairwise.cache`` says what the obstacle diff kept and dropped. Raises
    :class:`~.errors.BudgetExceeded` when the budget runs out and
    :class:`~.errors.PlanningError` when goals cannot reach each other.
    """
    params = params if params is not None else Params()
    check_goal_count(len(scene.goals), params)
    t_begin = time.monotonic()
    if deadline is None and params["planning.time_budget"] > 0:
        deadline = t_begin + params["planning.time_budget"]
    timing: dict[str, float] = {}
    warnings = list(scene.warnings)
    report = Reporter(progress, t_begin)

    t0 = time.monotonic()
    world = scene.world()
    goals = np.asarray(scene.goals, dtype=float)
    n = len(goals)
    points = goals if scene.start is None else np.vstack([goals, np.asarray(scene.start, float)[None]])
    timing["configuration_space"] = time.monotonic() - t0

    report("configuration_space")

    t0 = time.monotonic()
    m = len(points)
    start_index = None if scene.start is None else n
    first = start_index if start_index is not None else (None if params["tour.open"] else 0)
    vis = visibility(world, points)
    iu = np.triu_indices(m, 1)
    n_pairs, n_visible = len(iu[0]), int(np.count_nonzero(vis[iu]))
    blocked = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(~vis, 1)))]
    lazy = params["planning.pairs"] == "lazy" and m > 3
    report("legs", legs_done=n_visible, legs_total=n_visible if lazy else n_pairs)
    lz = None
    tsp_res = None
    t_tsp = 0.0
    prepared = prepare_scene(world)
    # The blocked legs go through a leg cache always (a fresh one when none is given), so
    # that the result can say what a later --reuse needs and counts reused / planned legs
    # the same way.
    cache = cache if cache is not None else LegCache()
    cache.update(prepared, params, frame_id=scene.frame_id, robot_radius=scene.robot_radius)
    cache.retain(points)
    open_ = bool(params["tour.open"])
    # a replan's warm start: the previous tour over the points still there (not when the
    # tour is solved exactly, Held-Karp needs no start; nor without a polish to run from it)
    fresh = (params["tsp.solver"] == "held_karp" or m <= max(params["tsp.exact_below"], 3)
             or params["tsp.polish"] == "none")
    warm = cache.previous_tour(points, open_) if params["tsp.warm_start"] and not fresh else None
    with LegExecutor(prepared, points, params, deadline=deadline, reporter=report, traces=trace) as ex:
        def plan_fn(prs: list[tuple[int, int]]) -> dict[tuple[int, int], PairPath]:
            return cache.serve(points, prs, ex.plan, reporter=report, force=list(trace or ()))

        if lazy:
            D = lower_bounds(world, points, vis)
            computed = vis.copy()
            lz = lazy_tour_search(D, computed, plan_fn, params, first=first, deadline=deadline,
                                  reporter=report, force=list(trace or ()), initial_order=warm)
            legs = dict(lz.legs)
            t_tsp = lz.stats["time_s"]["tsp"]
            if lz.unreachable_used:
                # the tour cannot avoid a pair without a path: plan every pair, so that the
                # error names the goals exactly as planning all pairs would
                rest = [pr for pr in blocked if not computed[pr]]
                report("legs", legs_total=report.legs_total + len(rest))
                legs.update(plan_fn(rest))
                computed[:] = True
            else:
                tsp_res = lz.tsp
        else:
            computed = np.ones((m, m), dtype=bool)
            legs = plan_fn(blocked)
        where = ex.description
    # the planned blocked legs made a metric over the computed legs: a leg longer than the
    # path through other points is replaced by that path
    t1 = time.monotonic()
    P = np.asarray(points, float)
    L = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2) if lz is None else lz.lengths
    for (i, j), pp in legs.items():
        L[i, j] = L[j, i] = pp.length
    served = {k: legs[k].points for k in cache.reused_verified if k in legs}
    # reused legs read from an earlier result's JSON (checked in full below)
    served_any = {k for k in cache.reused_from_file if k in legs}
    closed = close_blocked_legs(points, legs, L, computed)
    t_close = time.monotonic() - t1
    pw = summarise(m, legs, prepared.built_graph(params),
                   timing={"legs": t1 - t0 - t_tsp, "closure": t_close})
    pw.stats["closure"] = closed
    for (i, j), pp in legs.items():
        L[i, j] = L[j, i] = pp.length
    np.fill_diagonal(L, 0.0)
    pw.lengths = L
    pw.stats.update({
        "mode": "lazy" if lazy else "all", "pairs_total": n_pairs, "blocked": len(blocked),
        "pairs": n_visible + len(legs), "straight": n_visible + pw.stats["straight"],
        "executor": where, "workers": ex.workers,
    })
    if lz is not None:
        pw.stats["lazy"] = lz.stats
    pw.stats["reused"] = cache.reused
    pw.stats["planned"] = cache.planned
    pw.stats["cache"] = dict(cache.last_update)
    timing["pairwise"] = time.monotonic() - t0 - t_tsp
    _check_deadline(deadline, "pairwise paths")

    t0 = time.monotonic()
    report("tsp")
    initial = None
    if warm is not None and tsp_res is None:
        initial = insert_cheapest(L, warm, open_, first)
    tour = build_tour(points, L, pw.paths, params, start_index=start_index, deadline=deadline, tsp=tsp_res,
                      initial_order=initial)
    if warm is not None:
        tour.stages["warm_start"] = {"previous_points": len(warm), "inserted": m - len(warm)}
    cache.remember_tour(points, tour.node_cycle, open_)
    timing["tsp"] = time.monotonic() - t0 + t_tsp
    budget_hit = bool(tour.stages.get("deadline_hit", False))
    if budget_hit:
        warnings.append("the time budget ran out during the TSP search: the tour is the best one found "
                        "by then (valid and verified, perhaps not the shortest)")

    report("verify", best_length=tour.length)
    verified = False
    if params["planning.verify"]:
        t0 = time.monotonic()
        verifier = Verifier(scene.obstacles, clearance=scene.robot_radius,  # its own, looser tol
                            meshes=scene.meshes)
        checked: dict[Any, np.ndarray] = dict(pw.paths)
        if not lazy:  # every pair path, the straight ones too (lazy: the planned legs and the tour)
            Pm = np.asarray(points, float)
            for i, j in zip(*np.nonzero(np.triu(vis, 1))):
                checked.setdefault((int(i), int(j)), Pm[[i, j]])
        # A leg reused unchanged from the cache passed this check when it was planned, against
        # every obstacle still here but the added (or moved) ones: it is checked against those.
        again = {k: checked.pop(k) for k, pts in served.items()
                 if k in checked and legs[k].points is pts and cache.added_names is not None}
        bad = verifier.verify_paths({**checked, "tour": tour.path})
        if again and cache.added_names and not bad:
            names = set(cache.added_names)
            added = Verifier([o for o in scene.obstacles if o.name in names], clearance=scene.robot_radius,
                             tol=verifier.tol,
                             meshes={k: v for k, v in (scene.meshes or {}).items() if k in names})
            bad = added.verify_paths(again)
        if bad:
            cache.clear()  # a leg that fails the check must not be reused
            from_file = sorted({v.key for v in bad if isinstance(v.key, tuple) and v.key in served_any})
            if from_file:   # not a planner bug: a leg the caller handed in (pathcoord plan --reuse)
                raise InputError(f"the reused leg {from_file[0]} (from the earlier result) fails the "
                                 f"independent fcl check: {bad[0]}; plan without reusing it")
            raise VerificationError(_violation_text(bad))
        # the stored legs just checked (a closure's path through other points is not stored)
        cache.mark_verified(points, [k for k, pp in legs.items() if pp.method != "closure"])
        verified = True
        pw.stats["verify_reused_against_added"] = len(again)
        timing["verify"] = time.monotonic() - t0
    timing["total"] = time.monotonic() - t_begin
    report("done")

    goal_paths = {k: v for k, v in pw.paths.items() if k[0] < n and k[1] < n}
    reuse = cache.to_json()
    reuse["methods"] = {f"{i}-{j}": pp.method for (i, j), pp in sorted(legs.items()) if j < n}
    reuse["legs"] = {f"{i}-{j}": {"length": pp.length if math.isfinite(pp.length) else None,
                                  "path": None if pp.points is None else np.asarray(pp.points).tolist(),
                                  "method": pp.method}
                     for (i, j), pp in sorted(legs.items()) if j >= n}
    reuse["tour"] = {"cycle": [int(x) for x in tour.node_cycle], "open": open_}
    return PlanResult(goals=goals, start=None if scene.start is None else np.asarray(scene.start, float),
                      pair_lengths=pw.lengths[:n, :n].copy(), pair_paths=goal_paths, tour=tour,
                      timing=timing, pairwise=pw, verified=verified, warnings=warnings,
                      budget_hit=budget_hit, pair_computed=computed[:n, :n].copy(), reuse=reuse)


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
                 params: Params, deadline: float | None = None,
                 progress: ProgressFn | None = None, meshes: Mapping[str, Any] | None = None,
                 cache: LegCache | None = None) -> PlanResult:
    """Plan from in-memory parts (what the node holds): validates them as a scene first
    (after refusing more than ``planning.max_goals`` goals). ``meshes``: original meshes
    of decomposed obstacles by name (verification); ``cache``: the node's
    :class:`~.legcache.LegCache` of its last plan (see :func:`plan`)."""
    check_goal_count(len(goals) if hasattr(goals, "__len__") else 0, params)
    scene = scene_from_parts(frame_id=params["frame_id"], robot_radius=params["robot_radius"],
                             obstacles=list(obstacles), goals=goals, start=start, meshes=meshes)
    return plan(scene, params, deadline=deadline, progress=progress, cache=cache)


def plan_single_path(obstacles: Sequence[ConvexPolyhedron], p: np.ndarray, q: np.ndarray, params: Params,
                     deadline: float | None = None,
                     meshes: Mapping[str, Any] | None = None) -> tuple[float, np.ndarray]:
    """The shortest collision-free path from ``p`` to ``q`` (what ``plan_path`` serves).

    Validates both points like goals (finite, outside every grown obstacle), then runs
    the same MGA + RCA as a tour edge. Returns ``(length, points (k, 3))``; raises
    :class:`~.errors.InputError` for bad points and :class:`~.errors.PlanningError`
    when no path exists.
    """
    if deadline is None and params["planning.time_budget"] > 0:
        deadline = time.monotonic() + params["planning.time_budget"]
    scene = scene_from_parts(frame_id=params["frame_id"], robot_radius=params["robot_radius"],
                             obstacles=list(obstacles), goals=np.vstack([p, q]), start=None, meshes=meshes)
    # scene.world() is the content-cached prepared scene's world: repeated queries on one
    # obstacle set reuse its seeding graph
    pp = plan_leg(prepare_scene(scene.world()), scene.goals[0], scene.goals[1], params, deadline=deadline)
    if pp.points is None:
        raise UnreachableError("no collision-free path exists between the two poses")
    if params["planning.verify"]:
        verifier = Verifier(scene.obstacles, clearance=scene.robot_radius, meshes=scene.meshes)
        bad = verifier.verify_paths({(0, 1): pp.points})
        if bad:
            raise VerificationError(_violation_text(bad))
    return pp.length, pp.points

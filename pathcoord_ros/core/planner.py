"""The Path Coordinator pipeline: scene in, closed tour out.

This is the one function the ROS node and the ``pathcoord`` command line both call, so
that both plan a scene the same way:

1. configuration space: every obstacle grown by ``robot_radius`` (:mod:`.world`);
2. obstacle-avoidance strategy: the shortest collision-free path between every pair of
   goals (and the start), straight when visible, else MGA + RCA (:mod:`.pairwise`);
3. TSP strategy: a Hopfield-Tank network over the pairwise lengths, repaired and
   polished (:mod:`.tsp`), expanded into the closed tour (:mod:`.tour`);
4. independent verification of every path with python-fcl against the original,
   un-grown obstacles (:mod:`.verify`): every pair path and the assembled tour.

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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import BudgetExceeded, InputError, UnreachableError, VerificationError
from .geometry import ConvexPolyhedron
from .legs import plan_legs, prepare_scene
from .pairwise import PairwiseResult, shortest_path, summarise
from .params import Params
from .progress import ProgressFn, Reporter
from .scene import Scene, scene_from_parts
from .tour import Tour, build_tour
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
        """The ``pathcoord plan --json`` object (keys of shared/INTERFACE.md, plus details)."""
        n = len(self.goals)
        lengths = [
            [None if not math.isfinite(float(self.pair_lengths[i, j])) else float(self.pair_lengths[i, j])
             for j in range(n)]
            for i in range(n)
        ]
        paths = {f"{i}-{j}": np.asarray(p).tolist() for (i, j), p in sorted(self.pair_paths.items())
                 if i < j < n}
        out: dict[str, Any] = {
            "goals": self.goals.tolist(),
            "pair_lengths": lengths,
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
        return out

    def summary(self) -> str:
        """A short human-readable summary (what the CLI prints)."""
        st = self.tour.stages
        lines = [
            f"goals: {len(self.goals)}" + (("  (tour starts at the start position)" if self.open
                                            else "  (tour starts and ends at the start position)")
                                           if self.start is not None else ""),
            f"pairs: {self.pairwise.stats.get('pairs', 0)}  straight: {self.pairwise.stats.get('straight', 0)}"
            f"  bent (MGA+RCA): {self.pairwise.stats.get('bent', 0)}"
            f"  unreachable: {self.pairwise.stats.get('unreachable', 0)}",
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
            if st.get("repaired_length") is not None:
                parts.append(f"repaired {st['repaired_length']:.6g}")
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
         trace: dict[tuple[int, int], list] | None = None, progress: ProgressFn | None = None) -> PlanResult:
    """Plan the closed tour of ``scene`` (the pipeline of the module docstring).

    ``deadline`` is a ``time.monotonic()`` value; when ``None`` it is derived from
    ``planning.time_budget`` (0 = unlimited). ``trace`` maps goal pairs ``(i, j)`` to a
    list that receives the MGA's generations for that pair (``--trace-mga``).
    ``progress`` receives a :class:`~.progress.Progress` at every stage and after every
    chunk of legs; raising :class:`~.errors.PlanCanceled` from it cancels the plan.
    Raises :class:`~.errors.BudgetExceeded` when the budget runs out and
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
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
    report("legs", legs_done=0, legs_total=len(pairs))
    legs = plan_legs(prepare_scene(world), points, pairs, params, deadline=deadline, reporter=report,
                     traces=trace)
    pw = summarise(m, legs, timing={"legs": time.monotonic() - t0})
    timing["pairwise"] = time.monotonic() - t0
    _check_deadline(deadline, "pairwise paths")

    t0 = time.monotonic()
    report("tsp")
    start_index = None if scene.start is None else n
    tour = build_tour(points, pw.lengths, pw.paths, params, start_index=start_index, deadline=deadline)
    timing["tsp"] = time.monotonic() - t0
    budget_hit = bool(tour.stages.get("deadline_hit", False))
    if budget_hit:
        warnings.append("the time budget ran out during the TSP search: the tour is the best one found "
                        "by then (valid and verified, perhaps not the shortest)")

    report("verify", best_length=tour.length)
    verified = False
    if params["planning.verify"]:
        t0 = time.monotonic()
        verifier = Verifier(scene.obstacles, clearance=scene.robot_radius)  # its own, looser tol
        bad = verifier.verify_paths({**pw.paths, "tour": tour.path})
        if bad:
            raise VerificationError(_violation_text(bad))
        verified = True
        timing["verify"] = time.monotonic() - t0
    timing["total"] = time.monotonic() - t_begin
    report("done")

    goal_paths = {k: v for k, v in pw.paths.items() if k[0] < n and k[1] < n}
    return PlanResult(goals=goals, start=None if scene.start is None else np.asarray(scene.start, float),
                      pair_lengths=pw.lengths[:n, :n].copy(), pair_paths=goal_paths, tour=tour,
                      timing=timing, pairwise=pw, verified=verified, warnings=warnings,
                      budget_hit=budget_hit)


def _violation_text(bad: Sequence[Any]) -> str:
    more = f" (and {len(bad) - 1} more violations)" if len(bad) > 1 else ""
    return f"independent fcl check failed: {bad[0]}{more} (planner bug; please report)"


def verify_tour_path(obstacles: Sequence[ConvexPolyhedron], robot_radius: float, path: np.ndarray,
                     tol: float | None = None) -> None:
    """Check one tour polyline with python-fcl against the ORIGINAL obstacles (clearance
    ``robot_radius``); raise :class:`~.errors.VerificationError` on any violation.

    What the node runs before publishing a tour that ``plan`` did not verify (with
    ``planning.verify`` false), so that no published tour skips the independent check."""
    bad = Verifier(list(obstacles), clearance=robot_radius, tol=tol).verify_paths({"tour": path})
    if bad:
        raise VerificationError(_violation_text(bad))


def plan_request(obstacles: Sequence[ConvexPolyhedron], goals: np.ndarray, start: np.ndarray | None,
                 params: Params, deadline: float | None = None,
                 progress: ProgressFn | None = None) -> PlanResult:
    """Plan from in-memory parts (what the node holds): validates them as a scene first
    (after refusing more than ``planning.max_goals`` goals)."""
    check_goal_count(len(goals) if hasattr(goals, "__len__") else 0, params)
    scene = scene_from_parts(frame_id=params["frame_id"], robot_radius=params["robot_radius"],
                             obstacles=list(obstacles), goals=goals, start=start)
    return plan(scene, params, deadline=deadline, progress=progress)


def plan_single_path(obstacles: Sequence[ConvexPolyhedron], p: np.ndarray, q: np.ndarray, params: Params,
                     deadline: float | None = None) -> tuple[float, np.ndarray]:
    """The shortest collision-free path from ``p`` to ``q`` (what ``plan_path`` serves).

    Validates both points like goals (finite, outside every grown obstacle), then runs
    the same MGA + RCA as a tour edge. Returns ``(length, points (k, 3))``; raises
    :class:`~.errors.InputError` for bad points and :class:`~.errors.PlanningError`
    when no path exists.
    """
    scene = scene_from_parts(frame_id=params["frame_id"], robot_radius=params["robot_radius"],
                             obstacles=list(obstacles), goals=np.vstack([p, q]), start=None)
    if deadline is None and params["planning.time_budget"] > 0:
        deadline = time.monotonic() + params["planning.time_budget"]
    pp = shortest_path(scene.world(), scene.goals, 0, 1, params, deadline=deadline)
    if pp.points is None:
        raise UnreachableError("no collision-free path exists between the two poses")
    if params["planning.verify"]:
        verifier = Verifier(scene.obstacles, clearance=scene.robot_radius)
        bad = verifier.verify_paths({(0, 1): pp.points})
        if bad:
            raise VerificationError(_violation_text(bad))
    return pp.length, pp.points

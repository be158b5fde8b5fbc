"""The request handlers of the node: ``plan_tour`` (and the plan behind ``compute_tour``)
and ``plan_path``.

One tour request goes through named steps, each a method below:

1. *admit*: refused at once when the node is not active or shutting down (NOT_ACTIVE,
   SHUTTING_DOWN), or a field is unusable (INVALID_REQUEST); one plan at a time (BUSY,
   or, for a preempting goal, the running plan is canceled first);
2. *world*: with a non-zero ``min_obstacles_stamp``, wait (``obstacles_wait``) until an
   obstacles message that new has been taken in (else STALE_OBSTACLES); wait while a mesh
   of the set is being decomposed (an action as long as the decompositions run, with
   their progress as feedback, its plan's budget counted from the end of that wait; a
   service up to ``obstacles_wait`` within its budget, else STALE_OBSTACLES naming the
   meshes); take the snapshot; fail while a marker of the set is rejected
   (OBSTACLE_REJECTED: a failed decomposition names the obstacle and the step);
3. *amend*: the request's goals, start (tf-transformed into ``frame_id``, else TF_ERROR),
   budget and ``open_tour``;
4. *plan* in a worker thread under the request's :class:`~.planning.PlanStop`, verified;
5. *answer*: publish and answer, or answer the failure's code (and clear the latched tour).

:class:`RequestSteps` holds the steps every tour request shares (1, 2, 4 and the failure's
answer); :class:`TourRequests` adds the single tour's (3, 5), and
:class:`~.fleet_requests.FleetRequests` a fleet's (``compute_fleet_tour``).
"""

from __future__ import annotations

import math
import re
import time
import traceback
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from std_msgs.msg import Header

from ..core.base.errors import (
    BudgetExceeded,
    InputError,
    InvalidStartError,
    PlanCanceled,
    PlanningError,
    VerificationError,
)
from ..core.base.params import Params
from ..core.base.progress import Progress
from ..core.coordinator import planner
from ..core.legs.cache import LegCache
from . import conversions as conv
from . import tour_answer as answer
from .failures import save_failure
from .inputs import Snapshot, held_goals, held_start
from .planning import PlanStop, run_plan
from .qos import incompatible_publishers
from .tour_answer import InvalidRequestError, NodeStopped, ObstacleRejectedError, StaleObstaclesError
from .transforms import TransformUnavailable

ALREADY_RUNNING = "a plan is already running; call plan_tour again when it has finished"
#: Seconds a preempting goal waits for the plan it canceled to hand back the slot.
PREEMPT_WAIT_S = 5.0


def _stamp_text(t: Time) -> str:
    return f"{t.sec}.{t.nanosec:09d}"


class RequestSteps:
    """The steps every tour request of a node shares (the module docstring's 1, 2, 4 and the
    failure's answer): ``node`` is the :class:`~.node.PathCoordinator` (its ``parameters``,
    ``store``, ``slot`` and ``stopped()`` are used). A request kind gives its own steps:
    :meth:`_amend` (the request's fields into the snapshot), :meth:`_plan_verified` (the
    plan, in the worker thread), :meth:`_describe` (the plan's log line), :meth:`_succeed`
    (publish and answer) and :meth:`_clear_outputs` (after a failure)."""

    #: The request's name in saved failure scenes.
    KIND = "plan_tour"

    def __init__(self, node: Any) -> None:
        self.node = node
        self.log = node.get_logger()

    # ------------------------------------------------------------------ the steps of a kind
    def _amend(self, request: Any, snap: Snapshot) -> Snapshot:
        raise NotImplementedError

    def _plan_verified(self, snap: Snapshot, stop: PlanStop, progress: Callable[[Progress], None] | None) -> Any:
        raise NotImplementedError

    def _describe(self, snap: Snapshot) -> str:
        raise NotImplementedError

    def _succeed(self, out: Any, result: Any, snap: Snapshot, elapsed: float, what: str) -> None:
        raise NotImplementedError

    def _clear_outputs(self) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ the shared steps
    def serve(self, request: Any, out: Any, what: str, stop: PlanStop | None = None,
              progress: Callable[[Progress], None] | None = None, on_poll: Callable[[], None] | None = None,
              preempt: bool = False, patient: bool = False) -> Any:
        """Plan one tour request (PlanTour request or ComputeTour goal) into ``out`` (the
        response or result) through the steps of the module docstring; ``patient`` (an
        action): wait for the world's mesh decompositions as long as they run."""
        t0 = time.monotonic()
        stop = stop or PlanStop()
        try:
            self._admit(request)
        except (NodeStopped, InvalidRequestError) as e:
            self.log.warn(f"{what} refused ({answer.CODE_NAMES[answer.error_code_of(e)]}): {e}")
            return answer.fill_failure(out, answer.error_code_of(e), str(e), time.monotonic() - t0)
        taken = (self.node.slot.take_preempting(stop, f"preempted by a new {what} goal", PREEMPT_WAIT_S)
                 if preempt else self.node.slot.try_take(stop))
        if not taken:
            self.log.warn(f"{what} refused: {ALREADY_RUNNING}")
            return answer.fill_failure(out, answer.BUSY, ALREADY_RUNNING, time.monotonic() - t0)
        snap: Snapshot | None = None
        try:
            end = None if patient else t0 + self._wait_limit(request.time_budget)
            snap, waited = self._world(request, stop, on_poll, progress, end)
            snap = self._amend(request, snap)
            stop.deadline = self._deadline(t0 + (waited if patient else 0.0), snap.params)
            result = self._plan(snap, stop, progress, on_poll, what)
            self._succeed(out, result, snap, time.monotonic() - t0, what)
        except Exception as e:  # noqa: BLE001 - every failure becomes an answer
            self._fail(out, e, snap, time.monotonic() - t0, what)
        finally:
            self.node.slot.release(stop)
            self.node.heap.request()  # the plan's freed memory back to the system (ros/heap.py)
        return out

    def _admit(self, request: Any) -> None:
        """Refuse a request the node cannot take now, or whose fields are unusable."""
        stopped = self.node.stopped()
        if stopped is not None:
            raise NodeStopped(f"refused: {stopped[0]}", stopped[1])
        tb = request.time_budget
        if not math.isfinite(tb) or tb < 0:
            raise InvalidRequestError(f"time_budget must be >= 0 seconds (0: the node's planning.time_budget), "
                                      f"got {tb!r}")
        st = request.min_obstacles_stamp
        if st.sec < 0 or st.nanosec >= 1_000_000_000:
            raise InvalidRequestError(f"min_obstacles_stamp {st.sec} s {st.nanosec} ns is not a valid time")

    def _wait_limit(self, time_budget: float = 0.0) -> float:
        """How long a service waits for the world's decompositions: ``obstacles_wait``, within
        the request's ``time_budget`` (0: the node's ``planning.time_budget``; 0 there: none)."""
        wait = float(self.node.parameters.value("obstacles_wait"))
        budget = float(time_budget) or float(self.node.parameters.params()["planning.time_budget"])
        return min(wait, budget) if budget > 0 else wait

    def _world(self, request: Any, stop: PlanStop, on_poll: Callable[[], None] | None,
               progress: Callable[[Progress], None] | None = None,
               end: float | None = None) -> tuple[Snapshot, float]:
        """The obstacles the caller meant (waiting for ``min_obstacles_stamp``, then for the
        set's decompositions until ``end``, a ``time.monotonic()`` instant; None: as long as
        they run), snapshot taken, and the seconds spent waiting for decompositions."""
        want = request.min_obstacles_stamp
        if conv.stamp_ns(want) > 0:
            wait = float(self.node.parameters.value("obstacles_wait"))

            def interrupted() -> bool:
                if on_poll is not None:
                    on_poll()
                return stop.canceled

            if not self.node.store.wait_for_stamp(want, wait, interrupted):
                if stop.canceled:
                    raise stop.error()
                held = self.node.store.obstacles_stamp()
                raise StaleObstaclesError(
                    f"the newest obstacles message taken in is stamped {_stamp_text(held)}, older than "
                    f"min_obstacles_stamp {_stamp_text(want)}; none newer arrived on "
                    f"{self.node.resolve_topic_name('obstacles')} within obstacles_wait ({wait:g} s)")
        snap, waited = self.complete_snapshot(stop, on_poll, progress, end)
        snap = self._qos_note(snap)
        if snap.rejected:
            raise ObstacleRejectedError(
                f"{len(snap.rejected)} obstacle marker(s) of the current set were rejected, so a plan would "
                f"ignore them: " + "; ".join(snap.rejected)
                + "; publish them again corrected, or delete them")
        return snap, waited

    def complete_snapshot(self, stop: PlanStop, on_poll: Callable[[], None] | None,
                          progress: Callable[[Progress], None] | None, end: float | None) -> tuple[Snapshot, float]:
        """The snapshot of a complete world (no mesh decomposition pending), waiting until
        ``end`` (None: as long as they run) with the decompositions' progress as ``progress``
        events; StaleObstaclesError naming the meshes when ``end`` comes first. Also returns
        the seconds waited."""
        t0 = time.monotonic()
        store, p = self.node.store, self.node.parameters

        def report(waiting: list[Any]) -> None:
            if progress is not None:
                w = waiting[0]
                more = f" (and {len(waiting) - 1} more meshes)" if len(waiting) > 1 else ""
                progress(Progress(f"decomposing obstacle {w.name!r}: {w.stage} ({100 * w.fraction:.0f} %){more}",
                                  elapsed=time.monotonic() - t0))

        def interrupted() -> bool:
            if on_poll is not None:
                on_poll()
            return stop.canceled

        while True:
            if not store.wait_until_complete(None if end is None else max(0.0, end - time.monotonic()),
                                             interrupted, report):
                if stop.canceled:
                    raise stop.error()
                raise StaleObstaclesError(
                    "the obstacle set is not complete: " + "; ".join(w.text() for w in store.pending())
                    + f"; waited {time.monotonic() - t0:.3g} s (obstacles_wait, within the time budget); "
                      f"plans are made once it has ended (compute_tour waits for it, with its progress as feedback)")
            snap = store.snapshot(p.params(), float(p.value("start_timeout")), p.mesh_options())
            if not snap.pending:  # else a newer message brought a mesh meanwhile: wait for it too
                return snap, time.monotonic() - t0

    def _request_goals(self, request: Any, snap: Snapshot) -> dict[str, Any]:
        """The snapshot's changes for the request's goals: when it has any, they replace the
        topic's (validated as one unit, transformed when in another frame); else the
        topic's, or the typed error why there are none."""
        if len(request.goals.poses):
            frame, lookup = self.node.parameters.frame, self.node.store.transformer.lookup
            return {"goals": conv.pose_array_to_goals(request.goals, frame, "the request's goals", lookup),
                    "goals_error": None}
        return {"goals": held_goals(snap, self.node.resolve_topic_name("goals"))}

    @staticmethod
    def _budget_values(request: Any) -> dict[str, Any]:
        """The request's time budget as a parameter value (> 0; 0 keeps the node's)."""
        return {"planning.time_budget": float(request.time_budget)} if request.time_budget != 0.0 else {}

    @staticmethod
    def _deadline(t0: float, params: Params) -> float | None:
        """The plan's deadline: ``planning.time_budget`` from the request's arrival."""
        budget = float(params["planning.time_budget"])
        return t0 + budget if budget > 0 else None

    def _hard_deadline(self, deadline: float | None) -> float | None:
        grace = float(self.node.parameters.value("budget_grace"))
        return deadline + grace if deadline is not None and grace > 0 else None

    def _plan(self, snap: Snapshot, stop: PlanStop, progress: Callable[[Progress], None] | None,
              on_poll: Callable[[], None] | None, what: str) -> Any:
        self.log.info(f"{what}: {self._describe(snap)}; obstacles stamped {_stamp_text(snap.obstacles_stamp)}")
        return run_plan(lambda: self._plan_verified(snap, stop, progress), stop, self._hard_deadline(stop.deadline),
                        on_poll, self.log)

    def _fail(self, out: Any, e: Exception, snap: Snapshot | None, elapsed: float, what: str) -> None:
        code = answer.error_code_of(e)
        text = self.failure_text(e, self.KIND, snap)
        if isinstance(e, VerificationError):
            if snap is not None:
                text += save_failure(str(self.node.parameters.value("failure_dir")), snap, snap.goals, snap.start,
                                     self.KIND, str(e), self.log, fleet=snap.fleet)
            self.log.error(f"{what}: {text}")
        elif isinstance(e, PlanCanceled):
            self.log.info(f"{what}: canceled after {elapsed:.3f} s ({e}); nothing published")
        else:
            self.log.warn(f"{what} failed ({answer.CODE_NAMES.get(code, code)}): {text}")
        answer.fill_failure(out, code, text, elapsed, list(snap.notes) if snap is not None else [],
                            snap.obstacles_stamp if snap is not None else None)
        if not isinstance(e, NodeStopped | PlanCanceled):
            self._clear_outputs()

    def failure_text(self, e: Exception, what: str, snap: Snapshot | None = None) -> str:
        """The answer's words for a failure of ``what`` (a request kind's ``KIND``, or plan_path)."""
        if isinstance(e, VerificationError):
            return (f"planner bug: the planned {'path' if what == 'plan_path' else 'tour'} failed the "
                    f"independent collision check and was not published: {e}")
        if isinstance(e, BudgetExceeded):
            budget = (snap.params if snap is not None else self.node.parameters.params())["planning.time_budget"]
            return f"time budget exceeded ({budget:g} s, parameter planning.time_budget): {e}"
        if isinstance(e, PlanCanceled):
            return f"canceled: {e}; nothing was published"
        if isinstance(e, InputError | NodeStopped | StaleObstaclesError):
            return str(e)
        if isinstance(e, PlanningError):
            return f"planning failed: {e}"
        self.log.error(f"{what}: unexpected error\n{traceback.format_exc()}")
        return f"internal error ({type(e).__name__}: {e}); the node stays ready"

    def _qos_note(self, snap: Snapshot) -> Snapshot:
        """A plan without obstacles while a publisher of ``obstacles`` with incompatible QoS
        exists (a volatile publisher never matches the default transient-local
        subscription): say so in the log and in the answer's warnings."""
        sub = self.node.obstacles_subscription
        if snap.obstacles or sub is None:
            return snap
        bad = incompatible_publishers(self.node, sub.topic_name, sub.qos_profile)
        if not bad:
            return snap
        tl = bool(self.node.parameters.value("obstacles_transient_local"))
        note = (f"no obstacles: the publisher(s) {', '.join(bad)} of {sub.topic_name} offer a QoS that does not "
                f"match the node's {'transient-local' if tl else 'volatile'} reliable subscription, so "
                f"their obstacles are never received; publish obstacles reliable"
                + (" and transient local, or start the node with obstacles_transient_local:=false" if tl else ""))
        self.log.warn(note)
        return replace(snap, notes=(*snap.notes, note))


class TourRequests(RequestSteps):
    """The ``plan_tour`` and ``plan_path`` handlers of one node (and the plan behind
    ``compute_tour``; the node's ``publisher`` publishes). The legs of the last tour plan
    are kept (:class:`~pathcoord_ros.core.legs.cache.LegCache`) and reused by the next
    where they provably stay shortest."""

    def __init__(self, node: Any) -> None:
        super().__init__(node)
        self.leg_cache = LegCache()

    def _describe(self, snap: Snapshot) -> str:
        assert snap.goals is not None
        return (f"planning {len(snap.goals)} goals among {len(snap.obstacles)} obstacles"
                + (" from the start" if snap.start is not None else "")
                + (" (open tour)" if snap.params["tour.open"] else ""))

    def _clear_outputs(self) -> None:
        self.node.publisher.publish_cleared()

    def _amend(self, request: Any, snap: Snapshot) -> Snapshot:
        """The snapshot as the request amends it: its goals (when it has any: they replace
        the topic's, validated as one unit), its start (``use_start``), its time budget
        (> 0) and ``open_tour``; goals and start in another frame are transformed."""
        frame, lookup = self.node.parameters.frame, self.node.store.transformer.lookup
        changes = self._request_goals(request, snap)
        if request.use_start:
            try:
                start = conv.pose_stamped_to_point(request.start, frame, "the request's start", lookup)
            except TransformUnavailable:
                raise
            except InputError as e:
                raise InvalidStartError(str(e)) from None
            changes.update(start=start, start_error=None)
        else:
            changes["start"] = held_start(snap)
        values = self._budget_values(request)
        if request.open_tour:
            values["tour.open"] = True
        if values:
            changes["params"] = snap.params.with_values(values)
        return replace(snap, **changes)

    def _plan_verified(self, snap: Snapshot, stop: PlanStop, progress: Callable[[Progress], None] | None) -> Any:
        """Plan the snapshot (reusing the legs of the leg cache that provably stay shortest);
        a tour the planner did not verify (``planning.verify`` false) is verified here, so
        that no tour leaves the node unchecked."""
        mesh_kw = {"meshes": snap.meshes} if snap.meshes else {}
        result = planner.plan_request(snap.obstacles, snap.goals, snap.start, snap.params, stop.termination,
                                      progress=progress, cache=self.leg_cache, **mesh_kw)
        if not result.verified:
            try:
                planner.verify_tour_path(snap.obstacles, snap.params["robot_radius"], result.tour_path, **mesh_kw)
            except VerificationError:
                self.leg_cache.clear()
                raise
        return result

    def _succeed(self, out: Any, result: Any, snap: Snapshot, elapsed: float, what: str) -> None:
        path = self.node.publisher.publish_tour(result, snap.obstacles, snap.start)
        assert snap.goals is not None
        answer.fill_success(out, result, path, elapsed, list(result.warnings) + list(snap.notes),
                            {"goals": len(snap.goals), "obstacles": len({o.name for o in snap.obstacles}),
                             "frame_id": snap.params["frame_id"], "tour_poses": len(path.poses),
                             "obstacles_stamp": conv.stamp_ns(snap.obstacles_stamp) / 1e9},
                            obstacles_stamp=snap.obstacles_stamp)
        stats = result.pairwise.stats
        self.log.info(f"{what}: {len(snap.goals)} goals, {len(snap.obstacles)} obstacles, "
                      f"length {result.tour_length:.6g}, order {result.order}, {elapsed:.3f} s "
                      f"(legs reused {stats.get('reused', 0)}, planned {stats.get('planned', 0)}); "
                      f"published {len(path.poses)} poses on {self.node.resolve_topic_name('tour')}"
                      + (" (best tour found when the time budget ran out)" if result.budget_hit else ""))

    # ------------------------------------------------------------------ plan_path
    def plan_path(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        """``plan_path`` (nav_msgs/GetPlan): the shortest collision-free path between two
        poses among the obstacles held now; an empty ``plan`` (and the reason in the log)
        on failure. Each pose faces along the path, the last takes the goal's orientation."""
        t0 = time.monotonic()
        frame = self.node.parameters.frame
        stamp = self.node.get_clock().now().to_msg()
        response.plan = Path(header=Header(frame_id=frame, stamp=stamp))
        snap, p, q = None, None, None
        stop = PlanStop()
        try:
            stopped = self.node.stopped()
            if stopped is not None:
                raise NodeStopped(f"refused: {stopped[0]}", stopped[1])
            self.node.track_path_stop(stop)
            snap, _ = self.complete_snapshot(stop, None, None, t0 + self._wait_limit())
            if snap.rejected:
                raise ObstacleRejectedError("obstacle marker(s) rejected: " + "; ".join(snap.rejected))
            lookup = self.node.store.transformer.lookup
            p = conv.pose_stamped_to_point(request.start, frame, "plan_path start", lookup)
            q = conv.pose_stamped_to_point(request.goal, frame, "plan_path goal", lookup)
            stop.deadline = self._deadline(t0, snap.params)
            length, points = run_plan(
                lambda: planner.plan_single_path(snap.obstacles, p, q, snap.params, stop.termination,
                                                 **({"meshes": snap.meshes} if snap.meshes else {})),
                stop, self._hard_deadline(stop.deadline), None, self.log)
            response.plan = conv.points_to_path(points, frame, stamp, final_orientation=_heading(request.goal))
            self.log.info(f"plan_path: length {float(length):.6g}, {len(response.plan.poses)} poses, "
                          f"{time.monotonic() - t0:.3f} s")
        except Exception as e:  # noqa: BLE001 - every failure becomes an empty plan
            why = _path_point_names(self.failure_text(e, "plan_path"))
            if isinstance(e, VerificationError) and p is not None and q is not None:
                why += save_failure(str(self.node.parameters.value("failure_dir")), snap, np.vstack([p, q]), None,
                                    "plan_path", str(e), self.log)
                self.log.error(f"plan_path failed (empty plan returned): {why}")
            else:
                self.log.warn(f"plan_path failed (empty plan returned): {why}")
        finally:
            self.node.track_path_stop(None)
        return response


def _heading(goal: Any) -> Quaternion | None:
    """The goal's own orientation, normalised (None when unusable: keep the direction of travel)."""
    o = goal.pose.orientation
    v = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
    if not (np.all(np.isfinite(v)) and np.linalg.norm(v) > 1e-9):
        return None
    v /= np.linalg.norm(v)
    return Quaternion(x=v[0], y=v[1], z=v[2], w=v[3])


def _path_point_names(text: str) -> str:
    """plan_path validates its two poses as goals 0 and 1: name them as the caller knows them."""
    text = re.sub(r"\bgoals 0 and 1 coincide", "the start and the goal coincide", text)
    text = re.sub(r"\bgoal 0\b", "the start", text)
    return re.sub(r"\bgoal 1\b", "the goal", text)

"""The ``compute_fleet_tour`` request: k robots share the goals, planned with the node's
request checks (:class:`~.tour_requests.RequestSteps`: admit, the world the caller meant,
the worker thread, the failure's answer) and the fleet's own steps:

- *admit* (at once, before any wait): besides ``time_budget`` and ``min_obstacles_stamp``,
  ``robot_starts`` must hold one pose per robot, ``robot_names`` be empty (``robot0``,
  ``robot1``, ...) or one distinct name per start, each usable in a topic name
  (``fleet/<robot>/tour``), and ``objective`` ``MIN_MAKESPAN`` or ``MIN_TOTAL``; else
  INVALID_REQUEST naming the field;
- *amend*: the goals (one unit: a bad pose refuses the list, naming its index; empty: the
  goals last received on the ``goals`` topic, as ``compute_tour``), each robot's start
  validated like a start (INVALID_START naming the robot; another frame transformed at
  the message's stamp, else TF_ERROR), ``return_to_start``, ``time_budget``;
- *plan*: ``core.coordinator.fleet.plan_fleet`` (the legs shared by the robots, lazily
  planned; every robot's path checked with python-fcl), under the request's stop;
- *answer*: each robot's path published latched on ``fleet/<robot>/tour`` and the
  ``fleet_markers`` (:class:`~.publishers.FleetPublisher`), the result's ``tours`` in the
  order of ``robot_starts``. A robot with no goals gets an empty tour: ``order`` empty,
  an empty Path (no poses, also on its topic) and length 0.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.exceptions import InvalidTopicNameException
from rclpy.validate_topic_name import validate_topic_name

from pathcoord_interfaces.action import ComputeFleetTour

from ..core.base.errors import InputError, InvalidStartError
from ..core.base.progress import Progress
from ..core.coordinator import planner
from ..core.coordinator.fleet import FleetPlan, plan_fleet
from ..core.world.scene import FleetSpec, scene_from_parts
from . import conversions as conv
from . import tour_answer as answer
from .inputs import Snapshot
from .planning import PlanStop
from .tour_answer import InvalidRequestError
from .tour_requests import RequestSteps
from .transforms import TransformUnavailable

#: ComputeFleetTour's objective constants -> the core's objective names.
OBJECTIVES = {ComputeFleetTour.Goal.MIN_MAKESPAN: "makespan", ComputeFleetTour.Goal.MIN_TOTAL: "total"}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def robot_names(request: Any) -> list[str]:
    """The request's robot names (empty: ``robot0``, ``robot1``, ... one per start), or
    InvalidRequestError naming the culprit: no starts, a count that does not match, a
    name used twice or one that cannot be part of the topic ``fleet/<robot>/tour``."""
    k = len(request.robot_starts.poses)
    if k == 0:
        raise InvalidRequestError("robot_starts is empty: a fleet goal gives one start pose per robot")
    names = [str(n) for n in request.robot_names] or [f"robot{i}" for i in range(k)]
    if len(names) != k:
        raise InvalidRequestError(f"robot_names has {len(names)} names for {k} robot_starts; give one name per "
                                  f"start, or none (robot0, robot1, ...)")
    for i, name in enumerate(names):
        if name in names[:i]:
            raise InvalidRequestError(f"robot name {name!r} is used twice (robots {names.index(name)} and {i})")
        if not _topic_name_part(name):
            raise InvalidRequestError(f"robot name {name!r} (robot {i}) cannot be part of the topic name "
                                      f"fleet/<robot>/tour: use letters, digits and underscores "
                                      f"(not first a digit)")
    return names


def _topic_name_part(name: str) -> bool:
    """True when ``fleet/<name>/tour`` is a valid relative ROS topic name."""
    if not _NAME.fullmatch(name):
        return False
    try:
        return validate_topic_name(f"fleet/{name}/tour")
    except InvalidTopicNameException:
        return False


class FleetRequests(RequestSteps):
    """The ``compute_fleet_tour`` plan of one node (the module docstring); the node's
    ``fleet_publisher`` publishes."""

    KIND = "compute_fleet_tour"

    def _admit(self, request: Any) -> None:
        super()._admit(request)
        robot_names(request)
        if request.objective not in OBJECTIVES:
            raise InvalidRequestError(f"objective {request.objective} is neither MIN_MAKESPAN (0) nor MIN_TOTAL (1)")

    def _amend(self, request: Any, snap: Snapshot) -> Snapshot:
        """The snapshot with the request's goals, its robots (starts validated and
        transformed, naming the robot) and its time budget."""
        changes = self._request_goals(request, snap)
        names = robot_names(request)
        frame, lookup = self.node.parameters.frame, self.node.store.transformer.lookup
        header = request.robot_starts.header
        starts = []
        for name, pose in zip(names, request.robot_starts.poses):
            what = f"robot {name!r}: the start"
            try:
                starts.append(conv.pose_stamped_to_point(PoseStamped(header=header, pose=pose), frame, what, lookup))
            except TransformUnavailable:
                raise
            except InputError as e:
                raise InvalidStartError(str(e)) from None
        fleet = FleetSpec(names, np.array(starts, dtype=np.float64), OBJECTIVES[request.objective],
                          bool(request.return_to_start))
        values = self._budget_values(request)
        if values:
            changes["params"] = snap.params.with_values(values)
        return replace(snap, start=None, start_error=None, fleet=fleet, **changes)

    def _describe(self, snap: Snapshot) -> str:
        assert snap.goals is not None and snap.fleet is not None
        f = snap.fleet
        return (f"planning {len(snap.goals)} goals for {len(f.names)} robots ({', '.join(f.names)}) among "
                f"{len(snap.obstacles)} obstacles, objective {f.objective}"
                + ("" if f.return_to_start else ", each tour ending at its last goal"))

    def _plan_verified(self, snap: Snapshot, stop: PlanStop, progress: Callable[[Progress], None] | None) -> Any:
        """The fleet plan of the snapshot; with ``planning.verify`` false, every robot's path
        is verified here, so that no tour leaves the node unchecked."""
        assert snap.goals is not None
        planner.check_goal_count(len(snap.goals), snap.params)
        scene = scene_from_parts(frame_id=snap.params["frame_id"], robot_radius=snap.params["robot_radius"],
                                 obstacles=list(snap.obstacles), goals=snap.goals, meshes=snap.meshes,
                                 fleet=snap.fleet)
        plan = plan_fleet(scene, None, snap.params, stop.termination, progress=progress)
        if not plan.verified:
            for t in plan.tours:
                if len(t.path) > 1:
                    planner.verify_tour_path(snap.obstacles, snap.params["robot_radius"], t.path,
                                             meshes=snap.meshes or None)
        return plan

    def _succeed(self, out: Any, plan: FleetPlan, snap: Snapshot, elapsed: float, what: str) -> None:
        paths = self.node.fleet_publisher.publish_fleet(plan, snap.obstacles)
        assert snap.goals is not None
        info = {"goals": len(snap.goals), "obstacles": len({o.name for o in snap.obstacles}),
                "frame_id": snap.params["frame_id"], "obstacles_stamp": conv.stamp_ns(snap.obstacles_stamp) / 1e9}
        answer.fill_fleet_success(out, plan, paths, elapsed, list(plan.warnings) + list(snap.notes), info,
                                  obstacles_stamp=snap.obstacles_stamp)
        per_robot = ", ".join(f"{t.robot} {len(t.order)} goals {t.length:.6g}" for t in plan.tours)
        self.log.info(f"{what}: {len(snap.goals)} goals, {len(plan.tours)} robots, makespan {plan.makespan:.6g}, "
                      f"total {plan.total_length:.6g} ({per_robot}), {elapsed:.3f} s; published on "
                      f"{self.node.resolve_topic_name('fleet')}/<robot>/tour"
                      + (" (best found when the time budget ran out)" if plan.budget_hit else ""))

    def _clear_outputs(self) -> None:
        self.node.fleet_publisher.publish_cleared()

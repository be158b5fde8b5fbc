"""The ``path_coordinator`` ROS 2 node: a thin adapter over :mod:`pathcoord_ros.core`.

Interface (shared/INTERFACE.md; every name relative, so the node can be namespaced and
remapped):

- subscriptions ``obstacles`` (visualization_msgs/MarkerArray; reliable, transient local
  by default, volatile with ``obstacles_transient_local: false``), ``goals``
  (geometry_msgs/PoseArray; reliable, volatile) and ``start`` (geometry_msgs/PoseStamped;
  reliable, volatile);
- services ``plan_tour`` (std_srvs/Trigger) and ``plan_path`` (nav_msgs/GetPlan);
- publishers ``tour`` (nav_msgs/Path) and ``tour_markers`` (visualization_msgs/MarkerArray),
  both reliable + transient local + depth 1: latched, like Nav2's map, so a subscriber
  that starts after the plan still gets the last tour.

Policies:

- **Snapshot.** ``plan_tour`` copies the obstacles, goals, start and parameters when the
  request arrives and plans that copy within ``planning.time_budget``; messages and
  parameter changes that arrive meanwhile are taken in (subscriptions run in their own
  callback groups of a MultiThreadedExecutor: one for obstacles, one for goals and
  start, so that a slow mesh does not hold up the goals) and count for the next plan.
- **One tour plan at a time.** A ``plan_tour`` request that arrives while a tour is being
  planned is answered at once with ``success: false`` and "a plan is already running"
  (it is not queued: a caller that wants to wait can simply call again). The service
  therefore sits in a reentrant callback group guarded by a non-blocking lock, not in a
  mutually exclusive group, which would queue the second request behind the first.
- ``plan_path`` requests are served one after the other (their own mutually exclusive
  group), independently of a running tour plan. Each pose of the answer faces along
  the path; the last one takes the requested goal's orientation (as Nav2 planners do).
- **Failures.** A plan that fails (no goals yet, a goal inside an obstacle, a frame
  mismatch, the time budget exceeded, ...) answers ``success: false`` with the reason in
  words, publishes nothing and leaves the node ready for the next request. ``plan_path``
  answers an empty ``plan`` and logs the reason (GetPlan has no message field).
- **Time budget.** ``planning.time_budget`` counts from the request's arrival. Running
  out while the pairwise paths are planned fails the request ("time budget exceeded");
  running out during the TSP search keeps the best tour found so far, which is
  published like any other, and the answer says so (``"budget_hit": true`` and a
  warning). The core checks the deadline between its stages and chunks; should a stage
  overrun anyway, the node stops the planning thread by force ``budget_grace`` seconds
  after the budget (an asynchronous BudgetExceeded, delivered between two Python
  bytecodes) and answers "time budget exceeded (stopped by force ...)".
- **Verified before published.** Every tour the node publishes has passed the
  independent python-fcl check against the ORIGINAL obstacles (the planner's check of
  every path, or, with ``planning.verify`` false, the node's own check of the tour). A
  tour that fails it is a planner bug: nothing is published, the answer is
  ``success: false`` with "planner bug: ...", an error is logged and the scene (the
  snapshot's obstacles as vertex lists, goals, start, robot_radius, frame_id and
  parameters) is saved as a scene YAML file in ``failure_dir`` for a regression test
  (``pathcoord plan FILE`` replays it with the same parameters).
- **Never dies.** Every callback catches everything: a bug in converting one message is
  logged with its traceback and the message is dropped; the obstacle set, the goals and
  the start held so far stay as they were (updates are applied to a copy and swapped in
  whole).
- **Bad input.** A bad marker is dropped with a warning naming ``ns/id``, the rest of
  its message is kept. A goals message in the wrong frame empties the goal list (so the
  next plan says why, rather than silently planning old goals); a goal pose with a
  non-finite position is dropped by index and the plan's ``goal_indices`` map the
  planned goals back to the message (and error messages name goals by their index in
  the message). Duplicate goals (closer than 1e-9 x the scene size) make the plan fail
  naming both; they are not merged, since a goal's index is its identity. An empty
  goals message fails the next plan with "no goals"; a single goal gives the trivial
  tour (from the start to it and back, if a start is known). A bad start is remembered as bad, and plans fail
  naming it until a good start arrives. Data stays tagged with the frame it came in, so
  a later change of ``frame_id`` makes plans fail with "frame mismatch" until the data
  is published again.
- **Replanning.** The node keeps the legs of its last tour plan (a
  :class:`~pathcoord_ros.core.legcache.LegCache`) and the next plan reuses every leg that
  provably stays shortest after the change of obstacles and goals since; the answer says
  ``legs_reused`` and ``legs_planned`` (details under ``pairwise.cache``).
- Planning itself runs in a daemon worker thread, so that Ctrl-C ends the process at
  once even in the middle of a long plan.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any, TypeVar

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray, PoseStamped, Quaternion
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from ..core import planner
from ..core.errors import BudgetExceeded, InputError, ParameterError, PlanningError, VerificationError
from ..core.geometry import ConvexPolyhedron
from ..core.legcache import LegCache
from ..core.params import PARAM_SPECS, SPECS, Params, ParamSpec
from ..core.scene import save_scene, scene_from_parts
from . import conversions as conv

NODE_NAME = "path_coordinator"
ALREADY_RUNNING = "a plan is already running; call plan_tour again when it has finished"

#: Latched output: reliable, transient local, keep the last one (as Nav2 publishes maps).
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Goals and start: reliable, volatile (compatible with any publisher, e.g. ``ros2 topic pub``).
INPUT_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Obstacle history kept per publisher for late joiners (transient local).
OBSTACLES_DEPTH = 100

_PTYPE = {
    bool: Parameter.Type.BOOL,
    int: Parameter.Type.INTEGER,
    float: Parameter.Type.DOUBLE,
    str: Parameter.Type.STRING,
}
_TYPE_WORD = {bool: "a bool", int: "an integer", float: "a double (write 1.0, not 1)", str: "a string"}

T = TypeVar("T")

#: Parameters only the node has, declared here (not in the shared table of params.py).
NODE_SPECS: tuple[ParamSpec, ...] = tuple(spec for spec in (
    ParamSpec("failure_dir", str, "~/.ros/pathcoord_failures",
              "Directory where the node saves, as a scene YAML file, every plan whose tour failed "
              "the independent fcl check (a planner bug), for a regression test; '' = do not save.",
              node_only=True),
    ParamSpec("budget_grace", float, 0.5,
              "Seconds past planning.time_budget after which the node stops an overrunning plan by "
              "force (should a planning stage not check the deadline in time); 0 = never.",
              0.0, 1e6, node_only=True),
) if spec.name not in SPECS)
ALL_SPECS: dict[str, ParamSpec] = {**SPECS, **{s.name: s for s in NODE_SPECS}}


class _HardStop(BudgetExceeded):
    """Raised asynchronously in a planning thread that overran its budget + grace."""


def _async_raise(thread_id: int, exc_type: type[BaseException]) -> bool:
    """Raise ``exc_type`` in the thread ``thread_id`` at its next Python bytecode (CPython's
    PyThreadState_SetAsyncExc); False if no such thread."""
    n = ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc_type))
    if n > 1:  # pragma: no cover - cannot happen with a valid id; undo as documented
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), None)
        return False
    return n == 1


_GOAL_REF = re.compile(r"\b(goals?) (\d+(?:(?:, | and )\d+)*)\b")


def renumber_goals(text: str, indices: np.ndarray | None) -> str:
    """``text`` with "goal i" / "goals i, j and k" renumbered through ``indices`` (planned
    goal -> its index in the goals message), so that messages name the poses the caller
    sent even when some were dropped; unchanged when nothing was dropped."""
    if indices is None or np.array_equal(indices, np.arange(len(indices))):
        return text
    idx = [int(i) for i in indices]

    def one(m: re.Match[str]) -> str:
        nums = re.sub(r"\d+", lambda d: str(idx[int(d.group())]) if int(d.group()) < len(idx)
                      else d.group(), m.group(2))
        return f"{m.group(1)} {nums}"

    out = _GOAL_REF.sub(one, text)
    return out + " (goals numbered as in the goals message)" if out != text else out


def obstacles_qos(transient_local: bool) -> QoSProfile:
    """QoS of the ``obstacles`` subscription: reliable, transient local (latched) or volatile."""
    return QoSProfile(depth=OBSTACLES_DEPTH, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                      else DurabilityPolicy.VOLATILE)


def parameter_descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of a parameter: type, description, range, choices."""
    d = ParameterDescriptor(name=spec.name, type=_PTYPE[spec.type].value, description=spec.description,
                            read_only=False)
    if spec.type is float and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                     step=0.0)]
    elif spec.type is int and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d


class _ShuttingDown(Exception):
    """The context was shut down while a plan was running."""


@dataclass(frozen=True)
class _Snapshot:
    """The inputs of one plan, copied when the request arrived."""

    obstacles: list[ConvexPolyhedron]
    obstacle_frames: dict[str, str]
    goals: np.ndarray | None
    goal_indices: np.ndarray | None
    goals_frame: str
    goals_note: str | None
    start: np.ndarray | None
    start_frame: str
    start_error: str | None
    params: Params


class PathCoordinator(Node):
    """The Path Coordinator node (see the module docstring for its interface and policies).

    ``kwargs`` go to :class:`rclpy.node.Node` (``context``, ``namespace``,
    ``parameter_overrides``, ...). Raises :class:`~pathcoord_ros.core.errors.ParameterError`
    when a parameter given at start-up (e.g. in the params file) is invalid.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._declare_parameters()
        except ParameterError:
            self.destroy_node()
            raise
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._state_lock = threading.Lock()  # guards the input state below
        self._plan_lock = threading.Lock()  # held while a tour is planned
        self._obstacles: dict[conv.ObstacleKey, conv.ObstacleUpdate] = {}
        self._goals: np.ndarray | None = None
        self._goal_indices: np.ndarray | None = None
        self._goals_frame = ""
        self._goals_note: str | None = None
        self._start: np.ndarray | None = None
        self._start_frame = ""
        self._start_error: str | None = None

        self._failures_saved = 0
        # The legs of the last tour plan, reused by the next one where they provably stay shortest.
        self._leg_cache = LegCache()
        self._obstacles_group = MutuallyExclusiveCallbackGroup()  # in order, one at a time
        self._inputs_group = MutuallyExclusiveCallbackGroup()  # goals and start
        self._tour_group = ReentrantCallbackGroup()
        self._path_group = MutuallyExclusiveCallbackGroup()

        self._tour_pub = self.create_publisher(Path, "tour", LATCHED_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, "tour_markers", LATCHED_QOS)
        self._obstacles_sub = self._subscribe_obstacles()
        self._goals_sub = self.create_subscription(PoseArray, "goals", self._on_goals, INPUT_QOS,
                                                   callback_group=self._inputs_group)
        self._start_sub = self.create_subscription(PoseStamped, "start", self._on_start, INPUT_QOS,
                                                   callback_group=self._inputs_group)
        self._tour_srv = self.create_service(Trigger, "plan_tour", self._on_plan_tour,
                                             callback_group=self._tour_group)
        self._path_srv = self.create_service(GetPlan, "plan_path", self._on_plan_path,
                                             callback_group=self._path_group)
        self.get_logger().info(
            f"ready: frame_id {self._frame()!r}, obstacles on {self.resolve_topic_name('obstacles')} "
            f"({'transient local' if self._bool('obstacles_transient_local') else 'volatile'}), "
            f"goals on {self.resolve_topic_name('goals')}, services "
            f"{self.resolve_service_name('plan_tour')} and {self.resolve_service_name('plan_path')}")

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        for spec in (*PARAM_SPECS, *NODE_SPECS):
            try:
                self.declare_parameter(spec.name, spec.default, parameter_descriptor(spec))
            except InvalidParameterTypeException as e:
                raise ParameterError(f"parameter {spec.name!r} must be {_TYPE_WORD[spec.type]} "
                                     f"({e})") from None
            except InvalidParameterValueException as e:
                raise ParameterError(f"parameter {spec.name!r}: {e}") from None
        self.current_params()  # validates every start-up value with the shared table

    def current_params(self) -> Params:
        """The planning parameters as they are now (a validated, immutable copy)."""
        return Params({s.name: self.get_parameter(s.name).value for s in PARAM_SPECS if not s.node_only})

    def _frame(self) -> str:
        return str(self.get_parameter("frame_id").value)

    def _bool(self, name: str) -> bool:
        return bool(self.get_parameter(name).value)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse a run-time set of a wrong type or out of range, saying why."""
        for p in parameters:
            spec = ALL_SPECS.get(p.name)
            if spec is None:
                continue  # a parameter rclpy itself declares (use_sim_time, ...)
            if p.type_ != _PTYPE[spec.type]:
                return SetParametersResult(successful=False,
                                           reason=f"parameter {p.name!r} must be {_TYPE_WORD[spec.type]}, "
                                                  f"got type {p.type_.name}")
            try:
                spec.validate(p.value)
            except ParameterError as e:
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        try:
            self._apply_parameter_side_effects(parameters)
        except Exception:  # noqa: BLE001 - the node must not die in a parameter callback
            self.get_logger().error(f"applying new parameters failed:\n{traceback.format_exc()}")

    def _apply_parameter_side_effects(self, parameters: list[Parameter]) -> None:
        for p in parameters:
            if p.name == "obstacles_transient_local":
                # New durability: a new subscription (the obstacles received so far stay).
                self.destroy_subscription(self._obstacles_sub)
                self._obstacles_sub = self._subscribe_obstacles(bool(p.value))
                self.get_logger().info(f"obstacles subscription is now "
                                       f"{'transient local' if p.value else 'volatile'}")
            elif p.name == "frame_id":
                self.get_logger().warn(f"frame_id is now {p.value!r}; obstacles, goals and start "
                                       f"given in another frame must be published again")

    # ------------------------------------------------------------------ inputs
    def _subscribe_obstacles(self, transient_local: bool | None = None) -> Any:
        tl = self._bool("obstacles_transient_local") if transient_local is None else transient_local
        return self.create_subscription(MarkerArray, "obstacles", self._on_obstacles, obstacles_qos(tl),
                                        callback_group=self._obstacles_group)

    def _guarded(self, what: str, fn: Callable[[], None]) -> None:
        """Run an input callback's body; a bug in it is logged, the message dropped, the
        state held so far left as it was (the node must never die of a message)."""
        try:
            fn()
        except Exception:  # noqa: BLE001 - last line of defence
            self.get_logger().error(f"{what} message dropped after an unexpected error; the obstacles, "
                                    f"goals and start held so far are kept:\n{traceback.format_exc()}")

    def _on_obstacles(self, msg: MarkerArray) -> None:
        self._guarded("obstacles", lambda: self._take_obstacles(msg))

    def _on_goals(self, msg: PoseArray) -> None:
        self._guarded("goals", lambda: self._take_goals(msg))

    def _on_start(self, msg: PoseStamped) -> None:
        self._guarded("start", lambda: self._take_start(msg))

    def _take_obstacles(self, msg: MarkerArray) -> None:
        updates, warnings = conv.markers_to_updates(msg, self._frame())
        for w in warnings:
            self.get_logger().warn(w)
        with self._state_lock:
            self._obstacles = conv.apply_updates(self._obstacles, updates)
            count = len(self._obstacles)
        self.get_logger().info(f"obstacles: {len(msg.markers)} markers, {len(updates)} accepted, "
                               f"{len(warnings)} warnings; {count} obstacles now")

    def _take_goals(self, msg: PoseArray) -> None:
        frame = self._frame()
        try:
            goals, idx, warnings = conv.pose_array_to_goals(msg, frame)
        except InputError as e:
            self.get_logger().warn(f"{e}; goals message rejected, goal list emptied")
            goals, idx, warnings = np.zeros((0, 3)), np.zeros(0, dtype=int), [f"{e}"]
        for w in warnings:
            self.get_logger().warn(w)
        with self._state_lock:
            self._goals, self._goal_indices, self._goals_frame = goals, idx, frame
            self._goals_note = "; ".join(warnings) or None
        self.get_logger().info(f"goals: {len(goals)} of {len(msg.poses)} poses accepted")

    def _take_start(self, msg: PoseStamped) -> None:
        frame = self._frame()
        try:
            p = conv.pose_stamped_to_point(msg, frame, "start")
        except InputError as e:
            self.get_logger().warn(f"{e}; start rejected (plans fail until a good start arrives)")
            with self._state_lock:
                self._start, self._start_error = None, str(e)
            return
        with self._state_lock:
            self._start, self._start_frame, self._start_error = p, frame, None
        self.get_logger().info(f"start: {p.tolist()}")

    def inputs(self) -> dict[str, Any]:
        """What the node holds now: obstacle names (sorted by key), goal count (None before
        any goals message) and start (None if unknown) — for logs, tests and tools."""
        with self._state_lock:
            return {
                "obstacles": [self._obstacles[k].obstacle.name for k in sorted(self._obstacles)],
                "goals": None if self._goals is None else len(self._goals),
                "start": None if self._start is None else self._start.tolist(),
            }

    def _snapshot(self) -> _Snapshot:
        """Copy of the current inputs and parameters (planning never sees later changes)."""
        params = self.current_params()
        with self._state_lock:
            entries = [self._obstacles[k] for k in sorted(self._obstacles)]
            return _Snapshot(
                obstacles=[e.obstacle for e in entries if e.obstacle is not None],
                obstacle_frames={e.obstacle.name: e.frame_id for e in entries if e.obstacle is not None},
                goals=None if self._goals is None else self._goals.copy(),
                goal_indices=None if self._goal_indices is None else self._goal_indices.copy(),
                goals_frame=self._goals_frame, goals_note=self._goals_note,
                start=None if self._start is None else self._start.copy(),
                start_frame=self._start_frame, start_error=self._start_error, params=params)

    def _frame_problems(self, snap: _Snapshot, need_goals: bool) -> str | None:
        """Why the snapshot cannot be planned as it is (in words), or None."""
        frame = snap.params["frame_id"]
        if need_goals:
            if snap.goals is None:
                return ("no goals yet: publish a geometry_msgs/PoseArray on "
                        f"{self.resolve_topic_name('goals')}")
            if len(snap.goals) == 0:
                why = f" ({snap.goals_note})" if snap.goals_note else ""
                return f"no goals: the last goals message held no usable goal{why}"
            if snap.goals_frame != frame:
                return (f"frame mismatch: the goals were given in {snap.goals_frame!r} but frame_id is now "
                        f"{frame!r}; publish them again")
            if snap.start_error is not None:
                return f"the last start message was rejected: {snap.start_error}"
            if snap.start is not None and snap.start_frame != frame:
                return (f"frame mismatch: the start was given in {snap.start_frame!r} but frame_id is now "
                        f"{frame!r}; publish it again")
        for name, f in snap.obstacle_frames.items():
            if f != frame:
                return (f"frame mismatch: obstacle {name!r} was given in {f!r} but frame_id is now "
                        f"{frame!r}; publish the obstacles again")
        return None

    # ------------------------------------------------------------------ planning
    def _run_worker(self, fn: Callable[[], T], hard_deadline: float | None = None) -> T:
        """Run ``fn`` in a daemon thread and wait for it, giving up if the context shuts down.

        Past ``hard_deadline`` (time.monotonic()) the thread is stopped by force: a
        :class:`_HardStop` is raised in it asynchronously (again every 0.5 s should the
        code under it swallow it), and the call raises ``_HardStop`` once it has ended, so
        that no overrunning plan outlives its answer."""
        box: dict[str, Any] = {}
        done = threading.Event()
        guard = threading.Lock()  # forced stops land only while fn runs
        state = {"in_fn": True}

        def work() -> None:
            try:
                try:
                    box["value"] = fn()
                except BaseException as e:  # noqa: BLE001 - handed to the caller
                    box["error"] = e
                finally:
                    with guard:
                        state["in_fn"] = False
            except BaseException as e:  # noqa: BLE001 - a forced stop that landed just after fn
                box.setdefault("error", e)
            finally:
                done.set()

        th = threading.Thread(target=work, name="pathcoord-plan", daemon=True)
        th.start()
        forced_at: float | None = None
        while not done.wait(0.02) and th.is_alive():
            if not self.context.ok():
                raise _ShuttingDown("the node is shutting down")
            now = time.monotonic()
            if hard_deadline is not None and now > hard_deadline and (forced_at is None or now > forced_at + 0.5):
                with guard:
                    if state["in_fn"] and th.ident is not None and _async_raise(th.ident, _HardStop):
                        if forced_at is None:
                            self.get_logger().warn("planning overran its time budget + budget_grace; "
                                                   "stopping it by force")
                        forced_at = now
        if forced_at is not None:
            raise _HardStop(f"stopped by force {time.monotonic() - hard_deadline:.2f} s after budget + grace"
                            if hard_deadline is not None else "stopped by force")
        if "error" in box:
            raise box["error"]
        if "value" not in box:
            raise PlanningError("the planning thread ended without an answer")
        return box["value"]

    @staticmethod
    def _deadline(t0: float, params: Params) -> float | None:
        budget = float(params["planning.time_budget"])
        return t0 + budget if budget > 0 else None

    def _hard_deadline(self, deadline: float | None) -> float | None:
        grace = float(self.get_parameter("budget_grace").value)
        return deadline + grace if deadline is not None and grace > 0 else None

    def is_planning(self) -> bool:
        """True while a ``plan_tour`` request is being planned."""
        return self._plan_lock.locked()

    def _on_plan_tour(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._plan_lock.acquire(blocking=False):
            response.success, response.message = False, ALREADY_RUNNING
            self.get_logger().warn(f"plan_tour refused: {ALREADY_RUNNING}")
            return response
        snap: _Snapshot | None = None
        try:
            t0 = time.monotonic()
            snap = self._snapshot()
            problem = self._frame_problems(snap, need_goals=True)
            if problem is not None:
                raise InputError(problem)
            assert snap.goals is not None and snap.goal_indices is not None
            deadline = self._deadline(t0, snap.params)
            self.get_logger().info(f"plan_tour: planning {len(snap.goals)} goals among {len(snap.obstacles)} "
                                   f"obstacles" + (" from the start" if snap.start is not None else ""))
            result = self._run_worker(lambda: self._plan_verified(snap, deadline, self._leg_cache),
                                      self._hard_deadline(deadline))
            elapsed = time.monotonic() - t0
            frame = snap.params["frame_id"]
            stamp = self.get_clock().now().to_msg()
            path = conv.points_to_path(result.tour_path, frame, stamp)
            markers = conv.tour_to_markers(result.tour_path, result.goals, result.order, snap.obstacles,
                                           frame, stamp, start=snap.start)
            self._tour_pub.publish(path)
            self._markers_pub.publish(markers)
            response.success = True
            response.message = json.dumps(self._summary(result, snap, elapsed, len(path.poses)))
            self.get_logger().info(f"plan_tour: {len(snap.goals)} goals, {len(snap.obstacles)} obstacles, "
                                   f"length {result.tour_length:.6g}, order {result.order}, "
                                   f"{elapsed:.3f} s (legs reused {result.pairwise.stats.get('reused', 0)}, "
                                   f"planned {result.pairwise.stats.get('planned', 0)}); "
                                   f"published {len(path.poses)} poses on "
                                   f"{self.resolve_topic_name('tour')}"
                                   + (" (best tour found when the time budget ran out)"
                                      if result.budget_hit else ""))
        except Exception as e:  # noqa: BLE001 - every failure becomes an answer
            text = self._failure_text(e, "plan_tour")
            if isinstance(e, VerificationError):
                if snap is not None:
                    text += self._save_failure(snap, snap.goals, snap.start, "plan_tour", str(e))
                self.get_logger().error(f"plan_tour: {text}")
            else:
                self.get_logger().warn(f"plan_tour failed: {text}")
            response.success, response.message = False, text
        finally:
            self._plan_lock.release()
        return response

    @staticmethod
    def _plan_verified(snap: _Snapshot, deadline: float | None, cache: LegCache | None = None) -> Any:
        """Plan the snapshot (reusing the legs of ``cache`` that provably stay shortest); a
        tour the planner did not verify (``planning.verify`` false) is verified here, so
        that no tour leaves the node unchecked. Errors name goals by their index in the
        goals message."""
        try:
            result = planner.plan_request(snap.obstacles, snap.goals, snap.start, snap.params, deadline,
                                          cache=cache)
            if not result.verified:
                try:
                    planner.verify_tour_path(snap.obstacles, snap.params["robot_radius"], result.tour_path)
                except VerificationError:
                    if cache is not None:
                        cache.clear()
                    raise
            return result
        except (InputError, PlanningError) as e:
            msg = renumber_goals(str(e), snap.goal_indices)
            if msg != str(e):
                raise type(e)(msg) from e
            raise

    def _save_failure(self, snap: _Snapshot | None, goals: np.ndarray | None, start: np.ndarray | None,
                      what: str, why: str) -> str:
        """Save the scene of a failed verification into ``failure_dir``; returns the text to
        append to the answer (where it went, or why it was not saved)."""
        if snap is None or goals is None:
            return ""
        folder = str(self.get_parameter("failure_dir").value)
        if not folder:
            return " (failure_dir is empty: scene not saved)"
        try:
            scene = scene_from_parts(frame_id=snap.params["frame_id"], robot_radius=snap.params["robot_radius"],
                                     obstacles=list(snap.obstacles), goals=goals, start=start)
            self._failures_saved += 1
            stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
            path = os.path.join(os.path.expanduser(folder),
                                f"{what}_{stamp}_{os.getpid()}_{self._failures_saved}.yaml")
            save_scene(scene, path, params=dict(snap.params),
                       comment=f"Saved by the path_coordinator node: {what} failed the independent fcl "
                               f"check (a planner bug).\n{why}\nReplay: pathcoord plan THIS_FILE")
        except Exception as e:  # noqa: BLE001 - saving is best effort; the answer goes out anyway
            self.get_logger().error(f"could not save the failing scene: {type(e).__name__}: {e}")
            return f" (the scene could not be saved: {e})"
        self.get_logger().error(f"{what}: the failing scene is saved in {path}")
        return f"; scene saved in {path}"

    def _failure_text(self, e: Exception, what: str) -> str:
        if isinstance(e, VerificationError):
            return (f"planner bug: the planned {'tour' if what == 'plan_tour' else 'path'} failed the "
                    f"independent collision check and was not published: {e}")
        if isinstance(e, BudgetExceeded):
            budget = self.get_parameter("planning.time_budget").value
            return f"time budget exceeded ({budget:g} s, parameter planning.time_budget): {e}"
        if isinstance(e, InputError):
            return str(e)
        if isinstance(e, PlanningError):
            return f"planning failed: {e}"
        if isinstance(e, _ShuttingDown):
            return str(e)
        self.get_logger().error(f"{what}: unexpected error\n{traceback.format_exc()}")
        return f"internal error ({type(e).__name__}: {e}); the node stays ready"

    @staticmethod
    def _summary(result: Any, snap: _Snapshot, elapsed: float, poses: int) -> dict[str, Any]:
        """The plan_tour answer: one JSON object (INTERFACE.md keys first)."""
        rj = result.to_json()
        assert snap.goal_indices is not None
        return {
            "order": rj["order"],
            "length": rj["tour_length"],
            "goals": len(rj["goals"]),
            "planning_time_s": round(elapsed, 6),
            "timing": rj["timing"],
            "tsp": rj.get("tsp"),
            "verified": rj.get("verified"),
            "budget_hit": bool(rj.get("budget_hit", False)),
            "goal_indices": [int(i) for i in snap.goal_indices],
            "start": rj.get("start"),
            "obstacles": len(snap.obstacles),
            "frame_id": snap.params["frame_id"],
            "tour_poses": poses,
            "pairwise": rj.get("pairwise"),
            "legs_reused": int(rj.get("pairwise", {}).get("reused", 0)),
            "legs_planned": int(rj.get("pairwise", {}).get("planned", 0)),
            "warnings": list(rj.get("warnings", [])) + ([snap.goals_note] if snap.goals_note else []),
        }

    def _on_plan_path(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        t0 = time.monotonic()
        snap = self._snapshot()
        frame = snap.params["frame_id"]
        stamp = self.get_clock().now().to_msg()
        response.plan = Path(header=Header(frame_id=frame, stamp=stamp))
        p = q = None
        try:
            problem = self._frame_problems(snap, need_goals=False)
            if problem is not None:
                raise InputError(problem)
            p = conv.pose_stamped_to_point(request.start, frame, "plan_path start")
            q = conv.pose_stamped_to_point(request.goal, frame, "plan_path goal")
            deadline = self._deadline(t0, snap.params)
            length, points = self._run_worker(
                lambda: planner.plan_single_path(snap.obstacles, p, q, snap.params, deadline),
                self._hard_deadline(deadline))
            o = request.goal.pose.orientation
            v = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
            if np.all(np.isfinite(v)) and np.linalg.norm(v) > 1e-9:  # the goal's own heading, normalised
                v /= np.linalg.norm(v)
                final = Quaternion(x=v[0], y=v[1], z=v[2], w=v[3])
            else:
                final = None  # no usable goal orientation: keep the direction of travel
            response.plan = conv.points_to_path(points, frame, stamp, final_orientation=final)
            self.get_logger().info(f"plan_path: length {float(length):.6g}, "
                                   f"{len(response.plan.poses)} poses, {time.monotonic() - t0:.3f} s")
        except Exception as e:  # noqa: BLE001 - every failure becomes an empty plan
            response.plan = Path(header=Header(frame_id=frame, stamp=stamp))
            why = _path_point_names(self._failure_text(e, "plan_path"))
            if isinstance(e, VerificationError) and p is not None and q is not None:
                why += self._save_failure(snap, np.vstack([p, q]), None, "plan_path", str(e))
                self.get_logger().error(f"plan_path failed (empty plan returned): {why}")
            else:
                self.get_logger().warn(f"plan_path failed (empty plan returned): {why}")
        return response


def _path_point_names(text: str) -> str:
    """plan_path validates its two poses as goals 0 and 1: name them as the caller knows them."""
    text = re.sub(r"\bgoals 0 and 1 coincide", "the start and the goal coincide", text)
    text = re.sub(r"\bgoal 0\b", "the start", text)
    return re.sub(r"\bgoal 1\b", "the goal", text)


def main(args: list[str] | None = None) -> int:
    """Console entry point ``path_coordinator`` (what ``ros2 run pathcoord_ros path_coordinator`` runs).

    The Jazzy shape (ros2/demos, ros2/examples): init, node, MultiThreadedExecutor, spin
    until Ctrl-C or an external shutdown, then shut down in order. The node is built
    inside the ``try`` too, so a Ctrl-C during start-up also ends cleanly (status 0); a
    bad start-up parameter ends with status 2 and the reason on stderr.
    """
    rclpy.init(args=args)
    node: PathCoordinator | None = None
    # Threads: one tour plan, immediate refusals of a second one, plan_path, the inputs.
    executor = MultiThreadedExecutor(num_threads=4)
    try:
        node = PathCoordinator()
        executor.add_node(node)
        executor.spin()
    except ParameterError as e:
        print(f"{NODE_NAME}: bad parameter: {e}", file=sys.stderr, flush=True)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

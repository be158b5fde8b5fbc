"""The ``path_coordinator`` ROS 2 node: a thin adapter over :mod:`pathcoord_ros.core`.

Interface (docs/INTERFACE.md; every name relative, so the node can be namespaced and
remapped):

- subscriptions ``obstacles`` (visualization_msgs/MarkerArray; reliable, transient local
  by default, volatile with ``obstacles_transient_local: false``), ``goals``
  (geometry_msgs/PoseArray; reliable, volatile) and ``start`` (geometry_msgs/PoseStamped;
  reliable, volatile);
- services ``plan_tour`` (pathcoord_interfaces/PlanTour) and ``plan_path``
  (nav_msgs/GetPlan); action ``compute_tour`` (pathcoord_interfaces/ComputeTour): the same
  plan as ``plan_tour`` with feedback and cancel;
- publishers ``tour`` (nav_msgs/Path) and ``tour_markers`` (visualization_msgs/MarkerArray),
  both reliable + transient local + depth 1: latched, like Nav2's map, so a subscriber
  that starts after the plan still gets the last tour.

Policies:

- **Typed answers.** ``plan_tour`` and ``compute_tour`` answer alike
  (:mod:`.tour_answer`): ``error_code`` (one per kind of failure) and ``error_msg``
  naming the culprit, the tour, order, length, legs, time, ``budget_hit``, warnings and
  ``details_json``. The request may carry the goals (empty: the topic's), the start
  (``use_start``), a time budget (0: the parameter's) and ``open_tour``.
- **Snapshot.** ``plan_tour`` copies the obstacles, goals, start and parameters when the
  request arrives (amended by the request) and plans that copy within the budget; messages and
  parameter changes that arrive meanwhile are taken in (subscriptions run in their own
  callback groups of a MultiThreadedExecutor: one for obstacles, one for goals and
  start, so that a slow mesh does not hold up the goals) and count for the next plan.
- **One tour plan at a time**, across ``plan_tour`` and ``compute_tour``: a request (or
  goal) that arrives while a tour is being planned is answered at once with ``BUSY``
  and "a plan is already running" (it is not queued: a caller that wants to wait can
  simply call again; a goal is accepted and aborted with BUSY, so that the caller gets
  the code). Both therefore sit in a reentrant callback group guarded by a non-blocking
  lock, not in a mutually exclusive group, which would queue the second request.
- **Feedback and cancel.** ``compute_tour`` sends feedback at every stage and every
  FEEDBACK_PERIOD s within one (stage, legs done / total, best tour length, elapsed),
  from the core's progress events. A cancel request is honoured at the plan's next
  progress event (the callback raises PlanCanceled), or, after CANCEL_GRACE s, by
  raising PlanCanceled in the planning thread (as the budget's forced stop does): the
  answer is CANCELED, nothing is published, the node is ready.
- ``plan_path`` requests are served one after the other (their own mutually exclusive
  group), independently of a running tour plan. Each pose of the answer faces along
  the path; the last one takes the requested goal's orientation (as Nav2 planners do).
- **Failures.** A plan that fails (no goals yet, a goal inside an obstacle, a frame
  mismatch, the time budget exceeded, ...) answers its error code with the reason in
  words, publishes an empty ``tour`` and a DELETEALL on ``tour_markers`` (so that no
  stale tour stays latched for a subscriber that joins later) and leaves the node ready
  for the next request; a canceled ``compute_tour`` publishes nothing at all. ``plan_path``
  answers an empty ``plan`` and logs the reason (GetPlan has no message field).
- **Parameters.** ``frame_id`` and ``obstacles_transient_local`` are read-only (fixed at
  start-up, as in Nav2); the others may change at run time and count from the next
  plan. A parameter is acted on only when its value changes (tools re-send values).
- **QoS.** The default transient-local ``obstacles`` subscription does not match a
  volatile publisher; a plan that finds no obstacles while such a publisher exists says
  so (log and answer ``warnings``), naming it.
- **Frames.** Compared as tf2 does (``/map`` is ``map``); an empty ``frame_id`` is
  refused by name. A start older than ``start_timeout`` s (0: never) is forgotten.
- **Markers.** ``lifetime`` is honoured (the obstacle expires as RViz's marker does);
  MESH_RESOURCE markers are converted once per mesh file stamp and scale
  (:class:`~pathcoord_ros.ros.conversions.MeshCache`).
- **Logs.** Routine input at DEBUG (INFO for the first message of each kind); a bad
  marker warns once per ``ns/id`` while it stays bad; goal/start warnings throttled.
- **Time budget.** ``planning.time_budget`` counts from the request's arrival. Running
  out while the pairwise paths are planned fails the request ("time budget exceeded");
  running out during the TSP search keeps the best tour found so far, which is
  published like any other, and the answer says so (``budget_hit`` and a warning).
  The core checks the deadline between its stages and chunks; should a stage overrun
  anyway, the node stops the planning thread by force ``budget_grace`` seconds after the
  budget (an asynchronous BudgetExceeded, delivered between two Python
  bytecodes) and answers "time budget exceeded (stopped by force ...)".
- **Verified before published.** Every tour the node publishes has passed the
  independent python-fcl check against the ORIGINAL obstacles (the planner's check of
  every path, or, with ``planning.verify`` false, the node's own check of the tour). A
  tour that fails it is a planner bug: nothing is published, the answer is
  PLANNER_BUG with "planner bug: ...", an error is logged and the scene (the
  snapshot's obstacles as vertex lists, goals, start, robot_radius, frame_id and
  parameters) is saved as a scene YAML file in ``failure_dir`` for a regression test
  (``pathcoord plan FILE`` replays it with the same parameters).
- **Never dies.** Every callback catches everything: a bug in converting one message is
  logged with its traceback and the message is dropped; the obstacle set, the goals and
  the start held so far stay as they were (updates are applied to a copy and swapped in
  whole).
- **Bad input.** A bad marker is dropped with a warning naming ``ns/id``, the rest of
  its message is kept. A goal list is one unit: a pose with a non-finite position or
  beyond 1e9 m, or a message in another frame, refuses the whole list with
  INVALID_GOAL naming the pose's index (in a request at once; on the ``goals`` topic the
  next plan over the topic's goals reports it, rather than planning old goals or a part
  of the new ones). Duplicate goals (closer than 1e-9 x the scene size) make the plan fail
  naming both; they are not merged, since a goal's index is its identity. An empty
  goals message fails the next plan with "no goals"; a single goal gives the trivial
  tour (from the start to it and back, if a start is known). A bad start is remembered as bad, and plans fail
  naming it until a good start arrives (or ``start_timeout`` forgets it). Data stays
  tagged with the frame it came in (and plans fail with "frame mismatch" should it
  differ from the snapshot's ``frame_id``).
- **Shutdown.** Planning runs in a daemon worker thread. On Ctrl-C/SIGTERM the console
  script aborts the running plans (:meth:`PathCoordinator.request_stop`), keeps
  spinning until their answers ("the node is shutting down") are sent, and only then
  destroys the node (rclpy 7.1's ``Executor.shutdown()`` does not wait for callbacks).
- **Replanning.** The node keeps the legs of its last tour plan (a
  :class:`~pathcoord_ros.core.legs.cache.LegCache`) and the next plan reuses every leg that
  provably stays shortest after the change of obstacles and goals since; the answer says
  ``legs_reused`` and ``legs_planned`` (details under ``pairwise.cache``).
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import datetime
from typing import Any, TypeVar

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray, PoseStamped, Quaternion
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from pathcoord_interfaces.action import ComputeTour
from pathcoord_interfaces.srv import PlanTour

from ..core.base.errors import (
    BudgetExceeded,
    InputError,
    InvalidGoalError,
    InvalidStartError,
    ParameterError,
    PlanCanceled,
    PlanningError,
    VerificationError,
)
from ..core.base.params import PARAM_SPECS, SPECS, Params, ParamSpec
from ..core.base.progress import Progress
from ..core.base.termination import Termination
from ..core.coordinator import planner
from ..core.coordinator.warmup import load_kernels
from ..core.legs.cache import LegCache
from ..core.world.geometry import ConvexPolyhedron
from ..core.world.scene import save_scene, scene_from_parts
from . import conversions as conv
from . import tour_answer as answer
from .tour_answer import FrameMismatchError, NoGoalsError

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

#: Parameters fixed at start-up (as Nav2 makes its frame and QoS parameters): the frame all
#: held data is tagged with, and the durability of the obstacles subscription (re-creating
#: it would make every latched publisher replay its history in no fixed order).
READ_ONLY_PARAMS = frozenset({"frame_id", "obstacles_transient_local"})
#: Seconds between two repeats of a warning about routine input (goals, start).
INPUT_WARN_THROTTLE_S = 10.0


class _HardStop(BudgetExceeded):
    """Raised asynchronously in a planning thread that overran its budget + grace."""


class _ForcedCancel(PlanCanceled):
    """Raised asynchronously in a planning thread whose plan was canceled and that did not
    stop by itself within CANCEL_GRACE."""


#: Seconds between two action feedbacks within a stage (a new stage is sent at once).
FEEDBACK_PERIOD = 0.25
#: Seconds a canceled plan gets to stop at its next progress event before it is stopped
#: by force (the action answers a cancel within 0.5 s).
CANCEL_GRACE = 0.15


def _async_raise(thread_id: int, exc_type: type[BaseException]) -> bool:
    """Raise ``exc_type`` in the thread ``thread_id`` at its next Python bytecode (CPython's
    PyThreadState_SetAsyncExc); False if no such thread."""
    n = ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc_type))
    if n > 1:  # pragma: no cover - cannot happen with a valid id; undo as documented
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), None)
        return False
    return n == 1


def obstacles_qos(transient_local: bool) -> QoSProfile:
    """QoS of the ``obstacles`` subscription: reliable, transient local (latched) or volatile."""
    return QoSProfile(depth=OBSTACLES_DEPTH, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                      else DurabilityPolicy.VOLATILE)


def parameter_descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of a parameter: type, description, range, choices."""
    d = ParameterDescriptor(name=spec.name, type=_PTYPE[spec.type].value, description=spec.description,
                            read_only=spec.name in READ_ONLY_PARAMS)
    if spec.type is float and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                     step=0.0)]
    elif spec.type is int and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d


class _ShuttingDown(Exception):
    """The node is shutting down (or was deactivated) while a plan was running."""


def incompatible_publishers(node: Node, topic: str, sub_qos: QoSProfile) -> list[str]:
    """Names of the publishers on ``topic`` whose QoS cannot match a subscription with
    ``sub_qos``: volatile ones for a transient-local subscription, best-effort ones for a
    reliable one (the DDS request-offer rules)."""
    out = []
    for info in node.get_publishers_info_by_topic(topic):
        q = info.qos_profile
        why = []
        if (sub_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and q.durability == DurabilityPolicy.VOLATILE):
            why.append("volatile durability")
        if sub_qos.reliability == ReliabilityPolicy.RELIABLE and q.reliability == ReliabilityPolicy.BEST_EFFORT:
            why.append("best-effort reliability")
        if why:
            ns = info.node_namespace.rstrip("/")
            out.append(f"{ns}/{info.node_name} ({' and '.join(why)})")
    return out


@dataclass(frozen=True)
class _Snapshot:
    """The inputs of one plan, copied when the request arrived."""

    obstacles: list[ConvexPolyhedron]
    obstacle_frames: dict[str, str]
    goals: np.ndarray | None
    goals_frame: str
    goals_error: str | None
    start: np.ndarray | None
    start_frame: str
    start_error: str | None
    params: Params
    notes: tuple[str, ...] = ()
    #: original meshes of decomposed obstacles by name (verification against the mesh)
    meshes: dict[str, Any] = field(default_factory=dict)


class PathCoordinator(Node):
    """The Path Coordinator node (see the module docstring for its interface and policies).

    ``kwargs`` go to :class:`rclpy.node.Node` (``context``, ``namespace``,
    ``parameter_overrides``, ...). Raises :class:`~pathcoord_ros.core.base.errors.ParameterError`
    when a parameter given at start-up (e.g. in the params file) is invalid.

    The parameters are declared here; the topics and services are made by
    :meth:`_create_interfaces`, here too unless a subclass sets ``_CREATE_AT_INIT`` False
    (the lifecycle variant, :mod:`pathcoord_ros.ros.lifecycle`, makes them on configure).
    """

    _CREATE_AT_INIT = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._declare_parameters()
        except ParameterError:
            self.destroy_node()
            raise
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._param_values: dict[str, Any] = {n: self.get_parameter(n).value for n in SPECS}

        self._state_lock = threading.Lock()  # guards the input state below
        self._plan_lock = threading.Lock()  # held while a tour is planned
        self._stopping = threading.Event()  # set: running plans are aborted, new ones refused
        self._stop_reason = "the node is shutting down"
        self.mesh_cache = conv.MeshCache()
        self._reset_inputs()
        self._failures_saved = 0
        # The legs of the last tour plan, reused by the next one where they provably stay shortest.
        self._leg_cache = LegCache()
        self._obstacles_group = MutuallyExclusiveCallbackGroup()  # in order, one at a time
        self._inputs_group = MutuallyExclusiveCallbackGroup()  # goals and start
        self._tour_group = ReentrantCallbackGroup()
        self._path_group = MutuallyExclusiveCallbackGroup()
        self._interfaces: list[Any] = []
        # the compiled kernels are loaded before the node says it is ready, so that the
        # first request does not pay for them (once per process)
        t_kernels = load_kernels()
        if t_kernels > 0:
            self.get_logger().debug(f"compiled kernels loaded in {t_kernels * 1e3:.0f} ms")
        if self._CREATE_AT_INIT:
            self._create_interfaces()

    def _reset_inputs(self) -> None:
        """Forget every obstacle, goal and start (start-up, lifecycle cleanup)."""
        with self._state_lock:
            self._obstacles: dict[conv.ObstacleKey, conv.ObstacleUpdate] = {}
            self._expires: dict[conv.ObstacleKey, float] = {}  # monotonic time an obstacle expires
            self._warned_markers: set[conv.ObstacleKey] = set()
            self._seen: set[str] = set()  # input kinds logged at INFO once (then DEBUG)
            self._goals: np.ndarray | None = None
            self._goals_frame = ""
            self._goals_error: str | None = None  # why the last goals message was refused
            self._start: np.ndarray | None = None
            self._start_frame = ""
            self._start_error: str | None = None
            self._start_time = 0.0  # monotonic arrival time of the start (or of its rejection)

    def _create_publisher_latched(self, msg_type: Any, topic: str) -> Any:
        """An output publisher (the lifecycle variant makes lifecycle publishers)."""
        return self.create_publisher(msg_type, topic, LATCHED_QOS)

    def _create_interfaces(self) -> None:
        """Publishers, subscriptions and services (see the module docstring)."""
        self._tour_pub = self._create_publisher_latched(Path, "tour")
        self._markers_pub = self._create_publisher_latched(MarkerArray, "tour_markers")
        self._obstacles_sub = self._subscribe_obstacles()
        self._goals_sub = self.create_subscription(PoseArray, "goals", self._on_goals, INPUT_QOS,
                                                   callback_group=self._inputs_group)
        self._start_sub = self.create_subscription(PoseStamped, "start", self._on_start, INPUT_QOS,
                                                   callback_group=self._inputs_group)
        self._tour_srv = self.create_service(PlanTour, "plan_tour", self._on_plan_tour,
                                             callback_group=self._tour_group)
        self._tour_action = ActionServer(self, ComputeTour, "compute_tour", execute_callback=self._on_compute_tour,
                                         goal_callback=lambda goal: GoalResponse.ACCEPT,
                                         cancel_callback=lambda handle: CancelResponse.ACCEPT,
                                         callback_group=self._tour_group)
        self._path_srv = self.create_service(GetPlan, "plan_path", self._on_plan_path,
                                             callback_group=self._path_group)
        self._interfaces = [self._tour_pub, self._markers_pub, self._obstacles_sub, self._goals_sub,
                            self._start_sub, self._tour_srv, self._path_srv, self._tour_action]
        self.get_logger().info(
            f"ready: frame_id {self._frame()!r}, obstacles on {self.resolve_topic_name('obstacles')} "
            f"({'transient local' if self._bool('obstacles_transient_local') else 'volatile'}), "
            f"goals on {self.resolve_topic_name('goals')}, services "
            f"{self.resolve_service_name('plan_tour')} and {self.resolve_service_name('plan_path')}, "
            f"action {self.resolve_service_name('compute_tour')}")

    def _destroy_interfaces(self) -> None:
        """Undo :meth:`_create_interfaces` (lifecycle cleanup)."""
        for entity in self._interfaces:
            if hasattr(self, "destroy_lifecycle_publisher") and entity in (self._tour_pub, self._markers_pub):
                self.destroy_lifecycle_publisher(entity)
            elif entity is self._tour_action:
                entity.destroy()
            elif entity in (self._tour_srv, self._path_srv):
                self.destroy_service(entity)
            elif entity in (self._tour_pub, self._markers_pub):
                self.destroy_publisher(entity)
            else:
                self.destroy_subscription(entity)
        self._interfaces = []

    def request_stop(self, reason: str = "the node is shutting down") -> None:
        """Abort running plans (each answers ``success: false`` with ``reason``) and refuse
        new ones until :meth:`resume`. Used before the node is destroyed, so that no
        request is left without an answer, and by lifecycle deactivation."""
        self._stop_reason = reason
        self._stopping.set()

    def resume(self) -> None:
        """Accept plans again after :meth:`request_stop` (lifecycle activation)."""
        self._stopping.clear()

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        for spec in PARAM_SPECS:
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
        """The node's frame, as tf2 compares frames (no leading slash)."""
        return conv.normalize_frame(str(self.get_parameter("frame_id").value))

    def _bool(self, name: str) -> bool:
        return bool(self.get_parameter(name).value)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse a run-time set of a wrong type or out of range, saying why."""
        for p in parameters:
            spec = SPECS.get(p.name)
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
        """Act on a parameter only when its value changed: tools such as ``ros2 param load``
        or rqt re-send every value, which must be a no-op. (``frame_id`` and the QoS
        parameter, whose change would need new subscriptions, are read-only.)"""
        for p in parameters:
            if p.name not in SPECS or self._param_values.get(p.name) == p.value:
                continue
            old, self._param_values[p.name] = self._param_values.get(p.name), p.value
            self.get_logger().info(f"parameter {p.name}: {old!r} -> {p.value!r} (counts from the next plan)")

    # ------------------------------------------------------------------ inputs
    def _subscribe_obstacles(self) -> Any:
        return self.create_subscription(MarkerArray, "obstacles", self._on_obstacles,
                                        obstacles_qos(self._bool("obstacles_transient_local")),
                                        callback_group=self._obstacles_group)

    def _routine(self, kind: str, text: str) -> None:
        """Log a routine input line: INFO for the first message of ``kind``, DEBUG after
        (a robot publishing its start at 30 Hz must not flood /rosout)."""
        if kind in self._seen:
            self.get_logger().debug(text)
        else:
            self._seen.add(kind)
            self.get_logger().info(f"{text} (first {kind} message; later ones are logged at DEBUG)")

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
        mesh_options = {k: self.get_parameter(k).value for k in ("mesh.decomposition", "mesh.cache_dir")}
        updates, warnings = conv.markers_to_updates(msg, self._frame(), self.mesh_cache, mesh_options)
        now = time.monotonic()
        with self._state_lock:
            # One WARN per marker while it keeps giving warnings (rejected, or accepted with a
            # loader's note such as a simplified mesh hull); a marker that comes in clean
            # again may warn anew later.
            warned_now = {w.key for w in warnings}
            for u in updates:
                if u.key is not None and u.key not in warned_now:
                    self._warned_markers.discard(u.key)
            fresh = [w for w in warnings if w.key is None or w.key not in self._warned_markers]
            self._warned_markers.update(k for k in warned_now if k is not None)
            store = conv.apply_updates(self._obstacles, updates)
            expires = dict(self._expires)
            for u in updates:
                if u.action == "add" and u.key is not None:
                    if u.lifetime > 0:
                        expires[u.key] = now + u.lifetime
                    else:
                        expires.pop(u.key, None)
            self._obstacles = store
            self._expires = {k: t for k, t in expires.items() if k in store}
            self._expire_obstacles(now)
            count = len(self._obstacles)
        for w in warnings:  # one WARN per marker (ns, id) while it stays bad; repeats at DEBUG
            if w in fresh:
                self.get_logger().warn(f"{w} (said once per marker; repeats are logged at DEBUG)")
            else:
                self.get_logger().debug(w)
        self._routine("obstacles", f"obstacles: {len(msg.markers)} markers, {len(updates)} accepted, "
                                   f"{len(warnings)} warnings; {count} obstacles now")

    def _expire_obstacles(self, now: float) -> None:
        """Drop the obstacles whose marker ``lifetime`` has run out (as RViz drops the
        marker). Call with ``_state_lock`` held."""
        gone = [k for k, t in self._expires.items() if t <= now]
        if gone:
            self._obstacles = {k: v for k, v in self._obstacles.items() if k not in gone}
            for k in gone:
                del self._expires[k]
            self.get_logger().debug(f"obstacles expired (marker lifetime): "
                                    f"{', '.join(conv.marker_name(*k) for k in sorted(gone))}")

    def _take_goals(self, msg: PoseArray) -> None:
        """A goals message replaces the goal list, all or nothing: one bad pose refuses the
        whole message, and the next plan that uses the topic's goals answers INVALID_GOAL
        naming it (rather than planning old goals or a part of the new ones)."""
        frame = self._frame()
        try:
            goals = conv.pose_array_to_goals(msg, frame)
        except InvalidGoalError as e:
            self.get_logger().warn(f"{e}; the next plan over the goals topic fails until good goals arrive",
                                   throttle_duration_sec=INPUT_WARN_THROTTLE_S)
            with self._state_lock:
                self._goals, self._goals_frame = None, frame
                self._goals_error = str(e)
            return
        with self._state_lock:
            self._goals, self._goals_frame = goals, frame
            self._goals_error = None
        self._routine("goals", f"goals: {len(goals)} poses accepted")

    def _take_start(self, msg: PoseStamped) -> None:
        frame = self._frame()
        try:
            p = conv.pose_stamped_to_point(msg, frame, "start")
        except InputError as e:
            self.get_logger().warn(f"{e}; start rejected (plans fail until a good start arrives)",
                                   throttle_duration_sec=INPUT_WARN_THROTTLE_S)
            with self._state_lock:
                self._start, self._start_error, self._start_time = None, str(e), time.monotonic()
            return
        with self._state_lock:
            self._start, self._start_frame, self._start_error = p, frame, None
            self._start_time = time.monotonic()
        self._routine("start", f"start: {p.tolist()}")

    def inputs(self) -> dict[str, Any]:
        """What the node holds now: obstacle names (sorted by key), goal count (None before
        any goals message) and start (None if unknown) — for logs, tests and tools."""
        with self._state_lock:
            self._expire_obstacles(time.monotonic())
            return {
                "obstacles": [self._obstacles[k].obstacle.name for k in sorted(self._obstacles)],
                "goals": None if self._goals is None else len(self._goals),
                "start": None if self._start is None else self._start.tolist(),
            }

    def _snapshot(self) -> _Snapshot:
        """Copy of the current inputs and parameters (planning never sees later changes)."""
        params = self.current_params()
        timeout = float(self.get_parameter("start_timeout").value)
        with self._state_lock:
            now = time.monotonic()
            self._expire_obstacles(now)
            notes: list[str] = []
            if (timeout > 0 and (self._start is not None or self._start_error is not None)
                    and now - self._start_time > timeout):
                notes.append(f"the last start arrived {now - self._start_time:.3g} s ago, more than "
                             f"start_timeout ({timeout:g} s): it is forgotten, the tour has no start")
                self._start, self._start_error = None, None
            entries = [self._obstacles[k] for k in sorted(self._obstacles)]
            return _Snapshot(
                notes=tuple(notes),
                obstacles=[p for e in entries for p in e.all_pieces],
                obstacle_frames={e.obstacle.name: e.frame_id for e in entries if e.obstacle is not None},
                goals=None if self._goals is None else self._goals.copy(),
                goals_frame=self._goals_frame, goals_error=self._goals_error,
                start=None if self._start is None else self._start.copy(),
                start_frame=self._start_frame, start_error=self._start_error, params=params,
                meshes={e.obstacle.name: e.mesh for e in entries if e.mesh is not None})

    def _frame_problems(self, snap: _Snapshot, need_goals: bool) -> InputError | None:
        """Why the snapshot cannot be planned as it is (a typed error naming it), or None."""
        frame = conv.normalize_frame(snap.params["frame_id"])
        if need_goals:
            if snap.goals_error is not None:
                return InvalidGoalError(f"the last goals message was refused: {snap.goals_error}")
            if snap.goals is None:
                return NoGoalsError("no goals: none in the request and none received yet on "
                                    f"{self.resolve_topic_name('goals')} (geometry_msgs/PoseArray)")
            if len(snap.goals) == 0:
                return NoGoalsError("no goals: the request has none and the last goals message was empty")
            if snap.goals_frame != frame:
                return InvalidGoalError(f"frame mismatch: the goals were given in {snap.goals_frame!r} but "
                                        f"frame_id is now {frame!r}; publish them again")
            if snap.start_error is not None:
                return InvalidStartError(f"the last start message was rejected: {snap.start_error}")
            if snap.start is not None and snap.start_frame != frame:
                return InvalidStartError(f"frame mismatch: the start was given in {snap.start_frame!r} but "
                                         f"frame_id is now {frame!r}; publish it again")
        for name, f in snap.obstacle_frames.items():
            if f != frame:
                return FrameMismatchError(f"frame mismatch: obstacle {name!r} was given in {f!r} but frame_id "
                                          f"is now {frame!r}; publish the obstacles again")
        return None

    # ------------------------------------------------------------------ planning
    def _run_worker(self, fn: Callable[[], T], hard_deadline: float | None = None,
                    canceled: Callable[[], bool] | None = None, on_poll: Callable[[], None] | None = None,
                    stop: Termination | None = None) -> T:
        """Run ``fn`` in a daemon thread and wait for it, giving up if the context shuts down.

        Past ``hard_deadline`` (time.monotonic()) the thread is stopped by force: a
        :class:`_HardStop` is raised in it asynchronously (again every 0.5 s should the
        code under it swallow it), and the call raises ``_HardStop`` once it has ended, so
        that no overrunning plan outlives its answer. Once ``canceled()`` is true, ``fn``
        has :data:`CANCEL_GRACE` s to stop by itself (its progress callback raises
        PlanCanceled); then PlanCanceled is raised in it the same way, and the call raises
        PlanCanceled when it has ended. ``on_poll`` runs in the calling thread every 20 ms
        (the action publishes its feedback there). ``stop`` (the plan's termination
        condition, cancellable) is canceled as soon as ``canceled()`` is true, so that the
        plan stops at its next check; the forced stop is the safety net."""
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
        cancel_at: float | None = None
        cancel_forced_at: float | None = None
        while not done.wait(0.02) and th.is_alive():
            if on_poll is not None:
                on_poll()
            if canceled is not None and canceled():
                now = time.monotonic()
                if cancel_at is None and stop is not None:
                    stop.cancel()
                cancel_at = now if cancel_at is None else cancel_at
                if now > cancel_at + CANCEL_GRACE and (cancel_forced_at is None or now > cancel_forced_at + 0.1):
                    with guard:
                        if state["in_fn"] and th.ident is not None:
                            _async_raise(th.ident, _ForcedCancel)
                            cancel_forced_at = now
            if self._stopping.is_set() or not self.context.ok():
                with guard:  # the plan is abandoned: stop its thread too
                    if state["in_fn"] and th.ident is not None:
                        _async_raise(th.ident, _HardStop)
                raise _ShuttingDown(self._stop_reason if self._stopping.is_set() else "the node is shutting down")
            now = time.monotonic()
            if hard_deadline is not None and now > hard_deadline and (forced_at is None or now > forced_at + 0.5):
                with guard:
                    if state["in_fn"] and th.ident is not None and _async_raise(th.ident, _HardStop):
                        if forced_at is None:
                            self.get_logger().warn("planning overran its time budget + budget_grace; "
                                                   "stopping it by force")
                        forced_at = now
        if on_poll is not None:
            on_poll()
        if cancel_at is not None or (canceled is not None and canceled()):
            raise PlanCanceled("canceled by the caller")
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

    def _qos_note(self, snap: _Snapshot) -> _Snapshot:
        """A plan without obstacles while a publisher of ``obstacles`` with incompatible QoS
        exists (a volatile publisher never matches the default transient-local
        subscription): say so in the log and in the answer's warnings."""
        if snap.obstacles or not self._interfaces:
            return snap
        topic = self._obstacles_sub.topic_name
        bad = incompatible_publishers(self, topic, self._obstacles_sub.qos_profile)
        if not bad:
            return snap
        tl = self._bool("obstacles_transient_local")
        note = (f"no obstacles: the publisher(s) {', '.join(bad)} of {topic} offer a QoS that does not "
                f"match the node's {'transient-local' if tl else 'volatile'} reliable subscription, so "
                f"their obstacles are never received; publish obstacles reliable"
                + (" and transient local, or start the node with obstacles_transient_local:=false"
                   if tl else ""))
        self.get_logger().warn(note)
        return replace(snap, notes=(*snap.notes, note))

    def _publish_cleared(self) -> None:
        """After a failed plan: an empty tour and a DELETEALL on tour_markers, so that no
        stale tour stays latched for a subscriber that joins later."""
        try:
            header = Header(frame_id=self._frame(), stamp=self.get_clock().now().to_msg())
            self._tour_pub.publish(Path(header=header))
            self._markers_pub.publish(MarkerArray(markers=[conv.delete_all_marker(header)]))
        except Exception as e:  # noqa: BLE001 - the answer goes out anyway
            self.get_logger().error(f"could not clear the latched tour: {type(e).__name__}: {e}")

    def _on_plan_tour(self, request: PlanTour.Request, response: PlanTour.Response) -> PlanTour.Response:
        """The typed ``plan_tour`` service: plan, publish, answer (every failure a code)."""
        return self._plan_tour(request, response, "plan_tour")

    def _on_compute_tour(self, goal_handle: Any) -> ComputeTour.Result:
        """The ``compute_tour`` action: the same plan as ``plan_tour``, with feedback (every
        stage, and every few hundred ms while legs are planned) and cancel (the plan stops
        within 0.5 s, nothing is published, the node stays ready)."""
        result = ComputeTour.Result()
        events: deque[Progress] = deque()  # filled by the planning thread, drained here
        t0 = time.monotonic()
        state: dict[str, Any] = {"ev": None, "sent_ev": None, "sent": 0.0}

        def send(ev: Progress, now: float) -> None:
            goal_handle.publish_feedback(ComputeTour.Feedback(
                stage=ev.stage, legs_done=max(0, ev.legs_done), legs_total=max(0, ev.legs_total),
                best_length=float(ev.best_length or 0.0), elapsed=now - t0))
            state.update(sent_ev=ev, sent=now)

        def send_feedback() -> None:
            """A new stage at once; within a stage, the latest counts (or, when none came,
            the same ones with a later ``elapsed``) every FEEDBACK_PERIOD s."""
            now = time.monotonic()
            while events:
                ev = events.popleft()
                if state["sent_ev"] is None or ev.stage != state["sent_ev"].stage:
                    send(ev, now)
                state["ev"] = ev
            ev = state["ev"]
            if (ev is not None and (ev is not state["sent_ev"] or ev.stage != "done")
                    and now - state["sent"] >= FEEDBACK_PERIOD):
                send(ev, now)

        self._plan_tour(goal_handle.request, result, "compute_tour", progress=events.append,
                        canceled=lambda: goal_handle.is_cancel_requested, on_poll=send_feedback)
        if result.error_code == answer.NONE:
            goal_handle.succeed()
        elif result.error_code == answer.CANCELED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    def _request_snapshot(self, request: Any, snap: _Snapshot) -> _Snapshot:
        """The snapshot as the request amends it: its goals (when it has any: they replace
        the topic's, validated as one unit), its start (``use_start``), its time budget
        (> 0) and ``open_tour``."""
        frame = conv.normalize_frame(snap.params["frame_id"])
        changes: dict[str, Any] = {}
        if len(request.goals.poses):
            goals = conv.pose_array_to_goals(request.goals, frame, "the request's goals")
            changes.update(goals=goals, goals_frame=frame, goals_error=None)
        if request.use_start:
            try:
                start = conv.pose_stamped_to_point(request.start, frame, "the request's start")
            except InputError as e:
                raise InvalidStartError(str(e)) from None
            changes.update(start=start, start_frame=frame, start_error=None)
        values: dict[str, Any] = {}
        if request.time_budget != 0.0:
            if not np.isfinite(request.time_budget) or request.time_budget < 0:
                raise InputError(f"time_budget must be >= 0 seconds (0: the node's planning.time_budget), "
                                 f"got {request.time_budget!r}")
            values["planning.time_budget"] = float(request.time_budget)
        if request.open_tour:
            values["tour.open"] = True
        if values:
            changes["params"] = snap.params.with_values(values)
        return replace(snap, **changes) if changes else snap

    def _plan_tour(self, request: Any, out: Any, what: str, progress: Callable[[Progress], None] | None = None,
                   canceled: Callable[[], bool] | None = None, on_poll: Callable[[], None] | None = None) -> Any:
        """Plan one tour request (PlanTour request or ComputeTour goal) into ``out`` (the
        response or result): one plan at a time across both (BUSY), the snapshot amended
        by the request, planned in a worker thread, verified, published, answered."""
        t0 = time.monotonic()
        if self._stopping.is_set():
            text = f"refused: {self._stop_reason}"
            self.get_logger().warn(f"{what} {text}")
            return answer.fill_failure(out, answer.UNKNOWN, text, 0.0)
        if not self._plan_lock.acquire(blocking=False):
            self.get_logger().warn(f"{what} refused: {ALREADY_RUNNING}")
            return answer.fill_failure(out, answer.BUSY, ALREADY_RUNNING, 0.0)
        snap: _Snapshot | None = None
        try:
            snap = self._qos_note(self._snapshot())
            snap = self._request_snapshot(request, snap)
            problem = self._frame_problems(snap, need_goals=True)
            if problem is not None:
                raise problem
            assert snap.goals is not None
            deadline = self._deadline(t0, snap.params)
            self.get_logger().info(f"{what}: planning {len(snap.goals)} goals among {len(snap.obstacles)} "
                                   f"obstacles" + (" from the start" if snap.start is not None else "")
                                   + (" (open tour)" if snap.params["tour.open"] else ""))
            stop = Termination.at(deadline) | Termination.cancellable()
            result = self._run_worker(lambda: self._plan_verified(snap, stop, progress, self._leg_cache),
                                      self._hard_deadline(deadline), canceled=canceled, on_poll=on_poll, stop=stop)
            if canceled is not None and canceled():
                raise PlanCanceled("canceled by the caller")  # planned, but too late: publish nothing
            elapsed = time.monotonic() - t0
            frame = conv.normalize_frame(snap.params["frame_id"])
            stamp = self.get_clock().now().to_msg()
            path = conv.points_to_path(result.tour_path, frame, stamp)
            markers = conv.tour_to_markers(result.tour_path, result.goals, result.order, snap.obstacles,
                                           frame, stamp, start=snap.start)
            self._tour_pub.publish(path)
            self._markers_pub.publish(markers)
            warnings = list(result.warnings) + list(snap.notes)
            answer.fill_success(out, result, path, elapsed, warnings,
                                {"goals": len(snap.goals), "obstacles": len({o.name for o in snap.obstacles}),
                                 "frame_id": snap.params["frame_id"], "tour_poses": len(path.poses)})
            self.get_logger().info(f"{what}: {len(snap.goals)} goals, {len(snap.obstacles)} obstacles, "
                                   f"length {result.tour_length:.6g}, order {result.order}, "
                                   f"{elapsed:.3f} s (legs reused {result.pairwise.stats.get('reused', 0)}, "
                                   f"planned {result.pairwise.stats.get('planned', 0)}); "
                                   f"published {len(path.poses)} poses on "
                                   f"{self.resolve_topic_name('tour')}"
                                   + (" (best tour found when the time budget ran out)"
                                      if result.budget_hit else ""))
        except Exception as e:  # noqa: BLE001 - every failure becomes an answer
            code = answer.error_code_of(e)
            text = self._failure_text(e, "plan_tour", snap)
            if isinstance(e, VerificationError):
                if snap is not None:
                    text += self._save_failure(snap, snap.goals, snap.start, "plan_tour", str(e))
                self.get_logger().error(f"{what}: {text}")
            elif isinstance(e, PlanCanceled):
                self.get_logger().info(f"{what}: canceled after {time.monotonic() - t0:.3f} s; nothing published")
            else:
                self.get_logger().warn(f"{what} failed ({answer.CODE_NAMES.get(code, code)}): {text}")
            answer.fill_failure(out, code, text, time.monotonic() - t0,
                                list(snap.notes) if snap is not None else [])
            if not isinstance(e, _ShuttingDown | PlanCanceled):
                self._publish_cleared()
        finally:
            self._plan_lock.release()
        return out

    @staticmethod
    def _plan_verified(snap: _Snapshot, stop: Termination,
                       progress: Callable[[Progress], None] | None = None,
                       cache: LegCache | None = None) -> Any:
        """Plan the snapshot (reusing the legs of ``cache`` that provably stay shortest); a
        tour the planner did not verify (``planning.verify`` false) is verified here, so
        that no tour leaves the node unchecked."""
        mesh_kw = {"meshes": snap.meshes} if snap.meshes else {}
        result = planner.plan_request(snap.obstacles, snap.goals, snap.start, snap.params, stop,
                                      progress=progress, cache=cache, **mesh_kw)
        if not result.verified:
            try:
                planner.verify_tour_path(snap.obstacles, snap.params["robot_radius"], result.tour_path,
                                         **mesh_kw)
            except VerificationError:
                if cache is not None:
                    cache.clear()
                raise
        return result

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
                                     obstacles=list(snap.obstacles), goals=goals, start=start,
                                     meshes=snap.meshes)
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

    def _failure_text(self, e: Exception, what: str, snap: _Snapshot | None = None) -> str:
        if isinstance(e, VerificationError):
            return (f"planner bug: the planned {'tour' if what == 'plan_tour' else 'path'} failed the "
                    f"independent collision check and was not published: {e}")
        if isinstance(e, BudgetExceeded):
            budget = (snap.params if snap is not None else self.current_params())["planning.time_budget"]
            return f"time budget exceeded ({budget:g} s, parameter planning.time_budget): {e}"
        if isinstance(e, PlanCanceled):
            return f"canceled: {e}; nothing was published"
        if isinstance(e, InputError):
            return str(e)
        if isinstance(e, PlanningError):
            return f"planning failed: {e}"
        if isinstance(e, _ShuttingDown):
            return str(e)
        self.get_logger().error(f"{what}: unexpected error\n{traceback.format_exc()}")
        return f"internal error ({type(e).__name__}: {e}); the node stays ready"

    def _on_plan_path(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        t0 = time.monotonic()
        snap = self._qos_note(self._snapshot())
        frame = conv.normalize_frame(snap.params["frame_id"])
        stamp = self.get_clock().now().to_msg()
        response.plan = Path(header=Header(frame_id=frame, stamp=stamp))
        p = q = None
        try:
            if self._stopping.is_set():
                raise _ShuttingDown(f"refused: {self._stop_reason}")
            problem = self._frame_problems(snap, need_goals=False)
            if problem is not None:
                raise problem
            p = conv.pose_stamped_to_point(request.start, frame, "plan_path start")
            q = conv.pose_stamped_to_point(request.goal, frame, "plan_path goal")
            deadline = self._deadline(t0, snap.params)
            length, points = self._run_worker(
                lambda: planner.plan_single_path(snap.obstacles, p, q, snap.params, Termination.at(deadline),
                                                 **({"meshes": snap.meshes} if snap.meshes else {})),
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


def install_stop_handlers() -> threading.Event:
    """SIGINT and SIGTERM set the returned event (instead of rclpy's handler, which shuts
    the context down at once, under any running callback, so that its caller never gets
    an answer). Call after ``rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)``."""
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def _callbacks_running(executor: MultiThreadedExecutor) -> bool:
    """True while a callback the executor started has not finished (its answer sent).
    rclpy 7.1's ``Executor.shutdown()`` does not wait for them; its MultiThreadedExecutor
    keeps them in ``_futures``."""
    return any(not f.done() for f in list(getattr(executor, "_futures", ())))


def spin_until_stopped(node: PathCoordinator, executor: MultiThreadedExecutor, stop: threading.Event,
                       drain_timeout: float = 10.0) -> None:
    """Spin until ``stop`` is set (or the context ends), then shut down in order: abort the
    running plans (:meth:`PathCoordinator.request_stop`, each answers ``success: false``,
    "the node is shutting down") and keep spinning until every started callback has sent
    its answer (at most ``drain_timeout`` s), so that the node is destroyed only after."""
    while not stop.is_set() and executor.context.ok():
        executor.spin_once(timeout_sec=0.1)
    node.request_stop("the node is shutting down; the plan was aborted")
    end = time.monotonic() + drain_timeout
    while (executor.context.ok() and time.monotonic() < end
           and (node.is_planning() or _callbacks_running(executor))):
        executor.spin_once(timeout_sec=0.05)


def run_node(make_node: Callable[[], PathCoordinator], args: list[str] | None = None) -> int:
    """Init, node, MultiThreadedExecutor, spin until Ctrl-C/SIGTERM, then the ordered
    shutdown of :func:`spin_until_stopped`; the exit status (2: bad start-up parameter).
    Shared by the plain and the lifecycle node's console scripts."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = install_stop_handlers()
    node: PathCoordinator | None = None
    # Threads: one tour plan, immediate refusals of a second one, plan_path, the inputs.
    executor = MultiThreadedExecutor(num_threads=4)
    try:
        node = make_node()
        executor.add_node(node)
        spin_until_stopped(node, executor, stop)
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


def main(args: list[str] | None = None) -> int:
    """Console entry point ``path_coordinator`` (what ``ros2 run pathcoord_ros path_coordinator`` runs).

    The Jazzy shape (ros2/demos, ros2/examples): init, node, MultiThreadedExecutor, spin
    until Ctrl-C or an external shutdown, then shut down in order: a running
    ``plan_tour`` or ``plan_path`` is aborted and answered before the node is destroyed.
    A bad start-up parameter ends with status 2 and the reason on stderr.
    """
    return run_node(PathCoordinator, args)


if __name__ == "__main__":
    raise SystemExit(main())

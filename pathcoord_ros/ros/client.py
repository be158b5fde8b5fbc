"""A Python client of the ``path_coordinator`` node: one method per service, action and topic.

Like ``nav2_simple_commander``'s ``BasicNavigator``: the demo, the tests and the
benchmarks drive the node through this one class instead of each keeping its own
``spin_until`` and ``call``. It wraps a node of the caller's (``node``) and either spins
it itself (``executor`` given: a SingleThreadedExecutor of the client's own) or only
waits while another thread spins it (``executor`` None).

    client = PathCoordinatorClient.standalone("tour_client")   # its own context and executor
    client.wait_for_node()
    client.publish_obstacles(markers)                          # latched, after the match
    answer = client.plan_tour(goals=points, min_obstacles_stamp=stamp)
    status, result = client.compute_tour(goals=points, feedback=print)
    status, result = client.compute_fleet_tour(goals=points, robot_starts=[[0, 0, 0], [9, 0, 0]])
    client.close()
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseArray, PoseStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from visualization_msgs.msg import MarkerArray

from pathcoord_interfaces.action import ComputeFleetTour, ComputeTour
from pathcoord_interfaces.srv import PlanTour

from . import conversions as conv
from .publishers import LATCHED_QOS
from .qos import INPUT_QOS

DEFAULT_TIMEOUT = 40.0
NODE_NAME = "path_coordinator"


class ClientTimeout(TimeoutError):
    """The node did not answer (or a condition did not hold) in time; the message says what."""


def tour_request(goals: Any = None, start: Any = None, time_budget: float = 0.0, open_tour: bool = False,
                 frame: str = "map", min_obstacles_stamp: Time | None = None,
                 stamp: Time | None = None) -> PlanTour.Request:
    """A PlanTour request: ``goals`` (n x 3; None = the topic's), ``start`` (a point; None =
    the topic's), ``time_budget`` (0 = the node's), ``open_tour``, ``min_obstacles_stamp``
    (None: zero, plan among the obstacles held now), in ``frame``."""
    req = PlanTour.Request(time_budget=float(time_budget), open_tour=bool(open_tour))
    if goals is not None:
        req.goals = conv.goals_to_pose_array(np.asarray(goals, float).reshape(-1, 3), frame, stamp)
    if start is not None:
        req.use_start = True
        req.start = conv.point_to_pose_stamped(np.asarray(start, float), frame, stamp)
    if min_obstacles_stamp is not None:
        req.min_obstacles_stamp = min_obstacles_stamp
    return req


def tour_goal(request: PlanTour.Request) -> ComputeTour.Goal:
    """The ComputeTour goal of a PlanTour request (the same fields)."""
    return ComputeTour.Goal(goals=request.goals, use_start=request.use_start, start=request.start,
                            time_budget=request.time_budget, open_tour=request.open_tour,
                            min_obstacles_stamp=request.min_obstacles_stamp)


#: The fleet objectives by the names the core and scene files use.
FLEET_OBJECTIVES = {"makespan": ComputeFleetTour.Goal.MIN_MAKESPAN, "total": ComputeFleetTour.Goal.MIN_TOTAL}


def fleet_goal(goals: Any = None, robot_starts: Any = None, robot_names: Iterable[str] = (),
               objective: str | int = "makespan", return_to_start: bool = True, time_budget: float = 0.0,
               frame: str = "map", min_obstacles_stamp: Time | None = None,
               stamp: Time | None = None) -> ComputeFleetTour.Goal:
    """A ComputeFleetTour goal: ``goals`` (n x 3; None = the goals topic's), ``robot_starts``
    (k x 3, one per robot), ``robot_names`` (empty: robot0, robot1, ...), ``objective``
    ('makespan' / 'total' or the goal's constant), ``return_to_start``, ``time_budget``
    (0 = the node's), ``min_obstacles_stamp`` (None: zero), in ``frame``."""
    if isinstance(objective, str) and objective not in FLEET_OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(FLEET_OBJECTIVES)}, got {objective!r}")
    code = FLEET_OBJECTIVES[objective] if isinstance(objective, str) else int(objective)
    goal = ComputeFleetTour.Goal(robot_names=[str(n) for n in robot_names], objective=code,
                                 return_to_start=bool(return_to_start), time_budget=float(time_budget))
    if goals is not None:
        goal.goals = conv.goals_to_pose_array(np.asarray(goals, float).reshape(-1, 3), frame, stamp)
    starts = np.zeros((0, 3)) if robot_starts is None else np.asarray(robot_starts, float).reshape(-1, 3)
    goal.robot_starts = conv.goals_to_pose_array(starts, frame, stamp)
    if min_obstacles_stamp is not None:
        goal.min_obstacles_stamp = min_obstacles_stamp
    return goal


class PathCoordinatorClient:
    """The client side of one ``path_coordinator`` node (see the module docstring).

    ``prefix``: the node's namespace as seen from ``node`` (``"/robot1"``; empty: the
    names are relative to ``node``'s own namespace); ``timeout``: the default seconds
    of every wait."""

    def __init__(self, node: Node, executor: Any = None, prefix: str = "", timeout: float = DEFAULT_TIMEOUT,
                 node_name: str = NODE_NAME) -> None:
        self.node = node
        self.executor = executor
        self.timeout = timeout
        self._p = prefix.rstrip("/") + "/" if prefix else ""
        self.node_name = self._p + node_name if prefix else node_name
        self.tour_cli = node.create_client(PlanTour, self._p + "plan_tour")
        self.path_cli = node.create_client(GetPlan, self._p + "plan_path")
        self.action = ActionClient(node, ComputeTour, self._p + "compute_tour")
        self.fleet_action = ActionClient(node, ComputeFleetTour, self._p + "compute_fleet_tour")
        self._pubs: dict[str, Any] = {}
        self._owned: tuple[Any, ...] = ()

    @classmethod
    def standalone(cls, name: str = "pathcoord_client", domain_id: int | None = None,
                   args: list[str] | None = None, context: Any = None, **kwargs: Any) -> PathCoordinatorClient:
        """A client with its own node and SingleThreadedExecutor in a context of its own:
        ``context`` (initialised by the caller) or a new one on ``domain_id`` with ``args``.
        :meth:`close` shuts all three down."""
        ctx = context
        if ctx is None:
            ctx = rclpy.Context()
            rclpy.init(context=ctx, domain_id=domain_id, args=args)
        node = rclpy.create_node(name, context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        client = cls(node, ex, **kwargs)
        client._owned = (ctx,)
        return client

    def close(self) -> None:
        """Destroy the client's node, executor and context if it made them (:meth:`standalone`)."""
        if not self._owned:
            return
        self.executor.shutdown()
        self.node.destroy_node()
        for ctx in self._owned:
            ctx.try_shutdown()
        self._owned = ()

    # ------------------------------------------------------------------ waiting
    def spin_until(self, cond: Callable[[], Any], what: str, timeout: float | None = None) -> None:
        """Spin (or, spun elsewhere, wait) until ``cond()``; :class:`ClientTimeout` naming
        ``what`` after ``timeout`` seconds (default: the client's)."""
        limit = self.timeout if timeout is None else timeout
        end = time.monotonic() + limit
        while not cond():
            if time.monotonic() > end:
                raise ClientTimeout(f"timed out after {limit:g} s waiting for {what}")
            if not self.node.context.ok():
                raise ClientTimeout(f"the client's context was shut down while waiting for {what}")
            if self.executor is not None:
                self.executor.spin_once(timeout_sec=0.01)
            else:
                time.sleep(0.005)

    def pause(self, seconds: float) -> None:
        """Spin (or wait) for ``seconds``."""
        end = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= end, "a pause", seconds + 1.0)

    def wait(self, future: Any, what: str, timeout: float | None = None) -> Any:
        """The result of a future, once done."""
        self.spin_until(future.done, what, timeout)
        return future.result()

    def wait_for_node(self, action: bool = True, path: bool = False, timeout: float | None = None) -> None:
        """Wait until the node's ``plan_tour`` service (and its ``compute_tour`` action,
        ``plan_path`` with ``path``) is ready."""
        self.spin_until(lambda: self.tour_cli.service_is_ready() and (not action or self.action.server_is_ready())
                        and (not path or self.path_cli.service_is_ready()),
                        f"the {self._p}plan_tour service" + (" and compute_tour action" if action else ""), timeout)

    # ------------------------------------------------------------------ the services and the action
    def call(self, cli: Any, request: Any, what: str, timeout: float | None = None) -> Any:
        """Call a service once it is ready and wait for its answer, both within ``timeout``.

        A request sent before the server's endpoints are matched to this client's is lost
        without an error (DDS discovers each endpoint on its own, so a node that is ready
        on ``plan_tour`` may not yet be on ``plan_path``)."""
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        self.spin_until(cli.service_is_ready, f"the {cli.srv_name} service", end - time.monotonic())
        return self.wait(cli.call_async(request), f"the answer of {what}", end - time.monotonic())

    def plan_tour(self, request: PlanTour.Request | None = None, timeout: float | None = None,
                  **fields: Any) -> PlanTour.Response:
        """Call ``plan_tour`` with ``request`` (or :func:`tour_request` ``(**fields)``)."""
        return self.call(self.tour_cli, request if request is not None else tour_request(**fields), "plan_tour",
                         timeout)

    def send_goal(self, goal: ComputeTour.Goal | None = None, feedback: Callable[[Any], None] | None = None,
                  timeout: float | None = None, **fields: Any) -> Any:
        """Send a ``compute_tour`` goal (or :func:`tour_goal` of :func:`tour_request`
        ``(**fields)``); its goal handle, accepted or not (``handle.accepted``).
        ``feedback`` gets each ComputeTour.Feedback."""
        goal = goal if goal is not None else tour_goal(tour_request(**fields))
        cb = (lambda m: feedback(m.feedback)) if feedback is not None else None
        self.spin_until(self.action.server_is_ready, f"the {self._p}compute_tour action", timeout)
        return self.wait(self.action.send_goal_async(goal, feedback_callback=cb), "the compute_tour goal response",
                         timeout)

    def goal_result(self, handle: Any, timeout: float | None = None) -> tuple[int, Any]:
        """Wait for a goal's end: ``(status, result)`` (ComputeTour's or ComputeFleetTour's)."""
        res = self.wait(handle.get_result_async(), "the action's result", timeout)
        return res.status, res.result

    def compute_tour(self, goal: ComputeTour.Goal | None = None, feedback: Callable[[Any], None] | None = None,
                     timeout: float | None = None, **fields: Any) -> tuple[int, ComputeTour.Result | None]:
        """Run ``compute_tour`` to its end: ``(status, result)``; ``(STATUS_UNKNOWN, None)``
        when the goal was rejected."""
        handle = self.send_goal(goal, feedback, timeout, **fields)
        if not handle.accepted:
            from action_msgs.msg import GoalStatus

            return GoalStatus.STATUS_UNKNOWN, None
        return self.goal_result(handle, timeout)

    def send_fleet_goal(self, goal: ComputeFleetTour.Goal | None = None, feedback: Callable[[Any], None] | None = None,
                        timeout: float | None = None, **fields: Any) -> Any:
        """Send a ``compute_fleet_tour`` goal (or :func:`fleet_goal` ``(**fields)``); its goal
        handle, accepted or not. ``feedback`` gets each ComputeFleetTour.Feedback."""
        goal = goal if goal is not None else fleet_goal(**fields)
        cb = (lambda m: feedback(m.feedback)) if feedback is not None else None
        self.spin_until(self.fleet_action.server_is_ready, f"the {self._p}compute_fleet_tour action", timeout)
        return self.wait(self.fleet_action.send_goal_async(goal, feedback_callback=cb),
                         "the compute_fleet_tour goal response", timeout)

    def compute_fleet_tour(self, goal: ComputeFleetTour.Goal | None = None,
                           feedback: Callable[[Any], None] | None = None, timeout: float | None = None,
                           **fields: Any) -> tuple[int, ComputeFleetTour.Result | None]:
        """Run ``compute_fleet_tour`` to its end: ``(status, result)`` (``result.tours``: one
        RobotTour per robot); ``(STATUS_UNKNOWN, None)`` when the goal was rejected."""
        handle = self.send_fleet_goal(goal, feedback, timeout, **fields)
        if not handle.accepted:
            from action_msgs.msg import GoalStatus

            return GoalStatus.STATUS_UNKNOWN, None
        return self.goal_result(handle, timeout)

    def cancel(self, handle: Any, timeout: float | None = None) -> Any:
        """Ask the node to cancel a goal; the cancel response."""
        return self.wait(handle.cancel_goal_async(), "the cancel response", timeout)

    def plan_path(self, start: Any, goal: Any, frame: str = "map", timeout: float | None = None) -> Path:
        """Call ``plan_path`` (nav_msgs/GetPlan) between two points; the Path (empty on failure)."""
        req = GetPlan.Request()
        req.start = conv.point_to_pose_stamped(np.asarray(start, float), frame)
        req.goal = conv.point_to_pose_stamped(np.asarray(goal, float), frame)
        return self.call(self.path_cli, req, "plan_path", timeout).plan

    # ------------------------------------------------------------------ topics
    def publisher(self, kind: str) -> Any:
        """The client's publisher of ``obstacles`` (latched), ``goals`` or ``start``."""
        if kind not in self._pubs:
            msg_type, qos = {"obstacles": (MarkerArray, LATCHED_QOS), "goals": (PoseArray, INPUT_QOS),
                             "start": (PoseStamped, INPUT_QOS)}[kind]
            self._pubs[kind] = self.node.create_publisher(msg_type, self._p + kind, qos)
        return self._pubs[kind]

    def publish(self, kind: str, msg: Any, timeout: float | None = None) -> None:
        """Publish on ``kind`` once the node's subscription is matched (else it is lost)."""
        pub = self.publisher(kind)
        self.spin_until(lambda: pub.get_subscription_count() > 0, f"a subscriber on {pub.topic_name}", timeout)
        pub.publish(msg)

    def publish_obstacles(self, markers: MarkerArray | Iterable[Any], timeout: float | None = None) -> None:
        """Publish an obstacles MarkerArray (or a list of markers), latched."""
        msg = markers if isinstance(markers, MarkerArray) else MarkerArray(markers=list(markers))
        self.publish("obstacles", msg, timeout)

    def subscribe(self, msg_type: Any, topic: str, qos: Any = LATCHED_QOS) -> list[Any]:
        """A new subscription to the node's ``topic`` (``tour``, ``tour_markers``,
        ``fleet/<robot>/tour``, ``fleet_markers``): the list
        its messages are appended to (a latched topic gives the last one at once)."""
        got: list[Any] = []
        self.node.create_subscription(msg_type, self._p + topic, got.append, qos)
        return got

    # ------------------------------------------------------------------ parameters and lifecycle
    def parameters(self) -> AsyncParameterClient:
        """A parameter client of the node, once its services are ready."""
        pc = AsyncParameterClient(self.node, self.node_name)
        self.spin_until(pc.services_are_ready, f"the parameter services of {self.node_name}")
        return pc

    def get_parameters(self, names: list[str]) -> list[Any]:
        """The node's values of ``names`` (rcl_interfaces/ParameterValue)."""
        return self.wait(self.parameters().get_parameters(names), "get_parameters").values

    def set_parameters(self, *params: Parameter) -> list[Any]:
        """Set parameters through the node's services, as another process would; the results."""
        return self.wait(self.parameters().set_parameters(list(params)), "set_parameters").results

    def change_state(self, transition: int) -> bool:
        """Ask the lifecycle node for a transition (lifecycle_msgs/Transition id)."""
        cli = self.node.create_client(ChangeState, f"{self.node_name}/change_state")
        req = ChangeState.Request()
        req.transition.id = transition
        ok = bool(self.call(cli, req, f"transition {transition}").success)
        self.node.destroy_client(cli)
        return ok

    def lifecycle_up(self) -> None:
        """Configure and activate the lifecycle node (as a lifecycle manager would)."""
        for t in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            if not self.change_state(t):
                raise RuntimeError(f"{self.node_name}: lifecycle transition {t} failed")

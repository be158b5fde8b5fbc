"""The one in-process harness of the node tests (test_node, test_node_concurrency,
test_hardening, ...).

Each :class:`NodeHarness` is an isolated rclpy Context on the tests' private ROS domain
(``ROS_DOMAIN_ID`` when set, as scripts/test.sh does; else one derived from the process
id): two client nodes and, once :meth:`NodeHarness.start_node` has run, the node under
test, all spinning in one MultiThreadedExecutor on a background thread, while the test
thread publishes, calls services and actions and waits for conditions. No launch_testing.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import rclpy
from common import ros_domain
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rclpy.action import ActionClient
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.action import ComputeTour
from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.node import LATCHED_QOS, PathCoordinator

#: The private ROS domain of the in-process node tests (subprocesses inherit it): within
#: 0..101, the range the ROS documentation calls safe (see common.ros_domain).
DOMAIN = ros_domain(0)
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

FRAME = "map"
TIMEOUT = 40.0
#: The budget every test node starts with unless told otherwise (generous: a loaded machine).
DEFAULT_BUDGET = 30.0


def wait_for(cond: Callable[[], Any], what: str, timeout: float = TIMEOUT) -> None:
    """Poll ``cond`` until it is true; fail naming ``what`` after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.01)


def box_marker(ns: str, mid: int, lo: Any, hi: Any, frame: str = FRAME, action: int = Marker.ADD) -> Marker:
    """A CUBE obstacle marker of the box ``lo``..``hi`` (or a bare DELETE/DELETEALL marker)."""
    if action != Marker.ADD:
        return Marker(ns=ns, id=mid, action=action)
    return conv.obstacle_to_marker(ConvexPolyhedron.box(lo, hi, "tmp"), ns, mid, frame)


class NodeHarness:
    """One isolated ROS context: clients (``client``, ``other``) and the node under test."""

    def __init__(self, name: str = "test_client", threads: int = 8) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN)
        self.client = Node(name, context=self.ctx)
        self.other = Node(name + "_2", context=self.ctx)
        self.executor = MultiThreadedExecutor(num_threads=threads, context=self.ctx)
        self.executor.add_node(self.client)
        self.executor.add_node(self.other)
        self.node: PathCoordinator | None = None
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.obstacles_pub = self.client.create_publisher(MarkerArray, "obstacles", LATCHED_QOS)
        self.goals_pub = self.client.create_publisher(PoseArray, "goals", 10)
        self.start_pub = self.client.create_publisher(PoseStamped, "start", 10)
        self.tour_cli = self.client.create_client(PlanTour, "plan_tour")
        self.tour_cli2 = self.other.create_client(PlanTour, "plan_tour")
        self.action_cli = ActionClient(self.client, ComputeTour, "compute_tour")
        self.path_cli = self.client.create_client(GetPlan, "plan_path")
        self.tours: list[Path] = []
        self.markers: list[MarkerArray] = []
        self.client.create_subscription(Path, "tour", self.tours.append, LATCHED_QOS)
        self.client.create_subscription(MarkerArray, "tour_markers", self.markers.append, LATCHED_QOS)

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def start_node(self, node_class: type[PathCoordinator] = PathCoordinator, wait: bool = True,
                   **overrides: Any) -> PathCoordinator:
        """Start the node under test (a ``node_class``) with ``planning.time_budget`` 30 s and
        ``overrides`` (``mga__population=30`` for ``mga.population``), and, with ``wait``,
        wait for its services."""
        params = [Parameter("planning.time_budget", value=DEFAULT_BUDGET)]
        params += [Parameter(k.replace("__", "."), value=v) for k, v in overrides.items()]
        self.node = node_class(context=self.ctx, parameter_overrides=params)
        self.executor.add_node(self.node)
        if wait:
            self.wait_services()
        return self.node

    def wait_services(self) -> None:
        """Wait until both clients see the node's plan_tour service, and the action client its
        compute_tour action."""
        wait_for(lambda: self.tour_cli.service_is_ready() and self.tour_cli2.service_is_ready()
                 and self.action_cli.server_is_ready(), "the plan_tour service and compute_tour action")

    def close_node(self) -> None:
        """Destroy the node under test (the clients stay)."""
        if self.node is not None:
            self.executor.remove_node(self.node)
            self.node.destroy_node()
            self.node = None

    def close(self) -> None:
        self.executor.shutdown()
        if self.node is not None:
            self.node.destroy_node()
        self.client.destroy_node()
        self.other.destroy_node()
        self.ctx.try_shutdown()
        self.thread.join(timeout=10)

    # ------------------------------------------------------------------ calls
    def call(self, cli: Any, req: Any, what: str, timeout: float = TIMEOUT) -> Any:
        """Call a service and wait for its answer."""
        fut = cli.call_async(req)
        wait_for(fut.done, f"the answer of {what}", timeout)
        return fut.result()

    def plan_tour(self, cli: Any = None, timeout: float = TIMEOUT, **fields: Any) -> PlanTour.Response:
        """Call plan_tour with :func:`tour_request` ``(**fields)`` and wait for the answer."""
        return self.call(cli or self.tour_cli, tour_request(**fields), "plan_tour", timeout)

    def compute_tour(self, feedback: list | None = None, **fields: Any) -> Any:
        """Send a compute_tour goal; returns its accepted goal handle. Feedback messages
        are appended to ``feedback``."""
        req = tour_request(**fields)
        goal = ComputeTour.Goal(goals=req.goals, use_start=req.use_start, start=req.start,
                                time_budget=req.time_budget, open_tour=req.open_tour)
        cb = (lambda m: feedback.append(m.feedback)) if feedback is not None else None
        fut = self.action_cli.send_goal_async(goal, feedback_callback=cb)
        wait_for(fut.done, "the compute_tour goal to be accepted")
        handle = fut.result()
        assert handle.accepted
        return handle

    def action_result(self, handle: Any, timeout: float = TIMEOUT) -> Any:
        """Wait for an action goal's result: ``(status, ComputeTour.Result)``."""
        fut = handle.get_result_async()
        wait_for(fut.done, "the compute_tour result", timeout)
        res = fut.result()
        return res.status, res.result

    def plan_path(self, start: Any, goal: Any, frame: str = FRAME) -> Path:
        req = GetPlan.Request()
        req.start = conv.point_to_pose_stamped(start, frame)
        req.goal = conv.point_to_pose_stamped(goal, frame)
        return self.call(self.path_cli, req, "plan_path").plan

    # ------------------------------------------------------------------ inputs
    def publish(self, pub: Any, msg: Any) -> None:
        """Publish once the node's subscription is matched (else the message is lost)."""
        wait_for(lambda: pub.get_subscription_count() > 0, f"a subscriber on {pub.topic_name}")
        pub.publish(msg)

    def publish_until(self, pub: Any, msg: Any, cond: Callable[[], Any], what: str,
                      timeout: float = TIMEOUT) -> None:
        """Publish ``msg`` again every 0.25 s until ``cond()``: for a VOLATILE topic, where a
        message sent right after the publisher sees the match may still be dropped by a
        reader that has not yet matched the publisher (no history is re-sent)."""
        wait_for(lambda: pub.get_subscription_count() > 0, f"a subscriber on {pub.topic_name}")
        end = time.monotonic() + timeout
        while True:
            pub.publish(msg)
            try:
                wait_for(cond, what, timeout=min(0.25, max(0.0, end - time.monotonic())))
                return
            except AssertionError:
                if time.monotonic() >= end:
                    raise

    def obstacles(self, *markers: Marker, expect: list[str] | None = None) -> None:
        """Publish markers; with ``expect``, wait until the node holds exactly those obstacles."""
        self.publish(self.obstacles_pub, MarkerArray(markers=list(markers)))
        if expect is not None:
            wait_for(lambda: self.node.inputs()["obstacles"] == expect, f"obstacles {expect}")

    def goals(self, goals: Any, frame: str = FRAME) -> None:
        """Publish goals on the topic and wait until the node has taken the message in:
        it holds exactly these goals, or (a bad pose or frame) it has refused them."""
        g = np.asarray(goals, float).reshape(-1, 3)
        before = self.node._goals_error

        def taken() -> bool:
            with self.node._state_lock:
                cur, err = self.node._goals, self.node._goals_error
            if cur is not None:
                return cur.shape == g.shape and np.array_equal(cur, g)
            return err is not None and err is not before

        # goals is a volatile topic: published again until taken in (see publish_until)
        self.publish_until(self.goals_pub, conv.goals_to_pose_array(g, frame), taken,
                           f"the node to take in the {len(g)} goals")

    def start(self, point: Any, frame: str = FRAME) -> None:
        """Publish the start and wait until the node holds it."""
        p = np.asarray(point, float)
        self.publish_until(self.start_pub, conv.point_to_pose_stamped(p, frame),
                           lambda: self.node.inputs()["start"] is not None
                           and np.allclose(self.node.inputs()["start"], p), "the node to hold the start")

    def latched(self, msg_type: Any, topic: str) -> list[Any]:
        """A new subscription (created now, so it gets only what is latched or comes later)."""
        got: list[Any] = []
        self.client.create_subscription(msg_type, topic, got.append, LATCHED_QOS)
        return got

    # ------------------------------------------------------------------ parameters
    def set(self, name: str, value: Any) -> None:
        """Set a parameter on the node directly (must succeed)."""
        (res,) = self.node.set_parameters([Parameter(name, value=value)])
        assert res.successful, res.reason

    def set_params(self, *params: Parameter) -> list[Any]:
        """Set parameters through the node's parameter services, as another process would."""
        pc = AsyncParameterClient(self.client, "path_coordinator")
        wait_for(pc.services_are_ready, "the node's parameter services")
        fut = pc.set_parameters(list(params))
        wait_for(fut.done, "set_parameters")
        return fut.result().results


def tour_request(goals: Any = None, start: Any = None, time_budget: float = 0.0, open_tour: bool = False,
                 frame: str = FRAME) -> PlanTour.Request:
    """A PlanTour request: ``goals`` (n x 3; None = the topic's), ``start`` (a point; None =
    the topic's), ``time_budget`` (0 = the node's), ``open_tour``."""
    req = PlanTour.Request(time_budget=float(time_budget), open_tour=bool(open_tour))
    if goals is not None:
        req.goals = conv.goals_to_pose_array(np.asarray(goals, float).reshape(-1, 3), frame)
    if start is not None:
        req.use_start = True
        req.start = conv.point_to_pose_stamped(np.asarray(start, float), frame)
    return req


def harness_factory(name: str = "test_client") -> Iterator[Callable[..., NodeHarness]]:
    """Body of a ``ros_factory`` fixture: ``make(**overrides)`` gives a harness with the
    node started; ``make(node=False)`` one without. All are closed at the end."""
    made: list[NodeHarness] = []

    def make(node: bool = True, **overrides: Any) -> NodeHarness:
        r = NodeHarness(name)
        made.append(r)
        if node:
            r.start_node(**overrides)
        return r

    try:
        yield make
    finally:
        for r in made:
            r.close()

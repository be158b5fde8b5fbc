"""The one in-process harness of the node tests (test_node, test_node_concurrency,
test_hardening, ...).

Each :class:`NodeHarness` is an isolated rclpy Context on this test run's own ROS domain
(common.ros_domain) with no discovery beyond the Context (common.IN_PROCESS_DISCOVERY:
another test run, another Context or a robot stack on the same machine can neither see
its nodes nor be seen): two client nodes and, once :meth:`NodeHarness.start_node` has
run, the node under test, all spinning in one MultiThreadedExecutor on a background
thread, while the test thread publishes, calls services and actions and waits for
conditions. No launch_testing.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from common import init_context, ros_domain
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Path
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.client import PathCoordinatorClient, tour_request
from pathcoord_ros.ros.node import PathCoordinator

__all__ = ["DOMAIN", "FRAME", "TIMEOUT", "FakeTfBuffer", "HeldLegs", "NodeHarness", "box_marker", "harness_factory",
           "tour_request", "wait_for"]

#: The ROS domain of the in-process node tests: this run's own (see common.ros_domain).
DOMAIN = ros_domain(0)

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


class HeldLegs:
    """Keeps the next ``plans`` plans in their legs stage until they are stopped, on a machine
    of any speed: the tests of cancel, preempt and an orphaned goal need a plan in flight, and
    a scene's real legs may take well under a second on a fast machine.

    Wraps :meth:`LegExecutor.plan <pathcoord_ros.core.legs.executor.LegExecutor.plan>`: the
    first call of a held plan plans its legs for real (they are reported: feedback with
    ``legs_done`` > 0), then waits, checking the plan's own termination every 10 ms, so that
    a cancel, a preempt or the end of the budget stops it exactly where a long leg would
    be stopped. ``entered`` is set once a plan is held."""

    def __init__(self, monkeypatch: Any, plans: int = 1) -> None:
        from pathcoord_ros.core.legs import executor

        real = executor.LegExecutor.plan
        self.left = plans
        self.entered = threading.Event()

        def plan(ex: Any, pairs: Any) -> Any:
            out = real(ex, pairs)
            if self.left <= 0:
                return out
            self.left -= 1
            self.entered.set()
            while True:
                ex.stop.check("while the test held the legs stage")
                time.sleep(0.01)

        monkeypatch.setattr(executor.LegExecutor, "plan", plan)


def box_marker(ns: str, mid: int, lo: Any, hi: Any, frame: str = FRAME, action: int = Marker.ADD) -> Marker:
    """A CUBE obstacle marker of the box ``lo``..``hi`` (or a bare DELETE/DELETEALL marker)."""
    if action != Marker.ADD:
        return Marker(ns=ns, id=mid, action=action)
    return conv.obstacle_to_marker(ConvexPolyhedron.box(lo, hi, "tmp"), ns, mid, frame)


class NodeHarness:
    """One isolated ROS context: clients (``client``, ``other``) and the node under test.

    ``api`` (and ``api2``, on the second client node) is the project's client class
    (pathcoord_ros.ros.client), waiting while the background executor spins."""

    def __init__(self, name: str = "test_client", threads: int = 8) -> None:
        self.ctx = init_context(DOMAIN)
        self.client = Node(name, context=self.ctx)
        self.other = Node(name + "_2", context=self.ctx)
        self.executor = MultiThreadedExecutor(num_threads=threads, context=self.ctx)
        self.executor.add_node(self.client)
        self.executor.add_node(self.other)
        self.node: PathCoordinator | None = None
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.api = PathCoordinatorClient(self.client, timeout=TIMEOUT)
        self.api2 = PathCoordinatorClient(self.other, timeout=TIMEOUT)
        self.obstacles_pub = self.api.publisher("obstacles")
        self.goals_pub = self.api.publisher("goals")
        self.start_pub = self.api.publisher("start")
        self.tour_cli, self.tour_cli2 = self.api.tour_cli, self.api2.tour_cli
        self.action_cli = self.api.action
        self.path_cli = self.api.path_cli
        self.tours: list[Path] = self.api.subscribe(Path, "tour")
        self.markers: list[MarkerArray] = self.api.subscribe(MarkerArray, "tour_markers")

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def start_node(self, node_class: type[PathCoordinator] = PathCoordinator, wait: bool = True,
                   tf_buffer: Any = None, namespace: str | None = None, **overrides: Any) -> PathCoordinator:
        """Start the node under test (a ``node_class``) with ``planning.time_budget`` 30 s and
        ``overrides`` (``mga__population=30`` for ``mga.population``), and, with ``wait``,
        wait for its services. ``tf_buffer``: the node's transform buffer (a fake tf2);
        ``namespace``: the node's (then the harness's clients do not reach it)."""
        params = [Parameter("planning.time_budget", value=DEFAULT_BUDGET)]
        params += [Parameter(k.replace("__", "."), value=v) for k, v in overrides.items()]
        kw: dict[str, Any] = {"tf_buffer": tf_buffer} if tf_buffer is not None else {}
        if namespace is not None:
            kw["namespace"] = namespace
            wait = False
        self.node = node_class(context=self.ctx, parameter_overrides=params, **kw)
        self.executor.add_node(self.node)
        if wait:
            self.wait_services()
        return self.node

    def wait_services(self) -> None:
        """Wait until both clients see the node's plan_tour service, and the first client
        its compute_tour action."""
        self.api.wait_for_node()
        self.api2.wait_for_node(action=False)

    def close_node(self) -> None:
        """Destroy the node under test (the clients stay)."""
        if self.node is not None:
            self.executor.remove_node(self.node)
            self.node.destroy_node()
            self.node = None

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=10)  # the spin has ended: nothing is destroyed under it
        if self.node is not None:
            self.node.destroy_node()
        self.client.destroy_node()
        self.other.destroy_node()
        self.ctx.try_shutdown()

    # ------------------------------------------------------------------ calls
    def call(self, cli: Any, req: Any, what: str, timeout: float = TIMEOUT) -> Any:
        """Call a service and wait for its answer."""
        return self.api.call(cli, req, what, timeout)

    def plan_tour(self, cli: Any = None, timeout: float = TIMEOUT, **fields: Any) -> PlanTour.Response:
        """Call plan_tour with :func:`tour_request` ``(**fields)`` and wait for the answer."""
        return self.call(cli or self.tour_cli, tour_request(**fields), "plan_tour", timeout)

    def send_goal(self, feedback: list | None = None, **fields: Any) -> Any:
        """Send a compute_tour goal; its goal handle, accepted or not. Feedback messages
        are appended to ``feedback``."""
        return self.api.send_goal(feedback=feedback.append if feedback is not None else None, **fields)

    def compute_tour(self, feedback: list | None = None, **fields: Any) -> Any:
        """Send a compute_tour goal that must be accepted; its goal handle."""
        handle = self.send_goal(feedback, **fields)
        assert handle.accepted, "the compute_tour goal was rejected"
        return handle

    def action_result(self, handle: Any, timeout: float = TIMEOUT) -> Any:
        """Wait for an action goal's result: ``(status, ComputeTour.Result)``."""
        return self.api.goal_result(handle, timeout)

    def plan_path(self, start: Any, goal: Any, frame: str = FRAME) -> Path:
        return self.api.plan_path(start, goal, frame)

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

    def goals(self, goals: Any, frame: str = FRAME, expect: Any = None) -> None:
        """Publish goals on the topic and wait until the node has taken the message in: it
        holds exactly ``expect`` (default: these goals; another frame: as transformed), or
        (a bad pose or frame) it has refused them."""
        g = np.asarray(goals, float).reshape(-1, 3)
        want = g if expect is None else np.asarray(expect, float).reshape(-1, 3)
        before = self.node.inputs()["goals_error"]

        def taken() -> bool:
            held = self.node.inputs()
            if held["goals"] is not None:
                snap = self.node.snapshot()
                return snap.goals is not None and snap.goals.shape == want.shape and np.allclose(snap.goals, want)
            return held["goals_error"] is not None and held["goals_error"] != before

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
        return self.api.subscribe(msg_type, topic)

    # ------------------------------------------------------------------ parameters
    def set(self, name: str, value: Any) -> None:
        """Set a parameter on the node directly (must succeed)."""
        (res,) = self.node.set_parameters([Parameter(name, value=value)])
        assert res.successful, res.reason

    def set_params(self, *params: Parameter) -> list[Any]:
        """Set parameters through the node's parameter services, as another process would."""
        return self.api.set_parameters(*params)


class FakeTfBuffer:
    """tf2_ros.Buffer's lookup_transform over a table of fixed transforms (target, source)
    -> (quaternion xyzw, translation); unknown pairs raise as tf2 does."""

    class LookupException(Exception):
        pass

    def __init__(self) -> None:
        self.table: dict[tuple[str, str], tuple[list[float], list[float]]] = {}
        self.calls: list[tuple[str, str, Any]] = []
        self.lock = threading.Lock()

    def set(self, target: str, source: str, q: list[float], t: list[float]) -> None:
        with self.lock:
            self.table[(target, source)] = (q, t)

    def lookup_transform(self, target: str, source: str, when: Any, timeout: Any = None) -> TransformStamped:
        with self.lock:
            self.calls.append((target, source, when))
            if (target, source) not in self.table:
                raise self.LookupException(f'"{source}" passed to lookupTransform argument source_frame does '
                                           f"not exist")
            q, t = self.table[(target, source)]
        ts = TransformStamped()
        ts.header.frame_id, ts.child_frame_id = target, source
        ts.transform.rotation.x, ts.transform.rotation.y, ts.transform.rotation.z, ts.transform.rotation.w = q
        ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = t
        return ts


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

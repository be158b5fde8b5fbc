"""The node under concurrent requests and inputs, and its time budget (issue 5, points 3-4).

Documented behaviour (pathcoord_ros/ros/node.py, module docstring):

- one tour plan at a time: a plan_tour that arrives while one runs is refused at once;
- a plan uses the snapshot of obstacles, goals, start and parameters taken when its
  request arrived; what arrives meanwhile is taken in and counts for the next plan;
- plan_path is served while a tour is planned;
- budget: running out in the TSP keeps the best tour (published, "budget_hit": true);
  a plan that overruns budget + budget_grace is stopped by force; the next request works.

A plan is held "in flight" deterministically by wrapping planner.plan_request so that it
waits on an Event the test releases; everything runs in-process in a private Context.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_ros.core import planner
from pathcoord_ros.core.geometry import ConvexPolyhedron
from pathcoord_ros.core.params import Params
from pathcoord_ros.core.scene import scene_from_dict
from pathcoord_ros.core.world import World
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.node import ALREADY_RUNNING, LATCHED_QOS, PathCoordinator

DOMAIN = 211 + 2 * (os.getpid() % 10)  # 211..229 odd; test_hardening uses the even ones
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
FRAME = "map"
TIMEOUT = 40.0

SHELF = ([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])  # blocks goal 0 -> goal 1
CRATE = ([5.4, 1.5, -0.5], [5.8, 2.5, 0.5])  # blocks goal 2 -> goal 3
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2]])
OTHER_GOALS = np.array([[0.0, 3.0, 0.0], [6.0, -2.0, 0.0], [8.0, 4.0, 1.0], [1.0, 5.0, 2.0], [9.0, 0.0, 0.0]])


def wait_for(cond: Callable[[], Any], what: str, timeout: float = TIMEOUT) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.01)


def box_marker(ns: str, mid: int, box: tuple, action: int = Marker.ADD) -> Marker:
    if action != Marker.ADD:
        return Marker(ns=ns, id=mid, action=action)
    return conv.obstacle_to_marker(ConvexPolyhedron.box(box[0], box[1], "tmp"), ns, mid, FRAME)


class Ros:
    """One isolated ROS context: clients, and the node under test."""

    def __init__(self, **overrides: Any) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN)
        self.client = Node("concurrency_client", context=self.ctx)
        self.other = Node("concurrency_client_2", context=self.ctx)
        self.executor = MultiThreadedExecutor(num_threads=8, context=self.ctx)
        self.executor.add_node(self.client)
        self.executor.add_node(self.other)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.obstacles_pub = self.client.create_publisher(MarkerArray, "obstacles", LATCHED_QOS)
        self.goals_pub = self.client.create_publisher(PoseArray, "goals", 10)
        self.tour_cli = self.client.create_client(Trigger, "plan_tour")
        self.tour_cli2 = self.other.create_client(Trigger, "plan_tour")
        self.path_cli = self.client.create_client(GetPlan, "plan_path")
        params = [Parameter("planning.time_budget", value=30.0)]
        params += [Parameter(k.replace("__", "."), value=v) for k, v in overrides.items()]
        self.node = PathCoordinator(context=self.ctx, parameter_overrides=params)
        self.executor.add_node(self.node)
        wait_for(lambda: self.tour_cli.service_is_ready() and self.tour_cli2.service_is_ready(),
                 "the plan_tour service")
        self.tours: list[Path] = []
        self.markers: list[MarkerArray] = []
        self.client.create_subscription(Path, "tour", self.tours.append, LATCHED_QOS)
        self.client.create_subscription(MarkerArray, "tour_markers", self.markers.append, LATCHED_QOS)

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.client.destroy_node()
        self.other.destroy_node()
        self.ctx.try_shutdown()
        self.thread.join(timeout=10)

    def call(self, cli: Any, req: Any, what: str) -> Any:
        fut = cli.call_async(req)
        wait_for(fut.done, f"the answer of {what}")
        return fut.result()

    def plan_tour(self) -> Trigger.Response:
        return self.call(self.tour_cli, Trigger.Request(), "plan_tour")

    def publish(self, pub: Any, msg: Any) -> None:
        wait_for(lambda: pub.get_subscription_count() > 0, f"a subscriber on {pub.topic_name}")
        pub.publish(msg)

    def obstacles(self, *markers: Marker, expect: list[str]) -> None:
        self.publish(self.obstacles_pub, MarkerArray(markers=list(markers)))
        wait_for(lambda: self.node.inputs()["obstacles"] == expect, f"obstacles {expect}")

    def goals(self, goals: np.ndarray) -> None:
        self.publish(self.goals_pub, conv.goals_to_pose_array(goals, FRAME))

        def held() -> bool:
            with self.node._state_lock:
                cur = self.node._goals
                return cur is not None and cur.shape == goals.shape and np.array_equal(cur, goals)

        wait_for(held, "the node to hold the goals")

    def set(self, name: str, value: Any) -> None:
        (res,) = self.node.set_parameters([Parameter(name, value=value)])
        assert res.successful, res.reason


@pytest.fixture
def ros_factory():
    made: list[Ros] = []

    def make(**overrides: Any) -> Ros:
        r = Ros(**overrides)
        made.append(r)
        return r

    try:
        yield make
    finally:
        for r in made:
            r.close()


class Gate:
    """Wraps planner.plan_request: each plan waits until released (the test holds it in flight)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()
        self.snapshots: list[tuple] = []
        real = planner.plan_request

        def gated(obstacles, goals, start, params, deadline=None):
            self.snapshots.append(([o.name for o in obstacles], np.array(goals), params["frame_id"]))
            self.entered.set()
            assert self.release.wait(TIMEOUT), "the test never released the plan"
            return real(obstacles, goals, start, params, deadline)

        monkeypatch.setattr(planner, "plan_request", gated)


def tour_points(path: Path) -> np.ndarray:
    return conv.path_to_points(path)


def check_tour(points: np.ndarray, goals: np.ndarray, boxes: list[tuple]) -> None:
    assert np.allclose(points[0], points[-1])
    for i, g in enumerate(goals):
        assert np.linalg.norm(points - g, axis=1).min() < 1e-9, f"goal {i} is not on the tour"
    world = World([ConvexPolyhedron.box(lo, hi, f"b{k}") for k, (lo, hi) in enumerate(boxes)])
    assert not world.segments_blocked(points[:-1], points[1:]).any()


def obstacle_names_of(markers: MarkerArray) -> list[str]:
    return sorted(m.text for m in markers.markers if m.ns == "obstacles")


# ---------------------------------------------------------------------------- point 4: concurrency
def test_two_plan_tour_calls_at_once_one_runs_the_other_is_refused(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    a = ros.tour_cli.call_async(Trigger.Request())
    b = ros.tour_cli2.call_async(Trigger.Request())  # from another client node, at once
    try:
        wait_for(gate.entered.is_set, "one plan to start")
        wait_for(lambda: a.done() or b.done(), "the refusal of the other call")
        refused, running = (a, b) if a.done() else (b, a)
        assert not running.done()
        assert not refused.result().success and refused.result().message == ALREADY_RUNNING
    finally:
        gate.release.set()
    wait_for(running.done, "the running plan")
    assert running.result().success, running.result().message
    assert len(gate.snapshots) == 1  # the refused call never planned
    resp = ros.plan_tour()  # and the node is free again
    assert resp.success, resp.message


def test_obstacle_updates_during_a_plan_count_for_the_next(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(Trigger.Request())
    try:
        wait_for(gate.entered.is_set, "the first plan to start")
        # DELETE the shelf, ADD a crate, while the first plan runs: taken in at once ...
        ros.obstacles(box_marker("shelves", 7, SHELF, Marker.DELETE), box_marker("crates", 1, CRATE),
                      expect=["crates/1"])
        assert not first.done()
    finally:
        gate.release.set()
    wait_for(first.done, "the first plan")
    # ... but the first plan used its snapshot: the shelf, not the crate
    assert first.result().success, first.result().message
    assert gate.snapshots[0][0] == ["shelves/7"]
    wait_for(lambda: len(ros.tours) == 1 and len(ros.markers) == 1, "the first tour")
    assert obstacle_names_of(ros.markers[0]) == ["shelves/7"]
    check_tour(tour_points(ros.tours[0]), GOALS, [SHELF])
    # the next plan uses the update
    resp = ros.plan_tour()
    assert resp.success, resp.message
    assert json.loads(resp.message)["obstacles"] == 1
    wait_for(lambda: len(ros.tours) == 2 and len(ros.markers) == 2, "the second tour")
    assert obstacle_names_of(ros.markers[1]) == ["crates/1"]
    check_tour(tour_points(ros.tours[1]), GOALS, [CRATE])
    assert ros.node.inputs()["obstacles"] == ["crates/1"]


def test_goal_list_replaced_mid_plan(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(Trigger.Request())
    try:
        wait_for(gate.entered.is_set, "the first plan to start")
        ros.goals(OTHER_GOALS)
        assert not first.done()
    finally:
        gate.release.set()
    wait_for(first.done, "the first plan")
    assert first.result().success and json.loads(first.result().message)["goals"] == len(GOALS)
    wait_for(lambda: len(ros.tours) == 1, "the first tour")
    check_tour(tour_points(ros.tours[0]), GOALS, [SHELF])
    resp = ros.plan_tour()
    assert resp.success and json.loads(resp.message)["goals"] == len(OTHER_GOALS), resp.message
    wait_for(lambda: len(ros.tours) == 2, "the second tour")
    check_tour(tour_points(ros.tours[1]), OTHER_GOALS, [SHELF])


def test_parameters_changed_mid_plan_count_for_the_next(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(Trigger.Request())
    try:
        wait_for(gate.entered.is_set, "the first plan to start")
        ros.set("frame_id", "odom")
    finally:
        gate.release.set()
    wait_for(first.done, "the first plan")
    assert first.result().success, first.result().message
    assert json.loads(first.result().message)["frame_id"] == "map"
    wait_for(lambda: ros.tours, "the first tour")
    assert ros.tours[0].header.frame_id == "map"
    resp = ros.plan_tour()
    assert not resp.success and "frame mismatch" in resp.message, resp.message


def test_plan_path_is_served_while_a_tour_is_planned(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(Trigger.Request())
    try:
        wait_for(gate.entered.is_set, "the tour plan to start")
        req = GetPlan.Request()
        req.start = conv.point_to_pose_stamped(GOALS[0], FRAME)
        req.goal = conv.point_to_pose_stamped(GOALS[1], FRAME)
        plan = ros.call(ros.path_cli, req, "plan_path").plan
        pts = conv.path_to_points(plan)
        assert len(pts) >= 3 and np.allclose(pts[0], GOALS[0]) and np.allclose(pts[-1], GOALS[1])
        assert not first.done()
    finally:
        gate.release.set()
    wait_for(first.done, "the tour plan")
    assert first.result().success


# ---------------------------------------------------------------------------- point 3: time budget
def test_budget_running_out_in_the_tsp_keeps_the_best_tour_marked(ros_factory, monkeypatch):
    import pathcoord_ros.core.lazy as lazy

    real = planner.build_tour
    real_solve = lazy.solve_tsp
    calls = []

    def late(points, lengths, paths, params, start_index=None, deadline=None, **kw):
        calls.append(deadline)
        return real(points, lengths, paths, params, start_index=start_index, deadline=time.monotonic() - 1.0,
                    **kw)

    def late_solve(D, params, *args, **kw):  # the lazy search runs the TSP itself
        kw["deadline"] = time.monotonic() - 1.0
        return real_solve(D, params, *args, **kw)

    monkeypatch.setattr(planner, "build_tour", late)
    monkeypatch.setattr(lazy, "solve_tsp", late_solve)
    # the core: marked, warned, still a verified tour
    s = scene_from_dict({"obstacles": [{"name": "shelf", "box": {"min": SHELF[0], "max": SHELF[1]}}],
                         "goals": OTHER_GOALS.tolist()})
    r = planner.plan(s, Params())
    assert r.budget_hit and r.verified and r.to_json()["budget_hit"] is True
    assert any("time budget ran out during the TSP" in w for w in r.warnings)
    assert sorted(r.order) == list(range(len(OTHER_GOALS)))
    # the node: published, and the answer says so
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(OTHER_GOALS)
    resp = ros.plan_tour()
    assert resp.success, resp.message
    answer = json.loads(resp.message)
    assert answer["budget_hit"] is True and answer["verified"] is True
    assert any("time budget" in w for w in answer["warnings"])
    wait_for(lambda: ros.tours, "the tour")
    check_tour(tour_points(ros.tours[0]), OTHER_GOALS, [SHELF])
    # without the forced deadline: not marked
    monkeypatch.setattr(planner, "build_tour", real)
    monkeypatch.setattr(lazy, "solve_tsp", real_solve)
    resp = ros.plan_tour()
    assert resp.success and json.loads(resp.message)["budget_hit"] is False


def test_an_overrunning_plan_is_stopped_by_force_and_the_next_request_works(ros_factory, monkeypatch):
    real = planner.plan_request
    ended: list[str] = []

    def stubborn(obstacles, goals, start, params, deadline=None):
        """A stage that never looks at the deadline (pure Python, up to 60 s)."""
        end = time.monotonic() + 60.0
        x = 0
        try:
            while time.monotonic() < end:
                x += 1
        except BaseException as e:
            ended.append(type(e).__name__)
            raise
        ended.append("ran to the end")
        return real(obstacles, goals, start, params, deadline)

    monkeypatch.setattr(planner, "plan_request", stubborn)
    ros = ros_factory(planning__time_budget=0.3, budget_grace=0.2)
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    resp = ros.plan_tour()
    assert not resp.success, resp.message
    assert "time budget exceeded" in resp.message and "stopped by force" in resp.message, resp.message
    assert ended == ["_HardStop"]
    assert not ros.node.is_planning()
    # the next request works (budget back to normal, the real planner)
    monkeypatch.setattr(planner, "plan_request", real)
    ros.set("planning.time_budget", 30.0)
    resp = ros.plan_tour()
    assert resp.success, resp.message
    assert not ros.tours or len(ros.tours) == 1  # the stopped plan published nothing


def test_budget_grace_zero_never_forces(ros_factory, monkeypatch):
    real = planner.plan_request
    ended: list[str] = []

    def slow(obstacles, goals, start, params, deadline=None):
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            pass
        ended.append("ran to the end")
        return real(obstacles, goals, start, params.with_values({"planning.time_budget": 0.0}), None)

    monkeypatch.setattr(planner, "plan_request", slow)
    ros = ros_factory(planning__time_budget=0.2, budget_grace=0.0)
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    resp = ros.plan_tour()
    assert ended == ["ran to the end"] and resp.success, resp.message

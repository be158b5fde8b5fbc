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
import threading
import time

import numpy as np
import pytest
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from node_harness import FRAME, TIMEOUT, tour_request, wait_for
from node_harness import box_marker as _box_marker
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.base.termination import Termination
from pathcoord_ros.core.coordinator import planner
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.scene import scene_from_dict
from pathcoord_ros.core.world.world import World
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.node import ALREADY_RUNNING

SHELF = ([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])  # blocks goal 0 -> goal 1
CRATE = ([5.4, 1.5, -0.5], [5.8, 2.5, 0.5])  # blocks goal 2 -> goal 3
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2]])
OTHER_GOALS = np.array([[0.0, 3.0, 0.0], [6.0, -2.0, 0.0], [8.0, 4.0, 1.0], [1.0, 5.0, 2.0], [9.0, 0.0, 0.0]])


def box_marker(ns: str, mid: int, box: tuple, action: int = Marker.ADD) -> Marker:
    return _box_marker(ns, mid, box[0], box[1], action=action)


class Gate:
    """Wraps planner.plan_request: each plan waits until released (the test holds it in flight)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()
        self.snapshots: list[tuple] = []
        real = planner.plan_request

        def gated(obstacles, goals, start, params, stop=None, **kw):
            self.snapshots.append(([o.name for o in obstacles], np.array(goals), params["frame_id"]))
            self.entered.set()
            assert self.release.wait(TIMEOUT), "the test never released the plan"
            return real(obstacles, goals, start, params, stop, **kw)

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
    a = ros.tour_cli.call_async(tour_request())
    b = ros.tour_cli2.call_async(tour_request())  # from another client node, at once
    try:
        wait_for(gate.entered.is_set, "one plan to start")
        wait_for(lambda: a.done() or b.done(), "the refusal of the other call")
        refused, running = (a, b) if a.done() else (b, a)
        assert not running.done()
        assert refused.result().error_code == PlanTour.Response.BUSY and refused.result().error_msg == ALREADY_RUNNING
    finally:
        gate.release.set()
    wait_for(running.done, "the running plan")
    assert running.result().error_code == 0, running.result().error_msg
    assert len(gate.snapshots) == 1  # the refused call never planned
    resp = ros.plan_tour()  # and the node is free again
    assert resp.error_code == 0, resp.error_msg


def test_obstacle_updates_during_a_plan_count_for_the_next(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(tour_request())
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
    assert first.result().error_code == 0, first.result().error_msg
    assert gate.snapshots[0][0] == ["shelves/7"]
    wait_for(lambda: len(ros.tours) == 1 and len(ros.markers) == 1, "the first tour")
    assert obstacle_names_of(ros.markers[0]) == ["shelves/7"]
    check_tour(tour_points(ros.tours[0]), GOALS, [SHELF])
    # the next plan uses the update
    resp = ros.plan_tour()
    assert resp.error_code == 0, resp.error_msg
    assert json.loads(resp.details_json)["obstacles"] == 1
    wait_for(lambda: len(ros.tours) == 2 and len(ros.markers) == 2, "the second tour")
    assert obstacle_names_of(ros.markers[1]) == ["crates/1"]
    check_tour(tour_points(ros.tours[1]), GOALS, [CRATE])
    assert ros.node.inputs()["obstacles"] == ["crates/1"]


def test_goal_list_replaced_mid_plan(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(tour_request())
    try:
        wait_for(gate.entered.is_set, "the first plan to start")
        ros.goals(OTHER_GOALS)
        assert not first.done()
    finally:
        gate.release.set()
    wait_for(first.done, "the first plan")
    assert first.result().error_code == 0 and json.loads(first.result().details_json)["goals"] == len(GOALS)
    wait_for(lambda: len(ros.tours) == 1, "the first tour")
    check_tour(tour_points(ros.tours[0]), GOALS, [SHELF])
    resp = ros.plan_tour()
    assert resp.error_code == 0 and json.loads(resp.details_json)["goals"] == len(OTHER_GOALS), resp.error_msg
    wait_for(lambda: len(ros.tours) == 2, "the second tour")
    check_tour(tour_points(ros.tours[1]), OTHER_GOALS, [SHELF])


def test_parameters_changed_mid_plan_count_for_the_next(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(tour_request())
    try:
        wait_for(gate.entered.is_set, "the first plan to start")
        # (frame_id is read-only since issue 14; the budget is an ordinary run-time parameter)
        ros.set("planning.time_budget", 1e-9)
    finally:
        gate.release.set()
    wait_for(first.done, "the first plan")
    assert first.result().error_code == 0, first.result().error_msg  # planned with its snapshot's 30 s
    wait_for(lambda: ros.tours, "the first tour")
    assert len(ros.tours[0].poses) > len(GOALS)
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.TIMEOUT and "time budget exceeded" in resp.error_msg, resp.error_msg


def test_plan_path_is_served_while_a_tour_is_planned(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    first = ros.tour_cli.call_async(tour_request())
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
    assert first.result().error_code == 0


# ---------------------------------------------------------------------------- point 3: time budget
def test_budget_running_out_in_the_tsp_keeps_the_best_tour_marked(ros_factory, monkeypatch):
    import pathcoord_ros.core.coordinator.lazy as lazy

    real = planner.build_tour
    real_solve = lazy.solve_tsp
    calls = []

    def late(points, lengths, paths, params, start_index=None, stop=None, **kw):
        calls.append(stop)
        return real(points, lengths, paths, params, start_index=start_index,
                    stop=Termination.at(time.monotonic() - 1.0), **kw)

    def late_solve(D, params, *args, **kw):  # the lazy search runs the TSP itself
        kw["stop"] = Termination.at(time.monotonic() - 1.0)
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
    assert resp.error_code == 0, resp.error_msg
    assert resp.budget_hit and json.loads(resp.details_json)["verified"] is True
    assert any("time budget" in w for w in resp.warnings)
    wait_for(lambda: ros.tours, "the tour")
    check_tour(tour_points(ros.tours[0]), OTHER_GOALS, [SHELF])
    # without the forced deadline: not marked
    monkeypatch.setattr(planner, "build_tour", real)
    monkeypatch.setattr(lazy, "solve_tsp", real_solve)
    resp = ros.plan_tour()
    assert resp.error_code == 0 and resp.budget_hit is False


def test_an_overrunning_plan_is_stopped_by_force_and_the_next_request_works(ros_factory, monkeypatch):
    real = planner.plan_request
    ended: list[str] = []

    def stubborn(obstacles, goals, start, params, stop=None, **kw):
        """A stage that never looks at its termination condition (pure Python, up to 60 s)."""
        end = time.monotonic() + 60.0
        x = 0
        try:
            while time.monotonic() < end:
                x += 1
        except BaseException as e:
            ended.append(type(e).__name__)
            raise
        ended.append("ran to the end")
        return real(obstacles, goals, start, params, stop, **kw)

    monkeypatch.setattr(planner, "plan_request", stubborn)
    ros = ros_factory(planning__time_budget=0.3, budget_grace=0.2)
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.TIMEOUT, resp.error_msg
    assert "time budget exceeded" in resp.error_msg and "stopped by force" in resp.error_msg, resp.error_msg
    assert ended == ["HardStop"]
    assert not ros.node.is_planning()
    # the next request works (budget back to normal, the real planner)
    monkeypatch.setattr(planner, "plan_request", real)
    ros.set("planning.time_budget", 30.0)
    resp = ros.plan_tour()
    assert resp.error_code == 0, resp.error_msg
    # the stopped plan published no tour, only the empty Path that clears the latched one
    wait_for(lambda: any(t.poses for t in ros.tours), "the tour")
    assert [bool(t.poses) for t in ros.tours] in ([False, True], [True])


def test_budget_grace_zero_never_forces(ros_factory, monkeypatch):
    real = planner.plan_request
    ended: list[str] = []

    def slow(obstacles, goals, start, params, stop=None, **kw):
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            pass
        ended.append("ran to the end")
        return real(obstacles, goals, start, params.with_values({"planning.time_budget": 0.0}), None, **kw)

    monkeypatch.setattr(planner, "plan_request", slow)
    ros = ros_factory(planning__time_budget=0.2, budget_grace=0.0)
    ros.obstacles(box_marker("shelves", 7, SHELF), expect=["shelves/7"])
    ros.goals(GOALS)
    resp = ros.plan_tour()
    assert ended == ["ran to the end"] and resp.error_code == 0, resp.error_msg

"""The typed tour interfaces of the node, in-process (test/node_harness.py).

- ``compute_tour``: feedback at every stage and while legs are planned, legs_done
  growing, best_length 0 until a tour exists; cancel stops the plan, publishes nothing and
  leaves the node ready; one plan at a time across the action and ``plan_tour`` (BUSY; a
  second goal is rejected at goal time, or with ``preempt`` replaces the running one);
  a goal whose client is gone is canceled; finished goals are released; bad fields are
  INVALID_REQUEST; ``planning_time`` is a Duration.
- ``plan_tour`` with the goals and the start in the request (no publish-then-call race),
  and fed by the goals topic when the request has none.
- Open tours (``open_tour``): no return leg, never longer than the closed tour minus its
  return leg, and optimal by an exact search of the open problem on the shared scenes with
  n <= 12.
"""

from __future__ import annotations

import json
import math
import threading
import time
from itertools import combinations

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from common import SCENES
from nav_msgs.msg import Path
from node_harness import FRAME, TIMEOUT, HeldLegs, box_marker, wait_for
from visualization_msgs.msg import MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator import planner
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.scene import load_scene
from pathcoord_ros.core.world.world import World
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.publishers import LATCHED_QOS
from pathcoord_ros.ros.tour_answer import seconds

R = PlanTour.Response
SHELF = ([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2]])
START = np.array([-1.0, -1.0, 0.0])
SMALL_SCENES = sorted(p.stem for p in SCENES.glob("*.yaml") if len(load_scene(p).goals) <= 12)


def scene_markers(scene) -> list:
    return [conv.obstacle_to_marker(o, "scene", i, FRAME) for i, o in enumerate(scene.obstacles)]


def shelf_world() -> World:
    return World([ConvexPolyhedron.box(*SHELF, "shelves/7")])


def check_tour(points: np.ndarray, goals: np.ndarray, world: World, closed: bool) -> None:
    if closed:
        assert np.allclose(points[0], points[-1])
    for i, g in enumerate(goals):
        assert np.linalg.norm(points - g, axis=1).min() < 1e-9, f"goal {i} is not on the tour"
    assert not world.segments_blocked(points[:-1], points[1:]).any()


def exact_open_length(L: np.ndarray, first: int | None = None) -> float:
    """The shortest open path through all nodes (from ``first`` if given): the test's own
    Held-Karp over subsets, independent of the planner's TSP code."""
    m = len(L)
    if m == 1:
        return 0.0
    starts = [first] if first is not None else range(m)
    best: dict[tuple[int, int], float] = {}
    for s in starts:
        best[(1 << s, s)] = 0.0
    for size in range(2, m + 1):
        for subset in combinations(range(m), size):
            mask = sum(1 << k for k in subset)
            if first is not None and not mask & (1 << first):
                continue
            for j in subset:
                prev = mask & ~(1 << j)
                cands = [best[(prev, k)] + L[k, j] for k in subset if k != j and (prev, k) in best]
                if cands:
                    best[(mask, j)] = min(cands)
    full = (1 << m) - 1
    return min(best[(full, j)] for j in range(m) if (full, j) in best)


# ---------------------------------------------------------------------------- the action
def test_compute_tour_feedback_at_every_stage_and_during_legs(ros_factory):
    # all pairs, so that the stages run once each in order (the lazy search interleaves
    # "legs" and "tsp" events and grows legs_total: test_lazy.py covers that)
    scene = load_scene(SCENES / "shelves.yaml")
    ros = ros_factory(planning__pairs="all")
    ros.obstacles(*scene_markers(scene), expect=[f"scene/{i}" for i in range(len(scene.obstacles))])
    feedback: list = []
    handle = ros.compute_tour(feedback, goals=scene.goals)
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.error_code == R.NONE, result.error_msg
    n = len(scene.goals)
    stages = [f.stage for f in feedback]
    assert [s for k, s in enumerate(stages) if k == 0 or s != stages[k - 1]] == \
        ["configuration_space", "legs", "tsp", "verify", "done"], stages
    done = [f.legs_done for f in feedback]
    assert done == sorted(done), f"legs_done went back: {done}"
    distinct = sorted(set(done))
    assert distinct[0] == 0 and distinct[-1] == n * (n - 1) // 2 and len(distinct) >= 3, done
    # the total is known once the legs stage has begun (its opening event may still say 0)
    assert all(f.legs_total == n * (n - 1) // 2 for f in feedback if f.stage != "configuration_space"
               and (f.legs_done > 0 or f.stage != "legs")), [(f.stage, f.legs_done, f.legs_total) for f in feedback]
    elapsed = [f.elapsed for f in feedback]
    assert elapsed == sorted(elapsed) and elapsed[-1] <= seconds(result.planning_time) + 1.0
    assert all(f.best_length == 0.0 for f in feedback if f.stage in ("configuration_space", "legs", "tsp"))
    assert feedback[-1].best_length == pytest.approx(result.length, rel=1e-12)
    # The result is the tour published on `tour`, every goal on it, no obstacle cut.
    wait_for(lambda: ros.tours, "the tour")
    pts = conv.path_to_points(result.tour)
    assert np.allclose(pts, conv.path_to_points(ros.tours[-1]))
    check_tour(pts, scene.goals, scene.world(), closed=True)
    assert sorted(result.order) == list(range(n)) and len(result.leg_lengths) == n
    assert math.isclose(sum(result.leg_lengths), result.length, rel_tol=1e-9)
    details = json.loads(result.details_json)
    assert {"timing", "tsp", "pairwise"} <= set(details) and details["goals"] == n
    assert {"pairwise", "tsp", "verify"} <= set(details["timing"])


def test_compute_tour_cancel_stops_publishes_nothing_node_ready(ros_factory, monkeypatch):
    scene = load_scene(SCENES / "dense_shelves.yaml")
    held = HeldLegs(monkeypatch)  # the plan stays in its legs stage until it is stopped
    ros = ros_factory()
    ros.obstacles(*scene_markers(scene), expect=[f"scene/{i}" for i in range(len(scene.obstacles))])
    published = ros.latched(Path, "tour")
    feedback: list = []
    handle = ros.compute_tour(feedback, goals=scene.goals)
    wait_for(lambda: any(f.stage == "legs" for f in feedback), "the legs stage")
    wait_for(held.entered.is_set, "the plan held in its legs stage")
    t0 = time.monotonic()
    cancel = handle.cancel_goal_async()
    status, result = ros.action_result(handle)
    latency = time.monotonic() - t0
    print(f"cancel answered after {latency:.3f} s")  # the bench (node_latency) measures it under load
    wait_for(cancel.done, "the cancel answer")
    assert status == GoalStatus.STATUS_CANCELED, status
    assert result.error_code == R.CANCELED and "canceled" in result.error_msg, result.error_msg
    assert not ros.node.is_planning()
    assert not any(t.name == "pathcoord-plan" and t.is_alive() for t in threading.enumerate()), \
        "the canceled plan's thread still runs"
    assert len(result.tour.poses) == 0 and list(result.order) == []
    time.sleep(0.2)
    assert published == [] and ros.tours == [] and ros.markers == []  # nothing at all was published
    # The node is ready: the next plan (a small one) works at once.
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["scene/" + str(i) for i in
                                                          range(len(scene.obstacles))] + ["shelves/7"])
    resp = ros.plan_tour(goals=[[20.0, 20.0, 20.0], [21.0, 21.0, 21.0]])
    assert resp.error_code == R.NONE, resp.error_msg


class Gate:
    """Holds every plan in flight until released (wraps planner.plan_request)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.entered, self.release = threading.Event(), threading.Event()
        real = planner.plan_request

        def gated(*args, **kwargs):
            self.entered.set()
            assert self.release.wait(TIMEOUT), "the test never released the plan"
            return real(*args, **kwargs)

        monkeypatch.setattr(planner, "plan_request", gated)


def test_busy_across_plan_tour_and_compute_tour(ros_factory, monkeypatch):
    gate = Gate(monkeypatch)
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    # An action running: plan_tour is BUSY, and a second goal is rejected at goal time (as
    # Nav2's servers do: never accepted and then aborted).
    handle = ros.compute_tour(goals=GOALS)
    try:
        wait_for(gate.entered.is_set, "the action's plan to start")
        resp = ros.plan_tour(goals=GOALS)
        assert resp.error_code == R.BUSY and "already running" in resp.error_msg, resp.error_msg
        assert not ros.send_goal(goals=GOALS).accepted
    finally:
        gate.release.set()
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.error_code == R.NONE, result.error_msg
    # A service call running: a goal is rejected.
    gate.entered.clear()
    gate.release.clear()
    fut = ros.tour_cli.call_async(PlanTour.Request(goals=conv.goals_to_pose_array(GOALS, FRAME)))
    try:
        wait_for(gate.entered.is_set, "the service's plan to start")
        assert not ros.send_goal(goals=GOALS).accepted
    finally:
        gate.release.set()
    wait_for(fut.done, "the service's answer")
    assert fut.result().error_code == R.NONE


def test_preempt_true_a_new_goal_replaces_the_running_plan_which_ends_canceled(ros_factory, monkeypatch):
    scene = load_scene(SCENES / "dense_shelves.yaml")
    held = HeldLegs(monkeypatch)  # the first plan stays in its legs stage until it is stopped
    ros = ros_factory(preempt=True)
    ros.obstacles(*scene_markers(scene), expect=[f"scene/{i}" for i in range(len(scene.obstacles))])
    feedback: list = []
    first = ros.compute_tour(feedback, goals=scene.goals)
    wait_for(lambda: any(f.stage == "legs" for f in feedback), "the first goal's legs stage")
    wait_for(held.entered.is_set, "the first plan held in its legs stage")
    second = ros.compute_tour(goals=[[20.0, 20.0, 20.0], [21.0, 21.0, 21.0]])  # accepted: it preempts
    status1, res1 = ros.action_result(first)
    status2, res2 = ros.action_result(second)
    assert status1 == GoalStatus.STATUS_CANCELED and res1.error_code == R.CANCELED, res1.error_msg
    assert "preempted" in res1.error_msg, res1.error_msg
    assert status2 == GoalStatus.STATUS_SUCCEEDED and res2.error_code == R.NONE, res2.error_msg
    assert len(res2.order) == 2 and not ros.node.is_planning()
    # The preempted plan published nothing: the one tour published is the second goal's.
    wait_for(lambda: ros.tours, "the second goal's tour")
    assert len(ros.tours) == 1 and np.allclose(conv.path_to_points(ros.tours[0]), conv.path_to_points(res2.tour))


def test_a_plan_whose_action_client_is_gone_is_canceled(ros_factory, monkeypatch):
    import os

    from rclpy.action import ActionClient
    from rclpy.node import Node

    from pathcoord_interfaces.action import ComputeTour
    from pathcoord_ros.ros.client import tour_goal, tour_request

    scene = load_scene(SCENES / "dense_shelves.yaml")
    held = HeldLegs(monkeypatch)  # the plan stays in its legs stage until it is stopped
    ros = ros_factory(node=False)
    # In a namespace of its own, so that the goal's client is the action's only one (the
    # server tells by the feedback subscribers of goal time: none left, nobody can read
    # the result).
    ns = f"/orphan_{os.getpid()}"
    node = ros.start_node(namespace=ns)
    ros.publish(ros.client.create_publisher(MarkerArray, f"{ns}/obstacles", LATCHED_QOS),
                MarkerArray(markers=scene_markers(scene)))
    wait_for(lambda: len(node.inputs()["obstacles"]) == len(scene.obstacles), "the obstacles")
    # the client on a node of its own, which goes away as a process's would: out of the
    # executor first, then destroyed (never destroyed under a spinning executor)
    gone_node = Node("orphaning_client", context=ros.ctx)
    ros.executor.add_node(gone_node)
    gone = ActionClient(gone_node, ComputeTour, f"{ns}/compute_tour")
    wait_for(gone.server_is_ready, "the action server")
    sent = gone.send_goal_async(tour_goal(tour_request(goals=scene.goals)))
    wait_for(sent.done, "the goal response")
    assert sent.result().accepted
    wait_for(node.is_planning, "the plan to start")
    wait_for(held.entered.is_set, "the plan held in its legs stage")
    published = ros.latched(Path, f"{ns}/tour")
    t0 = time.monotonic()
    ros.executor.remove_node(gone_node)
    time.sleep(0.2)
    gone.destroy()  # the client is gone (a node's destroy_node leaves its action clients)
    gone_node.destroy_node()
    wait_for(lambda: not node.is_planning(), "the orphaned plan to be canceled", timeout=20.0)
    print(f"the orphaned plan stopped {time.monotonic() - t0:.3f} s after its client was destroyed "
          f"(budget {node.current_params()['planning.time_budget']:g} s)")
    time.sleep(0.2)
    assert published == []  # canceled: nothing published


def test_finished_goal_handles_are_released(ros_factory):
    from pathcoord_ros.ros import action as action_mod

    ros = ros_factory()
    status, res = ros.action_result(ros.compute_tour(goals=[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]))
    assert status == GoalStatus.STATUS_SUCCEEDED, res.error_msg
    server = ros.node.action.server
    assert len(server._goal_handles) == 1  # kept for its result for a while ...
    wait_for(lambda: len(server._goal_handles) == 0, "the finished goal to be released",
             timeout=action_mod.RESULT_TIMEOUT_S + 15.0)  # ... then released (rclpy's default: 900 s)


def test_invalid_request_fields_and_duration_planning_time(ros_factory):
    ros = ros_factory()
    for bad in (-1.0, float("nan"), float("inf")):
        resp = ros.plan_tour(goals=GOALS, time_budget=bad)
        assert resp.error_code == R.INVALID_REQUEST and "time_budget" in resp.error_msg, (bad, resp.error_msg)
        status, res = ros.action_result(ros.compute_tour(goals=GOALS, time_budget=bad))
        assert status == GoalStatus.STATUS_ABORTED and res.error_code == R.INVALID_REQUEST, res.error_msg
    ok = ros.plan_tour(goals=GOALS)
    assert ok.error_code == R.NONE, ok.error_msg
    # builtin_interfaces/Duration, as nav2_msgs: whole seconds and nanoseconds
    assert 0 <= ok.planning_time.nanosec < 10**9 and seconds(ok.planning_time) > 0
    assert math.isclose(seconds(ok.planning_time), json.loads(ok.details_json)["planning_time_s"], abs_tol=1e-6)


# ---------------------------------------------------------------------------- the service
def test_plan_tour_goals_and_start_in_the_request_override_the_topics(ros_factory):
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    other = np.array([[0.0, 3.0, 0.0], [6.0, -2.0, 0.0], [8.0, 4.0, 1.0]])
    ros.goals(other)  # the topic's goals and start, overridden by the request's
    ros.start([9.0, 9.0, 9.0])
    resp = ros.plan_tour(goals=GOALS, start=START)
    assert resp.error_code == R.NONE, resp.error_msg
    pts = conv.path_to_points(resp.tour)
    world = shelf_world()
    check_tour(pts, GOALS, world, closed=True)
    assert np.allclose(pts[0], START) and sorted(resp.order) == [0, 1, 2, 3]
    assert json.loads(resp.details_json)["start"] == START.tolist()
    # With an empty request: the topic's goals and start.
    resp = ros.plan_tour()
    assert resp.error_code == R.NONE, resp.error_msg
    pts = conv.path_to_points(resp.tour)
    check_tour(pts, other, world, closed=True)
    assert np.allclose(pts[0], [9.0, 9.0, 9.0]) and len(resp.order) == 3
    # A request's own time budget: exceeded at once.
    resp = ros.plan_tour(goals=GOALS, time_budget=1e-9)
    assert resp.error_code == R.TIMEOUT and "1e-09 s" in resp.error_msg, resp.error_msg


@pytest.mark.parametrize("name", SMALL_SCENES)
def test_open_tour_no_longer_than_closed_minus_return_leg_and_optimal(ros_factory, name):
    scene = load_scene(SCENES / f"{name}.yaml")
    n = len(scene.goals)
    closed = planner.plan(scene, Params(scene.params))  # the core, for the pair lengths
    L = closed.pairwise.lengths[:n, :n]
    ros = ros_factory(**{k.replace(".", "__"): v for k, v in scene.params.items()},
                      robot_radius=float(scene.robot_radius))
    ros.obstacles(*scene_markers(scene), expect=[f"scene/{i}" for i in range(len(scene.obstacles))])
    status, res = ros.action_result(ros.compute_tour(goals=scene.goals, open_tour=True))
    assert status == GoalStatus.STATUS_SUCCEEDED and res.error_code == R.NONE, res.error_msg
    pts = conv.path_to_points(res.tour)
    check_tour(pts, scene.goals, scene.world(), closed=False)
    assert json.loads(res.details_json)["open"] is True
    assert sorted(res.order) == list(range(n)) and len(res.leg_lengths) == n - 1  # no return leg
    assert math.isclose(sum(res.leg_lengths), res.length, rel_tol=1e-9, abs_tol=1e-12)
    assert np.allclose(pts[0], scene.goals[res.order[0]]) and np.allclose(pts[-1], scene.goals[res.order[-1]])
    # no longer than the closed tour without its return leg (an open path itself)
    assert res.length <= closed.tour_length - closed.tour.leg_lengths[-1] + 1e-9
    # optimal over the same pair lengths (the node plans them as the core does)
    ordered = [int(i) for i in res.order]
    assert math.isclose(sum(L[a, b] for a, b in zip(ordered, ordered[1:])), res.length, rel_tol=1e-9)
    assert res.length == pytest.approx(exact_open_length(L), rel=1e-9)


def test_open_tour_from_the_start_through_the_service(ros_factory):
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    closed = ros.plan_tour(goals=GOALS, start=START)
    opened = ros.plan_tour(goals=GOALS, start=START, open_tour=True)
    assert closed.error_code == R.NONE and opened.error_code == R.NONE, opened.error_msg
    pts = conv.path_to_points(opened.tour)
    assert np.allclose(pts[0], START) and not np.allclose(pts[-1], START)
    assert len(opened.leg_lengths) == len(GOALS) and len(closed.leg_lengths) == len(GOALS) + 1
    assert opened.length <= closed.length - closed.leg_lengths[-1] + 1e-9
    check_tour(pts, GOALS, shelf_world(), closed=False)
    # optimal: the exact open path from the start over the pair lengths the core plans
    core = planner.plan_request([ConvexPolyhedron.box(*SHELF, "shelves/7")], GOALS, START, Params())
    assert core.tour_length == pytest.approx(closed.length, rel=1e-9)  # the node plans as the core does
    assert opened.length == pytest.approx(exact_open_length(core.pairwise.lengths, first=len(GOALS)), rel=1e-9)

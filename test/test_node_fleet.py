"""``compute_fleet_tour`` in the node, in-process (test/node_harness.py): robots share the
goals.

- A round trip on the shelves fleet scene: feedback at the stages with the legs counts,
  every goal in exactly one robot's tour, every path from its robot's start, of its
  length, collision-free (python-fcl against the boxes), latched on ``fleet/<robot>/tour``
  and drawn on ``fleet_markers`` (one colour per robot).
- Cancel mid plan: CANCELED, nothing published, the node ready for the next goal.
- One robot gives the tour ``compute_tour`` gives for the same goals and start.
- A robot with no goals gets an empty tour (an empty Path, also on its topic).
- Bad input answered by its code, naming the culprit; the request checks shared with
  ``compute_tour`` (stale obstacles, tf, busy at goal time, lifecycle).
"""

from __future__ import annotations

import json
import re
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Time
from common import REPO
from nav_msgs.msg import Path
from node_harness import FRAME, FakeTfBuffer, HeldLegs, box_marker, wait_for
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.action import ComputeFleetTour
from pathcoord_ros.core.coordinator.verify import verify_path
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.scene import load_scene
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.client import fleet_goal

R = ComputeFleetTour.Result
FLEET_SCENE = REPO / "data" / "fleet" / "shelves_fleet.yaml"
#: The Hopfield stage capped by its work, not by the wall clock: the same tour on a loaded machine.
DET = {"tsp__hopfield_max_time": 1e6}
SHELF = ([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2]])


def scene_markers(scene) -> list[Marker]:
    return [conv.obstacle_to_marker(o, "scene", i, FRAME) for i, o in enumerate(scene.obstacles)]


def with_obstacles(ros, scene) -> None:
    ros.obstacles(*scene_markers(scene), expect=[f"scene/{i}" for i in range(len(scene.obstacles))])


def fleet(ros, feedback: list | None = None, **fields):
    """Run a compute_fleet_tour goal that must be accepted: ``(status, result)``."""
    handle = ros.api.send_fleet_goal(feedback=feedback.append if feedback is not None else None, **fields)
    assert handle.accepted, "the compute_fleet_tour goal was rejected"
    return ros.api.goal_result(handle)


def polyline_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def check_fleet(result, goals: np.ndarray, starts: np.ndarray, obstacles, closed: bool) -> None:
    """Every goal in exactly one tour; every path from its start (back to it when closed),
    through its goals in order, of its length, clear of the obstacles (fcl)."""
    assert sorted(i for t in result.tours for i in t.order) == list(range(len(goals)))
    for t, s in zip(result.tours, starts):
        pts = conv.path_to_points(t.path)
        if not t.order:
            assert len(t.path.poses) == 0 and t.length == 0.0
            continue
        assert t.path.header.frame_id == FRAME
        end = s if closed else goals[t.order[-1]]
        assert np.allclose(pts[0], s) and np.allclose(pts[-1], end)
        at = [int(np.argmin(np.linalg.norm(pts - goals[i], axis=1))) for i in t.order]
        assert at == sorted(at) and all(np.linalg.norm(pts[k] - goals[i]) < 1e-9 for k, i in zip(at, t.order))
        assert polyline_length(pts) == pytest.approx(t.length, rel=1e-6)
        assert verify_path(pts, obstacles) == [], t.robot
    lengths = [t.length for t in result.tours]
    assert result.makespan == pytest.approx(max(lengths)) and result.total_length == pytest.approx(sum(lengths))


# ---------------------------------------------------------------------------- the round trip
def test_fleet_round_trip_feedback_tours_collision_free_and_latched(ros_factory):
    scene = load_scene(FLEET_SCENE)
    spec = scene.fleet
    ros = ros_factory(**DET)
    with_obstacles(ros, scene)
    feedback: list = []
    status, result = fleet(ros, feedback, goals=scene.goals, robot_starts=spec.starts, robot_names=spec.names)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.error_code == R.NONE, result.error_msg
    assert [t.robot for t in result.tours] == ["r1", "r2", "r3"]
    check_fleet(result, scene.goals, spec.starts, scene.obstacles, closed=True)
    assert sum(1 for t in result.tours if t.order) >= 2  # the makespan shares the work
    # feedback: the stages in order (the lazy legs interleave legs and the fleet search)
    stages = [f.stage for f in feedback]
    assert stages[0] == "configuration_space" and stages[-2:] == ["verify", "done"], stages
    assert {"legs", "tsp"} <= set(stages), stages
    done = [f.legs_done for f in feedback]
    assert done == sorted(done) and done[-1] > 0, done
    assert all(f.legs_done <= f.legs_total for f in feedback if f.stage != "configuration_space")
    n_points = len(scene.goals) + len(spec.names)
    assert 0 < feedback[-1].legs_total <= n_points * (n_points - 1) // 2
    assert all(f.best_length == 0.0 for f in feedback if f.stage in ("configuration_space", "legs", "tsp"))
    assert feedback[-1].best_length == pytest.approx(result.makespan)
    elapsed = [f.elapsed for f in feedback]
    assert elapsed == sorted(elapsed)
    details = json.loads(result.details_json)
    assert details["objective"] == "makespan" and details["verified"] is True
    assert set(details["robots"]) == {"r1", "r2", "r3"}
    # latched: a subscriber that comes after the plan gets every robot's path and the markers
    subs = {name: ros.latched(Path, f"fleet/{name}/tour") for name in spec.names}
    markers = ros.latched(MarkerArray, "fleet_markers")
    wait_for(lambda: all(subs.values()) and markers, "the latched fleet paths and markers")
    for t in result.tours:
        assert np.allclose(conv.path_to_points(subs[t.robot][-1]), conv.path_to_points(t.path))
    ms = markers[-1].markers
    assert ms[0].action == Marker.DELETEALL
    lines = [m for m in ms if m.ns == "tours"]
    assert len(lines) == sum(1 for t in result.tours if t.order)
    assert len({(m.color.r, m.color.g, m.color.b) for m in lines}) == len(lines)  # one colour per robot
    labels = {m.id: m.text for m in ms if m.ns == "labels"}
    for t in result.tours:
        assert [labels[i] for i in t.order] == [str(k + 1) for k in range(len(t.order))]
    assert sorted(m.text for m in ms if m.ns == "robots") == ["r1", "r2", "r3"]
    assert ros.tours == []  # the single tour's topic is not touched


def test_total_open_tours_end_at_their_last_goal(ros_factory):
    scene = load_scene(FLEET_SCENE)
    ros = ros_factory(**DET)
    with_obstacles(ros, scene)
    status, result = fleet(ros, goals=scene.goals, robot_starts=scene.fleet.starts, objective="total",
                           return_to_start=False)
    assert result.error_code == R.NONE, result.error_msg
    assert [t.robot for t in result.tours] == ["robot0", "robot1", "robot2"]  # no names: robot0, ...
    check_fleet(result, scene.goals, scene.fleet.starts, scene.obstacles, closed=False)
    assert json.loads(result.details_json)["objective"] == "total"


# ---------------------------------------------------------------------------- cancel
def test_fleet_cancel_stops_publishes_nothing_node_ready(ros_factory, monkeypatch):
    scene = load_scene(REPO / "data" / "scenes" / "dense_shelves.yaml")
    held = HeldLegs(monkeypatch)  # the plan stays in its legs stage until it is stopped
    lo = np.min([o.vertices.min(axis=0) for o in scene.obstacles], axis=0)
    starts = lo - 1.0 + np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
    ros = ros_factory()
    with_obstacles(ros, scene)
    markers = ros.latched(MarkerArray, "fleet_markers")
    paths = {k: ros.latched(Path, f"fleet/robot{k}/tour") for k in range(3)}
    feedback: list = []
    handle = ros.api.send_fleet_goal(feedback=feedback.append, goals=scene.goals, robot_starts=starts)
    assert handle.accepted
    wait_for(lambda: any(f.stage == "legs" and f.legs_done > 0 for f in feedback), "the legs stage")
    wait_for(held.entered.is_set, "the plan held in its legs stage")
    cancel = handle.cancel_goal_async()
    status, result = ros.api.goal_result(handle)
    wait_for(cancel.done, "the cancel answer")
    assert status == GoalStatus.STATUS_CANCELED, (status, result.error_msg)
    assert result.error_code == R.CANCELED and "canceled" in result.error_msg, result.error_msg
    assert list(result.tours) == []
    assert not ros.node.is_planning()
    assert not any(t.name == "pathcoord-plan" and t.is_alive() for t in threading.enumerate())
    time.sleep(0.2)
    assert markers == [] and not any(paths.values())  # nothing at all was published
    # the node is ready: the next fleet goal (far from the shelves) plans at once
    status, result = fleet(ros, goals=[[60.0, 60.0, 60.0], [61.0, 61.0, 61.0], [62.0, 60.0, 60.0]],
                           robot_starts=[[59.0, 59.0, 59.0], [63.0, 63.0, 63.0]])
    assert result.error_code == R.NONE, result.error_msg
    wait_for(lambda: markers, "the next plan's markers")


# ---------------------------------------------------------------------------- one robot, no goals
def test_one_robot_gives_the_compute_tour_tour(ros_factory):
    scene = load_scene(FLEET_SCENE)
    start = scene.fleet.starts[0]
    ros = ros_factory(**DET)
    with_obstacles(ros, scene)
    for back in (True, False):
        ros.node.requests.leg_cache.clear()  # both from scratch (no warm start from the last tour)
        handle = ros.compute_tour(goals=scene.goals, start=start, open_tour=not back)
        status, single = ros.action_result(handle)
        assert single.error_code == R.NONE, single.error_msg
        status, result = fleet(ros, goals=scene.goals, robot_starts=[start], robot_names=["solo"],
                               return_to_start=back)
        assert result.error_code == R.NONE, result.error_msg
        (t,) = result.tours
        assert t.robot == "solo" and list(t.order) == list(single.order)
        assert t.length == pytest.approx(single.length, rel=1e-12)
        assert result.makespan == result.total_length == t.length
        assert np.allclose(conv.path_to_points(t.path), conv.path_to_points(single.tour))


def test_a_robot_with_no_goals_gets_an_empty_tour(ros_factory):
    ros = ros_factory(**DET)
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    far = [500.0, 500.0, 0.0]
    status, result = fleet(ros, goals=GOALS, robot_starts=[[-1.0, -1.0, 0.0], far, [8.0, 3.0, 0.0]],
                           robot_names=["near", "far", "east"])
    assert result.error_code == R.NONE, result.error_msg
    by = {t.robot: t for t in result.tours}
    assert list(by["far"].order) == [] and by["far"].path.poses == [] and by["far"].length == 0.0
    assert by["far"].path.header.frame_id == FRAME
    check_fleet(result, GOALS, np.array([[-1.0, -1.0, 0.0], far, [8.0, 3.0, 0.0]]),
                [ConvexPolyhedron.box(*SHELF, "shelves/7")], closed=True)
    latched = ros.latched(Path, "fleet/far/tour")
    wait_for(lambda: latched, "far's latched path")
    assert latched[-1].poses == []
    # a later fleet without 'far': its topic is cleared, the others carry the new tours
    status, result = fleet(ros, goals=GOALS, robot_starts=[[-1.0, -1.0, 0.0]], robot_names=["near"])
    assert result.error_code == R.NONE, result.error_msg
    near = ros.latched(Path, "fleet/near/tour")
    wait_for(lambda: near and len(latched) >= 2, "the second fleet's paths")
    assert len(near[-1].poses) > len(GOALS) and latched[-1].poses == []


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("fields,code,words", [
    ({"robot_starts": None}, R.INVALID_REQUEST, "robot_starts is empty"),
    ({"robot_names": ["a"]}, R.INVALID_REQUEST, "1 names for 2 robot_starts"),
    ({"robot_names": ["a", "a"]}, R.INVALID_REQUEST, "'a' is used twice"),
    ({"robot_names": ["a", "2b"]}, R.INVALID_REQUEST, "'2b' (robot 1)"),
    ({"robot_names": ["a", "b/"]}, R.INVALID_REQUEST, "'b/'"),
    ({"objective": 7}, R.INVALID_REQUEST, "objective 7"),
    ({"time_budget": -1.0}, R.INVALID_REQUEST, "time_budget"),
    ({"robot_starts": [[-1.0, -1.0, 0.0], [2.5, 0.0, 0.0]], "robot_names": ["a", "b"]}, R.INVALID_START,
     "robot 'b': start at [2.5, 0, 0] lies inside obstacle 'shelves/7'"),
    ({"robot_starts": [[-1.0, -1.0, 0.0], [np.nan, 0.0, 0.0]]}, R.INVALID_START, "robot 'robot1': the start"),
    ({"goals": [[0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]]}, R.INVALID_GOAL, "goal 1"),
    ({"goals": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]}, R.DUPLICATE_GOALS, "goals 0 and 1"),
    ({"goals": [[0.0, 0.0, 0.0], [2.5, 0.0, 0.0]]}, R.GOAL_IN_OBSTACLE, "goal 1"),
    ({"goals": None}, R.NO_GOALS, "no goals"),
])
def test_bad_fleet_goals_are_answered_by_their_codes(ros_factory, fields, code, words):
    ros = ros_factory()
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    base = {"goals": GOALS, "robot_starts": [[-1.0, -1.0, 0.0], [8.0, 3.0, 0.0]]}
    status, result = fleet(ros, **{**base, **fields})
    assert status == GoalStatus.STATUS_ABORTED
    assert result.error_code == code and words in result.error_msg, (result.error_code, result.error_msg)
    markers = ros.latched(MarkerArray, "fleet_markers")
    if code == R.INVALID_REQUEST:  # refused at once: nothing published
        time.sleep(0.2)
        assert markers == []
    else:  # a plan that got as far as its inputs clears the latched view
        wait_for(lambda: markers, "the cleared fleet_markers")
        assert [m.action for m in markers[-1].markers] == [Marker.DELETEALL]
    # the node is ready
    status, result = fleet(ros, **base)
    assert result.error_code == R.NONE, result.error_msg


def test_fleet_shares_the_request_checks_of_compute_tour(ros_factory, monkeypatch):
    tf = FakeTfBuffer()
    ros = ros_factory(node=False)
    ros.start_node(tf_buffer=tf, obstacles_wait=0.3)
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    starts = [[-1.0, -1.0, 0.0], [8.0, 3.0, 0.0]]
    # robot starts in a frame without a transform: TF_ERROR naming the frame; with one: transformed
    goal = fleet_goal(GOALS, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], frame="base_link")
    goal.goals.header.frame_id = FRAME
    status, result = fleet(ros, goal=goal)
    assert result.error_code == R.TF_ERROR and "'base_link'" in result.error_msg, result.error_msg
    tf.set(FRAME, "base_link", [0.0, 0.0, 0.0, 1.0], [-1.0, -1.0, 0.0])
    status, result = fleet(ros, goal=goal)
    assert result.error_code == R.NONE, result.error_msg
    check_fleet(result, GOALS, np.array([[-1.0, -1.0, 0.0], [0.0, -1.0, 0.0]]),
                [ConvexPolyhedron.box(*SHELF, "shelves/7")], closed=True)
    assert any(t.order for t in result.tours)
    # min_obstacles_stamp newer than any obstacles: STALE_OBSTACLES after obstacles_wait
    status, result = fleet(ros, goals=GOALS, robot_starts=starts, min_obstacles_stamp=Time(sec=10**6))
    assert result.error_code == R.STALE_OBSTACLES and "obstacles_wait (0.3 s)" in result.error_msg
    # one plan at a time across plan_tour, compute_tour and compute_fleet_tour: rejected at goal time
    from pathcoord_ros.core.coordinator import fleet as core_fleet

    entered, release = threading.Event(), threading.Event()
    real = core_fleet.plan_fleet

    def gated(*args, **kwargs):
        entered.set()
        assert release.wait(30), "the test never released the plan"
        return real(*args, **kwargs)

    monkeypatch.setattr("pathcoord_ros.ros.fleet_requests.plan_fleet", gated)
    handle = ros.api.send_fleet_goal(goals=GOALS, robot_starts=starts)
    assert handle.accepted
    assert entered.wait(30)
    assert not ros.api.send_fleet_goal(goals=GOALS, robot_starts=starts).accepted
    assert not ros.send_goal(goals=GOALS).accepted
    assert ros.plan_tour(goals=GOALS).error_code == R.BUSY
    release.set()
    status, result = ros.api.goal_result(handle)
    assert result.error_code == R.NONE, result.error_msg


def test_preempt_true_a_fleet_goal_replaces_a_running_compute_tour(ros_factory, monkeypatch):
    scene = load_scene(REPO / "data" / "scenes" / "dense_shelves.yaml")
    held = HeldLegs(monkeypatch)  # the compute_tour plan stays in its legs stage until it is stopped
    ros = ros_factory(preempt=True)
    with_obstacles(ros, scene)
    feedback: list = []
    first = ros.compute_tour(feedback, goals=scene.goals)
    wait_for(lambda: any(f.stage == "legs" for f in feedback), "the compute_tour goal's legs stage")
    wait_for(held.entered.is_set, "the compute_tour plan held in its legs stage")
    status, result = fleet(ros, goals=[[60.0, 60.0, 60.0], [61.0, 61.0, 61.0], [62.0, 60.0, 60.0]],
                           robot_starts=[[59.0, 59.0, 59.0], [63.0, 63.0, 63.0]])  # accepted: it preempts
    status1, res1 = ros.action_result(first)
    assert status1 == GoalStatus.STATUS_CANCELED and res1.error_code == R.CANCELED, res1.error_msg
    assert "preempted by a new compute_fleet_tour goal" in res1.error_msg, res1.error_msg
    assert status == GoalStatus.STATUS_SUCCEEDED and result.error_code == R.NONE, result.error_msg
    time.sleep(0.2)
    assert ros.tours == [] and not ros.node.is_planning()  # the preempted plan published nothing


def test_a_fleet_path_failing_the_fcl_check_is_a_planner_bug_saved_with_its_robots(ros_factory, monkeypatch,
                                                                                   tmp_path):
    from pathcoord_ros.core.coordinator import fleet as core_fleet
    from pathcoord_ros.core.coordinator.verify import Verifier, Violation

    class FlagFirstRobot(Verifier):
        """A verifier that reports one violation on the first robot path it checks (a simulated bug)."""

        def verify_paths(self, paths):  # type: ignore[override]
            bug = [Violation(k, 0, "shelves/7", 0.1, -0.1, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)) for k in list(paths)[:1]]
            return list(super().verify_paths(paths)) + bug

    folder = tmp_path / "failures"
    ros = ros_factory(failure_dir=str(folder))
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    markers = ros.latched(MarkerArray, "fleet_markers")
    starts = [[-1.0, -1.0, 0.0], [8.0, 3.0, 0.0]]
    monkeypatch.setattr(core_fleet, "Verifier", FlagFirstRobot)
    status, result = fleet(ros, goals=GOALS, robot_starts=starts, robot_names=["a", "b"], objective="total")
    assert result.error_code == R.PLANNER_BUG and result.error_msg.startswith("planner bug"), result.error_msg
    assert re.search(r"path [ab] segment 0", result.error_msg) and "scene saved in" in result.error_msg
    assert list(result.tours) == []
    wait_for(lambda: markers, "the cleared fleet_markers")
    assert [m.action for m in markers[-1].markers] == [Marker.DELETEALL]  # nothing of the failed plan shown
    (saved,) = sorted(folder.glob("compute_fleet_tour_*.yaml"))
    s = load_scene(saved)
    assert np.array_equal(s.goals, GOALS) and s.start is None and s.obstacle_names == ["shelves/7"]
    assert s.fleet.names == ["a", "b"] and s.fleet.starts.tolist() == starts
    assert (s.fleet.objective, s.fleet.return_to_start) == ("total", True)


def test_lifecycle_node_serves_fleets_when_active(ros_factory):
    from lifecycle_msgs.msg import Transition

    from pathcoord_ros.ros.lifecycle import LifecyclePathCoordinator

    ros = ros_factory(node=False)
    ros.start_node(node_class=LifecyclePathCoordinator, wait=False)
    assert ros.api.change_state(Transition.TRANSITION_CONFIGURE)
    ros.wait_services()
    ros.obstacles(box_marker("shelves", 7, *SHELF), expect=["shelves/7"])
    starts = [[-1.0, -1.0, 0.0], [8.0, 3.0, 0.0]]
    assert not ros.api.send_fleet_goal(goals=GOALS, robot_starts=starts).accepted  # inactive: rejected
    assert ros.api.change_state(Transition.TRANSITION_ACTIVATE)
    status, result = fleet(ros, goals=GOALS, robot_starts=starts, robot_names=["a", "b"])
    assert result.error_code == R.NONE, result.error_msg
    # the robots' publishers, made during the plan, publish on an active lifecycle node
    paths = {n: ros.latched(Path, f"fleet/{n}/tour") for n in ("a", "b")}
    wait_for(lambda: all(paths.values()), "the lifecycle node's latched fleet paths")
    for t in result.tours:
        assert len(paths[t.robot][-1].poses) == len(t.path.poses)

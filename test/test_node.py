"""In-process tests of the path_coordinator node: topics, services, parameters, QoS.

Each test gets its own rclpy Context on a private ROS domain (test/node_harness.py).
"""

from __future__ import annotations

import json
import math
import threading
from typing import Any

import numpy as np
import pytest
import rclpy
import yaml
from common import REPO
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from node_harness import DOMAIN, FRAME, TIMEOUT, NodeHarness, box_marker, tour_request, wait_for
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.base.errors import ParameterError
from pathcoord_ros.core.base.params import PARAM_SPECS
from pathcoord_ros.core.coordinator import planner
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.world import World
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.node import ALREADY_RUNNING, PathCoordinator
from pathcoord_ros.ros.tour_answer import seconds

ROOT = REPO
PARAMS_FILE = ROOT / "config" / "path_coordinator.yaml"

# The test scene: two boxes ('shelves/7' blocks goal 0 -> goal 1), four goals, a start.
BOXES = {("shelves", 7): ([2.0, -1.0, -1.0], [3.0, 1.0, 1.0]),
         ("shelves", 8): ([5.0, 1.0, -1.0], [6.0, 3.0, 1.0])}
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2]])
START = np.array([-1.0, -1.0, 0.0])


def scene_markers() -> MarkerArray:
    return MarkerArray(markers=[box_marker(ns, i, lo, hi) for (ns, i), (lo, hi) in BOXES.items()])


def scene_world() -> World:
    return World([ConvexPolyhedron.box(lo, hi, f"{ns}/{i}") for (ns, i), (lo, hi) in BOXES.items()])


def publish_scene(ros: NodeHarness, goals: np.ndarray = GOALS, start: np.ndarray | None = START,
                  markers: MarkerArray | None = None) -> None:
    """Publish obstacles, goals and (optionally) the start; wait until the node holds them."""
    node = ros.node
    assert node is not None
    ros.publish(ros.obstacles_pub, markers if markers is not None else scene_markers())
    ros.publish(ros.goals_pub, conv.goals_to_pose_array(goals, FRAME))
    if start is not None:
        ros.publish(ros.start_pub, conv.point_to_pose_stamped(start, FRAME))
    n_obs = len(BOXES) if markers is None else None
    wait_for(lambda: node.inputs()["goals"] == len(goals)
             and (n_obs is None or len(node.inputs()["obstacles"]) == n_obs)
             and (start is None or node.inputs()["start"] is not None), "the node to take in the scene")


@pytest.fixture
def ros(ros_factory) -> NodeHarness:
    """A harness whose node the test starts itself (``ros.start_node(...)``)."""
    return ros_factory(node=False)


def check_tour(points: np.ndarray, goals: np.ndarray, start: np.ndarray | None) -> None:
    """Closed, through every goal (and the start), cutting no obstacle."""
    assert len(points) >= len(goals) + 1
    assert np.allclose(points[0], points[-1]), "the tour is not closed"
    for i, g in enumerate(goals):
        assert np.linalg.norm(points - g, axis=1).min() < 1e-9, f"goal {i} is not on the tour"
    if start is not None:
        assert np.allclose(points[0], start), "the tour does not begin at the start"
    blocked = scene_world().segments_blocked(points[:-1], points[1:])
    assert not blocked.any(), f"tour segments {np.flatnonzero(blocked).tolist()} cut an obstacle"


# ---------------------------------------------------------------------------- tests
def test_round_trip_latched_tour(ros):
    ros.start_node()
    publish_scene(ros)
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.NONE, resp.error_msg
    answer = json.loads(resp.details_json)
    for key in ("timing", "tsp", "pairwise", "verified", "goals", "obstacles"):
        assert key in answer, key
    assert sorted(resp.order) == list(range(len(GOALS)))
    assert answer["goals"] == len(GOALS) and answer["obstacles"] == len(BOXES)
    assert answer["verified"] is True and answer["open"] is False
    assert seconds(resp.planning_time) > 0 and not resp.budget_hit
    assert len(resp.leg_lengths) == len(GOALS) + 1  # from the start, through every goal, back
    assert math.isclose(sum(resp.leg_lengths), resp.length, rel_tol=1e-9)

    # Subscribers created only now still get the tour: it is latched.
    paths, markers = ros.latched(Path, "tour"), ros.latched(MarkerArray, "tour_markers")
    wait_for(lambda: paths and markers, "the latched tour and tour_markers")
    path = paths[0]
    assert path.header.frame_id == FRAME
    pts = conv.path_to_points(path)
    check_tour(pts, GOALS, START)
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    assert math.isclose(length, resp.length, rel_tol=1e-9)
    assert np.allclose(conv.path_to_points(resp.tour), pts)  # the answer's tour is the published one
    # Goal 0 -> goal 1 is blocked by 'shelves/7', so the tour is longer than straight legs
    # could ever make it only if it bends: some pose lies on that box's edges.
    assert len(pts) > len(GOALS) + 1
    # Each pose faces the next one.
    for a, b, ps in zip(pts[:-1], pts[1:], path.poses[:-1]):
        if np.linalg.norm(b - a) > 1e-9:
            R = conv.quaternion_to_matrix(ps.pose.orientation)
            assert np.allclose(R[:, 0], (b - a) / np.linalg.norm(b - a), atol=1e-9)
    ms = markers[0].markers
    assert ms[0].action == Marker.DELETEALL
    assert {m.ns for m in ms[1:]} >= {"tour", "goals", "labels", "obstacles"}


def test_every_plan_hands_its_freed_heap_back(ros):
    """After each plan, answered or failed, the node's heap trimmer runs (ros/heap.py):
    the soak's RSS creep was freed memory kept by glibc, not live memory."""
    node = ros.start_node()
    if not node.heap.available:
        pytest.skip("not glibc: nothing to trim")
    publish_scene(ros)
    for k in range(2):
        before = node.heap.trims
        resp = ros.plan_tour() if k == 0 else ros.plan_tour(goals=[[float("nan"), 0.0, 0.0]])
        assert (resp.error_code == PlanTour.Response.NONE) == (k == 0), resp.error_msg
        wait_for(lambda b=before: node.heap.trims > b, f"a heap trim after plan {k}")


def test_plan_path(ros):
    ros.start_node()
    ros.publish(ros.obstacles_pub, scene_markers())
    wait_for(lambda: len(ros.node.inputs()["obstacles"]) == 2, "the obstacles")
    req = GetPlan.Request()
    req.start = conv.point_to_pose_stamped([0.0, 0.0, 0.0], FRAME)
    req.goal = conv.point_to_pose_stamped([4.0, 0.0, 0.0], "/" + FRAME)  # tf2: "/map" is "map"
    req.goal.pose.orientation.z, req.goal.pose.orientation.w = 2.0, 0.0  # 180 deg yaw, not normalised
    plan = ros.call(ros.path_cli, req, "plan_path").plan
    pts = conv.path_to_points(plan)
    assert plan.header.frame_id == FRAME and len(pts) >= 3
    o = plan.poses[-1].pose.orientation
    assert np.allclose([o.x, o.y, o.z, o.w], [0, 0, 1, 0])  # the goal's orientation, normalised
    R = conv.quaternion_to_matrix(plan.poses[0].pose.orientation)
    assert np.allclose(R[:, 0], (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0]))
    assert np.allclose(pts[0], [0, 0, 0]) and np.allclose(pts[-1], [4, 0, 0])
    assert not scene_world().segments_blocked(pts[:-1], pts[1:]).any()
    # Around the 2 x 2 x 2 box from 2 m before it to 1 m after: sqrt(2^2+1^2) + sqrt(1^2+1^2) + 1.
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    assert length > 4.0 and length <= math.sqrt(5) + math.sqrt(2) + 1.0 + 1e-6
    # A frame mismatch gives an empty plan, and so does an empty frame (never taken as the node's).
    req.goal.header.frame_id = "odom"
    assert ros.call(ros.path_cli, req, "plan_path").plan.poses == []
    req.goal.header.frame_id = ""
    assert ros.call(ros.path_cli, req, "plan_path").plan.poses == []


def test_no_goals_fails_clearly_then_a_good_request_works(ros):
    ros.start_node()
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.NO_GOALS and resp.error_msg.startswith("no goals"), resp.error_msg
    assert "/goals" in resp.error_msg and "PoseArray" in resp.error_msg
    publish_scene(ros, start=None)
    resp = ros.plan_tour()
    assert resp.error_code == 0, resp.error_msg
    assert json.loads(resp.details_json)["goals"] == len(GOALS)


def test_goal_inside_obstacle_fails_and_publishes_no_tour(ros):
    ros.start_node()
    paths = ros.latched(Path, "tour")
    bad = np.vstack([GOALS, [[2.5, 0.0, 0.0]]])  # inside 'shelves/7'
    publish_scene(ros, goals=bad, start=None)
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.GOAL_IN_OBSTACLE
    assert "goal 4" in resp.error_msg and "shelves/7" in resp.error_msg, resp.error_msg
    # The node stays ready; the failed plan published only an empty Path (clearing the
    # latched tour), the good plan the only tour (one publisher's messages arrive in order).
    publish_scene(ros, start=None)
    assert ros.plan_tour().error_code == 0
    wait_for(lambda: len(paths) == 2, "the empty Path and the tour")
    assert paths[0].poses == []
    check_tour(conv.path_to_points(paths[1]), GOALS, None)


def test_second_plan_tour_is_refused_while_one_runs(ros, monkeypatch):
    entered, release = threading.Event(), threading.Event()
    real = planner.plan_request

    def slow_plan(*args: Any, **kwargs: Any) -> Any:
        entered.set()
        assert release.wait(TIMEOUT), "the test never released the plan"
        return real(*args, **kwargs)

    monkeypatch.setattr(planner, "plan_request", slow_plan)
    ros.start_node()
    publish_scene(ros)
    first = ros.tour_cli.call_async(tour_request())
    try:
        wait_for(entered.is_set, "the first plan to start")
        assert ros.node.is_planning()
        second = ros.plan_tour()  # answered while the first is still running
        assert not first.done()
        assert second.error_code == PlanTour.Response.BUSY and second.error_msg == ALREADY_RUNNING
        # Inputs are taken in while planning (they count for the next plan).
        more = np.vstack([GOALS, [[9.0, 0.0, 0.0]]])
        ros.goals_pub.publish(conv.goals_to_pose_array(more, FRAME))
        wait_for(lambda: ros.node.inputs()["goals"] == len(more), "the new goals during planning")
        assert not first.done()
    finally:
        release.set()
    wait_for(first.done, "the first plan")
    assert first.result().error_code == 0, first.result().error_msg
    assert json.loads(first.result().details_json)["goals"] == len(GOALS)  # planned its snapshot
    resp = ros.plan_tour()
    assert resp.error_code == 0 and json.loads(resp.details_json)["goals"] == len(GOALS) + 1


def test_delete_and_deleteall_take_effect(ros):
    ros.start_node()
    node = ros.node
    extra = box_marker("crates", 1, [10, 10, 10], [11, 11, 11])
    ros.publish(ros.obstacles_pub, MarkerArray(markers=[*scene_markers().markers, extra]))
    wait_for(lambda: node.inputs()["obstacles"] == ["crates/1", "shelves/7", "shelves/8"], "three obstacles")
    ros.obstacles_pub.publish(MarkerArray(markers=[Marker(ns="shelves", id=7, action=Marker.DELETE)]))
    wait_for(lambda: node.inputs()["obstacles"] == ["crates/1", "shelves/8"], "DELETE of shelves/7")
    # With shelves/7 gone, goal 0 -> goal 1 is a straight line.
    req = GetPlan.Request()
    req.start = conv.point_to_pose_stamped(GOALS[0], FRAME)
    req.goal = conv.point_to_pose_stamped(GOALS[1], FRAME)
    assert np.allclose(conv.path_to_points(ros.call(ros.path_cli, req, "plan_path").plan), GOALS[:2])
    ros.obstacles_pub.publish(MarkerArray(markers=[Marker(ns="shelves", action=Marker.DELETEALL)]))
    wait_for(lambda: node.inputs()["obstacles"] == ["crates/1"], "DELETEALL of namespace shelves")
    ros.obstacles_pub.publish(MarkerArray(markers=[Marker(action=Marker.DELETEALL)]))
    wait_for(lambda: node.inputs()["obstacles"] == [], "DELETEALL")


def test_bad_marker_dropped_rest_kept(ros):
    ros.start_node()
    bad_frame = box_marker("bad", 1, [0, 0, 0], [1, 1, 1], frame="odom")
    arrow = box_marker("bad", 2, [0, 0, 0], [1, 1, 1])
    arrow.type = Marker.ARROW
    flat = box_marker("bad", 3, [0, 0, 0], [1, 1, 1])
    flat.scale.z = 0.0
    msg = MarkerArray(markers=[bad_frame, *scene_markers().markers, arrow, flat])
    ros.publish(ros.obstacles_pub, msg)
    wait_for(lambda: ros.node.inputs()["obstacles"] == ["shelves/7", "shelves/8"], "the two good markers")


def test_parameters_validated_at_run_time(ros):
    node = ros.start_node()
    d = node.describe_parameter("mga.population")
    assert d.description and d.integer_range[0].from_value == 2 and not d.read_only
    assert node.describe_parameter("mga.crossover_probability").floating_point_range[0].to_value == 1.0
    refused = ros.set_params(Parameter("mga.population", value=1),
                             Parameter("mga.crossover_probability", value=1.5),
                             Parameter("tsp.solver", value="simulated_annealing"),
                             Parameter("hopfield.A", value=50),  # an integer for a double
                             Parameter("frame_id", value=""))
    for r in refused:
        assert not r.successful and r.reason
    assert "tsp.solver" in refused[2].reason
    assert node.current_params()["mga.population"] == 20  # unchanged
    (ok,) = ros.set_params(Parameter("mga.population", value=30))
    assert ok.successful and node.current_params()["mga.population"] == 30


def test_time_budget_exceeded_fails_and_node_stays_ready(ros):
    ros.start_node(planning__time_budget=1e-9)
    publish_scene(ros)
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.TIMEOUT and "time budget exceeded" in resp.error_msg, resp.error_msg
    (ok,) = ros.set_params(Parameter("planning.time_budget", value=30.0))
    assert ok.successful
    resp = ros.plan_tour()
    assert resp.error_code == 0, resp.error_msg


def test_frame_id_is_read_only_and_goals_in_another_frame_without_tf_are_tf_errors(ros):
    ros.start_node(frame_id="odom")
    assert ros.node.describe_parameter("frame_id").read_only
    (refused,) = ros.set_params(Parameter("frame_id", value="map"))
    assert not refused.successful and "read-only" in refused.reason.lower()
    # Goals in another frame, with no tf2 to transform them: refused on arrival, and the
    # next plan over the topic's goals says TF_ERROR naming the frame.
    ros.goals(GOALS, frame="map")
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.TF_ERROR, resp.error_msg
    assert "'map'" in resp.error_msg and "odom" in resp.error_msg and "tf2_ros" in resp.error_msg, resp.error_msg
    # ... and in a request too.
    resp = ros.plan_tour(goals=GOALS, frame="map")
    assert resp.error_code == PlanTour.Response.TF_ERROR and "'map'" in resp.error_msg, resp.error_msg
    # An empty frame is no frame at all: INVALID_GOAL.
    resp = ros.plan_tour(goals=GOALS, frame="")
    assert resp.error_code == PlanTour.Response.INVALID_GOAL and "empty" in resp.error_msg, resp.error_msg


def test_obstacles_latched_before_node_start_and_volatile_option(ros, ros_factory):
    # Published before the node exists: a transient-local subscription still gets it.
    ros.obstacles_pub.publish(scene_markers())
    node = ros.start_node()
    assert node.obstacles_subscription.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    wait_for(lambda: len(node.inputs()["obstacles"]) == 2, "the latched obstacles")
    # The QoS parameter is fixed at start-up (read-only, as in Nav2).
    (refused,) = ros.set_params(Parameter("obstacles_transient_local", value=False))
    assert not refused.successful
    # obstacles_transient_local false: a volatile subscription, which a volatile publisher matches.
    ros.close_node()
    r2 = ros_factory(obstacles_transient_local=False)
    node = r2.node
    assert node.obstacles_subscription.qos_profile.durability == DurabilityPolicy.VOLATILE
    volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    pub = r2.client.create_publisher(MarkerArray, "obstacles", volatile)
    r2.publish_until(pub, MarkerArray(markers=[box_marker("v", 0, [20, 20, 20], [21, 21, 21])]),
                     lambda: "v/0" in node.inputs()["obstacles"], "the marker from a volatile publisher")


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_params_file_holds_every_parameter_with_its_default():
    data = yaml.safe_load(PARAMS_FILE.read_text())
    values = _flatten(data["/**/path_coordinator"]["ros__parameters"])
    assert set(values) == {s.name for s in PARAM_SPECS}
    for s in PARAM_SPECS:
        assert type(values[s.name]) is s.type, f"{s.name}: {values[s.name]!r} is not {s.type.__name__}"
        assert values[s.name] == s.default, s.name


def test_node_reads_the_params_file(tmp_path):
    changed = yaml.safe_load(PARAMS_FILE.read_text())
    changed["/**/path_coordinator"]["ros__parameters"]["mga"]["population"] = 33
    changed["/**/path_coordinator"]["ros__parameters"]["hopfield"]["u0"] = 0.05
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump(changed))
    bad = yaml.safe_load(PARAMS_FILE.read_text())
    bad["/**/path_coordinator"]["ros__parameters"]["mga"]["crossover_probability"] = 2.0
    fb = tmp_path / "bad.yaml"
    fb.write_text(yaml.safe_dump(bad))
    for path, expect in [(PARAMS_FILE, {"mga.population": 20, "hopfield.u0": 0.02}),
                         (f, {"mga.population": 33, "hopfield.u0": 0.05}), (fb, None)]:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN, args=["--ros-args", "--params-file", str(path)])
        try:
            if expect is None:
                with pytest.raises(ParameterError, match="crossover_probability"):
                    PathCoordinator(context=ctx)
                continue
            node = PathCoordinator(context=ctx)
            params = node.current_params()
            for k, v in expect.items():
                assert params[k] == v
            node.destroy_node()
        finally:
            ctx.try_shutdown()


def test_mesh_resource_arch_goal_under_it_tour_through_it(ros, tmp_path):
    # One MESH_RESOURCE marker: the arch as ONE closed surface (decomposed by CoACD); a
    # goal beneath the lintel is accepted and the tour runs through the arch.
    mesh = ROOT / "test" / "data" / "meshes" / "arch_clean.stl"
    ros.start_node(mesh__cache_dir=str(tmp_path))
    node = ros.node
    m = Marker(ns="arches", id=0, type=Marker.MESH_RESOURCE, action=Marker.ADD)
    m.header.frame_id = FRAME
    m.mesh_resource = mesh.as_uri()
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    goals = np.array([[0.0, -3.0, 1.0], [0.0, 0.0, 1.0], [0.0, 3.0, 1.2]])
    publish_scene(ros, goals=goals, start=None, markers=MarkerArray(markers=[m]))
    wait_for(lambda: node.inputs()["obstacles"] == ["arches/0"], "the arch")
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.NONE, resp.error_msg
    answer = json.loads(resp.details_json)
    assert answer["obstacles"] == 1 and answer["verified"] is True
    # straight through the arch and back: 2 x (3 + |(0, 3, 0.2)|); over the lintel (or
    # around the hull) is far longer
    through = 2 * (3.0 + math.hypot(3.0, 0.2))
    assert resp.length <= through * (1 + 1e-6)
    paths, markers = ros.latched(Path, "tour"), ros.latched(MarkerArray, "tour_markers")
    wait_for(lambda: paths and markers, "the latched tour and tour_markers")
    pieces = [k for k in markers[0].markers if k.ns == "obstacles"]
    assert len(pieces) > 1 and {k.text for k in pieces} == {"arches/0"}      # the pieces are shown
    # the tour touches nothing of the original mesh
    ver = planner.Verifier([], meshes=node.snapshot().meshes)
    assert ver.verify_path(conv.path_to_points(paths[0])) == []
    # DELETE of the marker removes every piece
    ros.obstacles_pub.publish(MarkerArray(markers=[Marker(ns="arches", id=0, action=Marker.DELETE)]))
    wait_for(lambda: node.inputs()["obstacles"] == [], "DELETE of the arch")
    assert node.snapshot().obstacles == [] and node.snapshot().meshes == {}
def test_second_plan_reuses_legs_after_one_obstacle_marker_moves(ros):
    """Issue 13: the node keeps its last plan's legs; after one obstacle marker moves, the
    answer says how many legs were reused and planned, and the tour is a from-scratch plan's."""
    node = ros.start_node()
    publish_scene(ros)
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.NONE, resp.error_msg
    first = json.loads(resp.details_json)
    blocked_legs = first["pairwise"]["pairs"] - first["pairwise"]["straight"]
    assert first["legs_reused"] == 0 and first["legs_planned"] == blocked_legs > 0
    lo, hi = BOXES[("shelves", 8)]
    moved_lo, moved_hi = [lo[0], lo[1] + 0.5, lo[2]], [hi[0], hi[1] + 0.5, hi[2]]
    ros.publish(ros.obstacles_pub, MarkerArray(markers=[box_marker("shelves", 8, moved_lo, moved_hi)]))
    wait_for(lambda: np.allclose(node.snapshot().obstacles[1].bounds, [moved_lo, moved_hi]),
             "the node to take in the moved obstacle")
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.NONE, resp.error_msg
    second = json.loads(resp.details_json)
    assert second["legs_reused"] > 0 and second["legs_planned"] > 0
    pw = second["pairwise"]
    assert second["legs_reused"] + second["legs_planned"] == pw["pairs"] - pw["straight"]
    assert second["pairwise"]["cache"]["added"] == 1 and second["pairwise"]["cache"]["removed"] == 1
    points = first["goals"] + (first["start"] is not None)   # the tour's points: goals and start
    assert second["tsp"]["warm_start"] == {"previous_points": points, "inserted": 0}
    assert "warm_start" not in first["tsp"]                  # the first plan searched afresh
    snap = node.snapshot()
    scratch = planner.plan_request(snap.obstacles, snap.goals, snap.start, snap.params)
    assert list(resp.order) == scratch.order
    assert math.isclose(resp.length, scratch.tour_length, rel_tol=1e-9)

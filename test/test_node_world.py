"""The node plans in the world the caller meant (issue 20, points 1, 2 and 6), in-process.

- ``min_obstacles_stamp``: a plan waits (``obstacles_wait``) for an obstacles message that
  new, uses it when it comes, answers STALE_OBSTACLES when it does not; zero: no wait;
  the answer says the stamp it used.
- No obstacle silently left out: while a marker of the set is rejected the plans fail
  with OBSTACLE_REJECTED naming ``ns/id``, until it is replaced or deleted.
- Other frames through tf2 (a fake transform buffer injected into the node, since tf2 has
  no wheels): markers, goals, start and plan_path poses transformed; no transform: TF_ERROR
  (goals, start) or a rejected marker, taken in once its transform exists.
- The node's clock (``use_sim_time``) for marker lifetimes and ``start_timeout``.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from node_harness import FRAME, box_marker, tour_request, wait_for
from rclpy.clock import ClockType
from rclpy.parameter import Parameter
from rclpy.time import Time as RosTime
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.world import World
from pathcoord_ros.ros import conversions as conv

R = PlanTour.Response
SHELF = ([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])  # blocks goal 0 -> goal 1
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0]])


def stamp(sec: int, nanosec: int = 0) -> Time:
    return Time(sec=sec, nanosec=nanosec)


def stamped(m: Marker, t: Time) -> Marker:
    m.header.stamp = t
    return m


def tour_points(resp: Any) -> np.ndarray:
    return conv.path_to_points(resp.tour)


def cuts(points: np.ndarray, lo: Any, hi: Any) -> bool:
    """True if the polyline ``points`` passes through the box ``lo``..``hi``."""
    return bool(World([ConvexPolyhedron.box(lo, hi, "b")]).segments_blocked(points[:-1], points[1:]).any())


# ---------------------------------------------------------------------------- point 1: stamps
def test_a_stale_world_waits_then_answers_stale_obstacles(ros_factory):
    ros = ros_factory(obstacles_wait=0.5)
    ros.obstacles(stamped(box_marker("shelves", 7, *SHELF), stamp(100)), expect=["shelves/7"])
    t0 = time.monotonic()
    resp = ros.plan_tour(goals=GOALS, min_obstacles_stamp=stamp(100, 1))  # one nanosecond newer
    waited = time.monotonic() - t0
    assert resp.error_code == R.STALE_OBSTACLES, resp.error_msg
    assert "100.000000000" in resp.error_msg and "100.000000001" in resp.error_msg, resp.error_msg
    assert "obstacles_wait (0.5 s)" in resp.error_msg, resp.error_msg
    assert waited >= 0.5, waited  # it did wait
    # at or before the held stamp: planned at once, and the answer says which stamp it used
    for want in (stamp(100), stamp(99, 999_999_999)):
        resp = ros.plan_tour(goals=GOALS, min_obstacles_stamp=want)
        assert resp.error_code == R.NONE, resp.error_msg
        assert (resp.obstacles_stamp.sec, resp.obstacles_stamp.nanosec) == (100, 0)
    # zero: today's behaviour, the obstacles held now
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.NONE and resp.obstacles_stamp.sec == 100, resp.error_msg


def test_a_fresh_set_arriving_within_obstacles_wait_is_used(ros_factory):
    ros = ros_factory(obstacles_wait=20.0)
    ros.obstacles(stamped(box_marker("crates", 1, [10, 10, 10], [11, 11, 11]), stamp(5)), expect=["crates/1"])
    fut = ros.tour_cli.call_async(tour_request(goals=GOALS, min_obstacles_stamp=stamp(7)))
    wait_for(ros.node.is_planning, "the request to wait for its obstacles")
    time.sleep(0.3)
    assert not fut.done(), fut.result() if fut.done() else None
    # The world the caller meant: the shelf (stamp 7, newest of its message's markers).
    ros.obstacles(stamped(box_marker("crates", 1, action=Marker.DELETE, lo=None, hi=None), stamp(6)),
                  stamped(box_marker("shelves", 7, *SHELF), stamp(7)))
    wait_for(fut.done, "the answer")
    resp = fut.result()
    assert resp.error_code == R.NONE, resp.error_msg
    assert (resp.obstacles_stamp.sec, resp.obstacles_stamp.nanosec) == (7, 0)
    assert json.loads(resp.details_json)["obstacles"] == 1
    assert not cuts(tour_points(resp), *SHELF)  # planned around the new shelf


def test_a_goal_waiting_for_its_obstacles_can_be_canceled(ros_factory):
    ros = ros_factory(obstacles_wait=60.0)
    handle = ros.compute_tour(goals=GOALS, min_obstacles_stamp=stamp(2_000_000_000))
    wait_for(ros.node.is_planning, "the goal to wait")
    t0 = time.monotonic()
    ros.api.cancel(handle)
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_CANCELED and result.error_code == R.CANCELED, result.error_msg
    print(f"a waiting goal canceled after {time.monotonic() - t0:.3f} s")
    assert not ros.node.is_planning()


def test_a_bad_min_obstacles_stamp_is_an_invalid_request(ros_factory):
    ros = ros_factory()
    resp = ros.plan_tour(goals=GOALS, min_obstacles_stamp=stamp(-5))
    assert resp.error_code == R.INVALID_REQUEST and "min_obstacles_stamp" in resp.error_msg, resp.error_msg


# ---------------------------------------------------------------------------- point 2: rejected markers
def test_a_rejected_marker_fails_plans_until_replaced_or_deleted(ros_factory):
    ros = ros_factory()
    arrow = box_marker("lab", 3, [6, 6, 6], [7, 7, 7])
    arrow.type = Marker.ARROW
    odom = box_marker("lab", 4, *SHELF, frame="odom")  # no tf2 here: no transform to be had
    ros.obstacles(box_marker("lab", 1, [10, 10, 10], [11, 11, 11]), arrow, odom)
    wait_for(lambda: ros.node.inputs()["rejected"] == ["lab/3", "lab/4"], "the two rejections")
    assert ros.node.inputs()["obstacles"] == ["lab/1"]
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.OBSTACLE_REJECTED, resp.error_msg
    assert "'lab/3'" in resp.error_msg and "ARROW" in resp.error_msg, resp.error_msg
    assert "'lab/4'" in resp.error_msg and "'odom'" in resp.error_msg, resp.error_msg
    status, res = ros.action_result(ros.compute_tour(goals=GOALS))
    assert status == GoalStatus.STATUS_ABORTED and res.error_code == R.OBSTACLE_REJECTED
    assert ros.plan_path([0, 0, 0], [4, 0, 0]).poses == []  # plan_path does not ignore it either
    # lab/4 replaced by a good marker (the shelf, in the node's frame): lab/3 still rejected
    ros.obstacles(box_marker("lab", 4, *SHELF))
    wait_for(lambda: ros.node.inputs()["rejected"] == ["lab/3"], "lab/4 replaced")
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.OBSTACLE_REJECTED and "lab/4" not in resp.error_msg, resp.error_msg
    # lab/3 deleted: the plan runs, around the shelf it was sent
    ros.obstacles(box_marker("lab", 3, None, None, action=Marker.DELETE), expect=["lab/1", "lab/4"])
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.NONE, resp.error_msg
    assert not cuts(tour_points(resp), *SHELF)


def test_a_good_obstacle_replaced_by_a_bad_marker_is_not_kept_and_deleteall_clears(ros_factory):
    ros = ros_factory()
    ros.obstacles(box_marker("lab", 4, *SHELF), expect=["lab/4"])
    bad = box_marker("lab", 4, *SHELF)
    bad.scale.x = -1.0
    ros.obstacles(bad)
    wait_for(lambda: ros.node.inputs()["rejected"] == ["lab/4"], "the rejection")
    assert ros.node.inputs()["obstacles"] == []  # the caller replaced it: the old one is gone too
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.OBSTACLE_REJECTED and "scale" in resp.error_msg, resp.error_msg
    ros.obstacles(box_marker("other", 1, None, None, action=Marker.DELETEALL))  # another namespace
    time.sleep(0.2)
    assert ros.node.inputs()["rejected"] == ["lab/4"]
    ros.obstacles(box_marker("lab", 0, None, None, action=Marker.DELETEALL))
    wait_for(lambda: ros.node.inputs()["rejected"] == [], "DELETEALL of lab")
    assert ros.plan_tour(goals=GOALS).error_code == R.NONE


def test_a_rejected_marker_expires_with_its_lifetime(ros_factory):
    ros = ros_factory()
    arrow = box_marker("lab", 3, [6, 6, 6], [7, 7, 7])
    arrow.type = Marker.ARROW
    arrow.lifetime.sec = 1
    ros.obstacles(arrow)
    wait_for(lambda: ros.node.inputs()["rejected"] == ["lab/3"], "the rejection")
    wait_for(lambda: ros.node.inputs()["rejected"] == [], "the rejected marker to expire", timeout=10.0)
    assert ros.plan_tour(goals=GOALS).error_code == R.NONE


# ---------------------------------------------------------------------------- point 2: tf2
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


#: odom -> map: a quarter turn about z, then 10 m along x (p_map = Rz(90) p_odom + (10, 0, 0)).
QZ90 = [0.0, 0.0, float(np.sin(np.pi / 4)), float(np.cos(np.pi / 4))]
SHIFT = [10.0, 0.0, 0.0]


def odom_to_map(p: Any) -> np.ndarray:
    x, y, z = np.asarray(p, float).reshape(-1, 3).T
    return np.column_stack([10.0 - y, x, z])


def test_markers_goals_start_and_plan_path_in_another_frame_are_transformed(ros_factory):
    tf = FakeTfBuffer()
    tf.set("map", "odom", QZ90, SHIFT)
    ros = ros_factory(node=False)
    ros.start_node(tf_buffer=tf)
    lo, hi = np.array([-1.0, 6.0, -1.0]), np.array([1.0, 7.0, 1.0])  # in odom
    ros.obstacles(box_marker("odom_box", 1, lo, hi, frame="odom"), expect=["odom_box/1"])
    (shelf,) = ros.node.snapshot().obstacles
    corners = odom_to_map(np.array(np.meshgrid(*zip(lo, hi))).T.reshape(-1, 3))
    assert np.allclose(shelf.bounds, [corners.min(axis=0), corners.max(axis=0)])  # x 3..4, y -1..1
    goals_odom = np.array([[0.0, 10.0, 0.0], [0.0, 4.0, 0.0], [2.0, 4.0, 0.0]])  # (0,0,0), (6,0,0), (6,2,0) in map
    goals_map = odom_to_map(goals_odom)
    resp = ros.plan_tour(goals=goals_odom, start=[-1.0, 11.0, 0.0], frame="odom")
    assert resp.error_code == R.NONE, resp.error_msg
    pts = tour_points(resp)
    assert resp.tour.header.frame_id == FRAME and np.allclose(pts[0], odom_to_map([-1.0, 11.0, 0.0])[0])
    for g in goals_map:
        assert np.linalg.norm(pts - g, axis=1).min() < 1e-9
    assert not cuts(pts, *shelf.bounds) and cuts(goals_map[:2], *shelf.bounds)  # it went around
    # the start and the goals topics too
    ros.publish_until(ros.start_pub, conv.point_to_pose_stamped([-1.0, 11.0, 0.0], "odom"),
                      lambda: ros.node.inputs()["start"] is not None, "the start in odom")
    assert np.allclose(ros.node.inputs()["start"], odom_to_map([-1.0, 11.0, 0.0])[0])
    ros.goals(goals_odom, frame="odom", expect=goals_map)
    assert ros.plan_tour().error_code == R.NONE
    # plan_path with its poses in odom: the path in map
    req_pts = conv.path_to_points(ros.plan_path(goals_odom[0], goals_odom[1], frame="odom"))
    assert np.allclose(req_pts[[0, -1]], goals_map[:2]) and not cuts(req_pts, *shelf.bounds)


def test_no_transform_tf_error_for_goals_and_a_late_transform_takes_the_marker_in(ros_factory):
    tf = FakeTfBuffer()
    ros = ros_factory(node=False)
    ros.start_node(tf_buffer=tf)
    resp = ros.plan_tour(goals=GOALS, frame="base_link")
    assert resp.error_code == R.TF_ERROR and "'base_link'" in resp.error_msg, resp.error_msg
    resp = ros.call(ros.tour_cli, _with_start_frame(tour_request(goals=GOALS), "base_link"), "plan_tour")
    assert resp.error_code == R.TF_ERROR and "'base_link'" in resp.error_msg, resp.error_msg
    # A latched marker that came before its frame's transform: rejected (named) ...
    ros.obstacles(box_marker("cam", 2, [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], frame="base_link"))
    wait_for(lambda: ros.node.inputs()["rejected"] == ["cam/2"], "the marker without a transform")
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.OBSTACLE_REJECTED and "'cam/2'" in resp.error_msg, resp.error_msg
    assert "'base_link'" in resp.error_msg, resp.error_msg
    # ... and taken in by the next plan once the transform exists (tf often comes up later).
    tf.set("map", "base_link", [0.0, 0.0, 0.0, 1.0], [2.5, 0.0, 0.0])
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.NONE, resp.error_msg
    assert ros.node.inputs()["obstacles"] == ["cam/2"] and ros.node.inputs()["rejected"] == []
    assert not cuts(tour_points(resp), [1.5, -1.0, -1.0], [3.5, 1.0, 1.0])


def _with_start_frame(req: PlanTour.Request, frame: str) -> PlanTour.Request:
    req.use_start = True
    req.start = conv.point_to_pose_stamped([0.0, -3.0, 0.0], frame)
    return req


# ---------------------------------------------------------------------------- point 6: the node's clock
def test_sim_time_counts_marker_lifetimes_and_start_timeout(ros_factory):
    ros = ros_factory(node=False)
    ros.start_node(start_timeout=5.0)
    node = ros.node
    (ok,) = node.set_parameters([Parameter("use_sim_time", value=True)])
    assert ok.successful and node.get_clock().clock_type == ClockType.ROS_TIME
    clock_pub = ros.client.create_publisher(Clock, "/clock", 10)

    def sim(sec: int) -> None:
        ros.publish_until(clock_pub, Clock(clock=stamp(sec)),
                          lambda: node.get_clock().now() >= RosTime(seconds=sec, clock_type=ClockType.ROS_TIME),
                          f"the node's clock at {sec} s")

    sim(1000)
    pallet = box_marker("pallets", 3, [10, 10, 10], [11, 11, 11])
    pallet.lifetime.sec = 2
    ros.obstacles(pallet, expect=["pallets/3"])
    ros.start([-1.0, -1.0, 0.0])
    time.sleep(2.5)  # wall time passes; the simulated clock stands still at 1000 s
    assert node.inputs()["obstacles"] == ["pallets/3"]
    resp = ros.plan_tour(goals=GOALS)
    assert json.loads(resp.details_json)["start"] == [-1.0, -1.0, 0.0]  # not forgotten: 0 s simulated
    sim(1003)  # 3 simulated seconds: the pallet (2 s) is gone, the start (5 s) is not
    assert node.inputs()["obstacles"] == []
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.NONE and json.loads(resp.details_json)["start"] == [-1.0, -1.0, 0.0]
    sim(1006)  # past start_timeout on the simulated clock
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.NONE and json.loads(resp.details_json)["start"] is None
    assert any("start_timeout" in w for w in resp.warnings), resp.warnings


def test_an_empty_obstacles_message_is_stamped_zero_and_satisfies_no_stamp():
    assert conv.stamp_ns(conv.message_stamp(MarkerArray())) == 0
    m = MarkerArray(markers=[stamped(Marker(), stamp(3, 5)), stamped(Marker(), stamp(4)), stamped(Marker(), stamp(2))])
    assert (conv.message_stamp(m).sec, conv.message_stamp(m).nanosec) == (4, 0)

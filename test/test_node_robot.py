"""The node on a real robot stack (issue 14): one in-process test per finding, plus the
lifecycle variant. Each test says which finding it checks; all use test/node_harness.py.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import numpy as np
import pytest
import rclpy
import yaml
from builtin_interfaces.msg import Duration
from common import REPO
from geometry_msgs.msg import PoseStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import Path
from node_harness import DOMAIN, FRAME, TIMEOUT, box_marker, tour_request, wait_for
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.coordinator import planner
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.node import LATCHED_QOS, PathCoordinator

R = PlanTour.Response

PARAMS_FILE = REPO / "config" / "path_coordinator.yaml"
SHELF = ([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])  # blocks goal 0 -> goal 1
PALLET = ([3.5, 1.5, -0.5], [4.5, 2.5, 0.5])  # over goal 2
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2]])
START = np.array([-1.0, -1.0, 0.0])


def shelf() -> Marker:
    return box_marker("shelves", 7, *SHELF)


def node_lines(err: str, level: str | None = None) -> list[str]:
    """The node's log lines in captured stderr (``level``: INFO, WARN, ...)."""
    return [ln for ln in err.splitlines() if "[path_coordinator]" in ln
            and (level is None or ln.startswith(f"[{level}]"))]


# ---------------------------------------------------------------------------- finding 1
def test_failed_plan_clears_the_latched_tour(ros_factory):
    ros = ros_factory()
    ros.obstacles(shelf(), expect=["shelves/7"])
    ros.goals(GOALS)
    assert ros.plan_tour().error_code == R.NONE
    ros.obstacles(box_marker("pallets", 1, *PALLET), expect=["pallets/1", "shelves/7"])
    resp = ros.plan_tour()
    assert resp.error_code == R.GOAL_IN_OBSTACLE, resp.error_msg
    assert "goal 2" in resp.error_msg and "pallets/1" in resp.error_msg, resp.error_msg
    # A controller that joins now must not get the old tour, which cuts the pallet.
    paths, markers = ros.latched(Path, "tour"), ros.latched(MarkerArray, "tour_markers")
    wait_for(lambda: paths and markers, "the latched tour and tour_markers")
    assert paths[-1].poses == [] and paths[-1].header.frame_id == FRAME
    assert [m.action for m in markers[-1].markers] == [Marker.DELETEALL]


# ---------------------------------------------------------------------------- finding 2
def test_resent_parameters_change_nothing_and_the_qos_parameter_is_read_only(ros_factory, capfd):
    ros = ros_factory()
    node = ros.node
    sub = node.obstacles_subscription
    other_pub = ros.other.create_publisher(MarkerArray, "obstacles", LATCHED_QOS)
    ros.obstacles(shelf(), expect=["shelves/7"])  # publisher A adds it
    ros.publish(other_pub, MarkerArray(markers=[box_marker("shelves", 7, None, None, action=Marker.DELETE)]))
    wait_for(lambda: node.inputs()["obstacles"] == [], "publisher B's DELETE")
    # rqt / `ros2 param load` re-send every value: the QoS and frame parameters are read-only,
    # so the subscription is never re-created and no latched history is replayed.
    for name, value in (("obstacles_transient_local", True), ("obstacles_transient_local", False),
                        ("frame_id", FRAME)):
        (r,) = ros.set_params(Parameter(name, value=value))
        assert not r.successful and "read-only" in r.reason.lower(), (name, r.reason)
        assert node.describe_parameter(name).read_only
    assert node.obstacles_subscription is sub
    capfd.readouterr()
    # A writable parameter set to its current value is accepted and acted on not at all.
    for value in (20, 20, 25, 25):
        (r,) = ros.set_params(Parameter("mga.population", value=value))
        assert r.successful
    assert node.current_params()["mga.population"] == 25
    ros.obstacles(box_marker("probe", 0, [50, 50, 50], [51, 51, 51]), expect=["probe/0"])
    assert node.inputs()["obstacles"] == ["probe/0"]  # shelves/7 stayed deleted
    changes = [ln for ln in node_lines(capfd.readouterr().err) if "parameter mga.population" in ln]
    assert len(changes) == 1 and "20 -> 25" in changes[0], changes


# ---------------------------------------------------------------------------- finding 3
@pytest.mark.parametrize("namespace", ["", "/robot1", "/fleet/robot2"])
def test_shipped_params_file_applies_to_a_namespaced_node(tmp_path, namespace):
    doc = yaml.safe_load(PARAMS_FILE.read_text())
    (key,) = doc  # the shipped file's key, whatever it is
    doc[key]["ros__parameters"]["mga"]["population"] = 33  # non-default values
    doc[key]["ros__parameters"]["frame_id"] = "odom"
    f = tmp_path / "params.yaml"
    f.write_text(yaml.safe_dump(doc))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=["--ros-args", "--params-file", str(f)])
    try:
        node = PathCoordinator(context=ctx, **({"namespace": namespace} if namespace else {}))
        try:
            assert node.get_fully_qualified_name() == f"{namespace}/path_coordinator"
            params = node.current_params()
            assert params["mga.population"] == 33 and params["frame_id"] == "odom"
        finally:
            node.destroy_node()
    finally:
        ctx.try_shutdown()


# ---------------------------------------------------------------------------- finding 6
def test_routine_input_does_not_flood_the_log(ros_factory, capfd):
    ros = ros_factory()
    node = ros.node
    bad = box_marker("bad", 1, [0, 0, 0], [1, 1, 1], frame="odom")
    timed = box_marker("timed", 2, [20, 20, 20], [21, 21, 21])
    timed.lifetime = Duration(sec=600)
    ros.publish(ros.start_pub, conv.point_to_pose_stamped(START, FRAME))
    ros.publish(ros.obstacles_pub, MarkerArray(markers=[bad, timed, shelf()]))
    for i in range(40):  # a robot's pose at 30 Hz
        ros.start_pub.publish(conv.point_to_pose_stamped(START + [0.01 * i, 0, 0], FRAME))
        time.sleep(0.005)
    for _ in range(10):  # a periodic obstacle publisher
        ros.obstacles_pub.publish(MarkerArray(markers=[bad, timed, shelf()]))
        time.sleep(0.005)
    ros.obstacles_pub.publish(MarkerArray(markers=[bad, box_marker("done", 0, [30, 30, 30], [31, 31, 31])]))
    wait_for(lambda: "done/0" in node.inputs()["obstacles"]
             and np.allclose(node.inputs()["start"], START + [0.39, 0, 0]), "the last messages")
    time.sleep(0.2)  # the log line of the last message comes just after its state
    err = capfd.readouterr().err
    # 53 input messages: INFO only for the node's start-up and the first message of each input.
    info = node_lines(err, "INFO")
    assert len(info) == 3 and "ready:" in info[0], info
    assert sum("first start message" in ln for ln in info) == sum("first obstacles message" in ln for ln in info) == 1
    # One WARN for the bad marker in 12 messages; none for the lifetime (it is honoured).
    warns = node_lines(err, "WARN")
    assert len(warns) == 1 and "'bad/1'" in warns[0], warns


def test_a_bad_marker_warns_once_per_marker_not_per_message(ros_factory, capfd, tmp_path):
    import trimesh

    ros = ros_factory()
    node = ros.node
    bad = box_marker("bad", 1, [0, 0, 0], [1, 1, 1], frame="odom")
    # Accepted, but with a loader's warning (its 5120-facet hull is simplified): also once.
    sphere = tmp_path / "sphere.stl"
    trimesh.creation.icosphere(subdivisions=4, radius=0.5).export(str(sphere))
    mesh = box_marker("cad", 2, [0, 0, 0], [1, 1, 1])
    mesh.type, mesh.mesh_resource = Marker.MESH_RESOURCE, "file://" + str(sphere)
    mesh.pose.position.z = 30.0
    mesh.scale.x = mesh.scale.y = mesh.scale.z = 1.0
    for i in range(5):
        ros.publish(ros.obstacles_pub, MarkerArray(markers=[bad, mesh, box_marker("n", i, [10 * i, 9, 9],
                                                                                  [10 * i + 1, 10, 10])]))
        wait_for(lambda i=i: f"n/{i}" in node.inputs()["obstacles"], f"message {i}")
    # the mesh is decomposed in a worker process: taken in once its job has ended
    wait_for(lambda: "cad/2" in node.inputs()["obstacles"], "the mesh's decomposition")
    time.sleep(0.2)  # the log lines of the last message come just after its state
    warns = node_lines(capfd.readouterr().err, "WARN")
    assert len([ln for ln in warns if "'bad/1'" in ln]) == 1, warns
    assert len([ln for ln in warns if "'cad/2'" in ln]) == 1, warns
    assert "cad/2" in node.inputs()["obstacles"]


# ---------------------------------------------------------------------------- finding 7
def test_a_plan_without_obstacles_names_a_publisher_with_incompatible_qos(ros_factory):
    ros = ros_factory()
    volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    pub = ros.other.create_publisher(MarkerArray, "obstacles", volatile)
    wait_for(lambda: ros.node.count_publishers("/obstacles") >= 2, "the volatile publisher to be discovered")
    pub.publish(MarkerArray(markers=[shelf()]))  # never received: QoS mismatch
    ros.goals(GOALS)
    resp = ros.plan_tour()
    assert resp.error_code == R.NONE, resp.error_msg
    assert json.loads(resp.details_json)["obstacles"] == 0
    notes = [w for w in resp.warnings if "test_client_2" in w]
    assert len(notes) == 1 and "volatile" in notes[0] and "obstacles_transient_local" in notes[0], resp.warnings


# ---------------------------------------------------------------------------- finding 9
def test_marker_lifetime_expires_the_obstacle(ros_factory):
    ros = ros_factory()
    node = ros.node
    pallet = box_marker("pallets", 3, *PALLET)
    pallet.lifetime = Duration(sec=2)
    ros.obstacles(pallet, shelf())
    wait_for(lambda: "shelves/7" in node.inputs()["obstacles"], "the obstacles")
    wait_for(lambda: node.inputs()["obstacles"] == ["shelves/7"], "the pallet to expire")
    # A re-published marker lives again, for its new lifetime (as in RViz).
    pallet.lifetime = Duration(sec=600)
    ros.obstacles(pallet, expect=["pallets/3", "shelves/7"])
    ros.goals(GOALS[[0, 1, 3]])
    answer = json.loads(ros.plan_tour().details_json)
    assert answer["obstacles"] == 2


def test_a_republished_mesh_marker_is_not_converted_again(ros_factory, tmp_path, monkeypatch):
    import trimesh

    mesh = tmp_path / "crate.stl"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(str(mesh))
    calls: list[Any] = []
    real = conv.read_mesh_file

    def counting(*args: Any, **kwargs: Any) -> Any:  # the converter's one read of the file
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(conv, "read_mesh_file", counting)
    ros = ros_factory()
    node = ros.node
    for x in (10.0, 12.0, 14.0):  # a periodic publisher moving the crate
        m = box_marker("crates", 0, [0, 0, 0], [1, 1, 1])
        m.type, m.mesh_resource = Marker.MESH_RESOURCE, "file://" + str(mesh)
        m.pose.position.x = x
        m.scale.x = m.scale.y = m.scale.z = 1.0
        ros.obstacles(m)

        def at(x: float = x) -> bool:
            obs = node.snapshot().obstacles
            return len(obs) == 1 and np.isclose(obs[0].bounds[0][0], x - 0.5)

        wait_for(at, f"the crate at x = {x}")
    assert len(calls) == 1, calls


# ---------------------------------------------------------------------------- finding 10
def test_frames_slash_empty_and_start_timeout(ros_factory):
    ros = ros_factory(frame_id="/map", start_timeout=2.0)
    node = ros.node
    ros.obstacles(shelf(), expect=["shelves/7"])  # 'map' == '/map'
    ros.goals(GOALS, frame="/map")
    ros.publish_until(ros.start_pub, PoseStamped(),  # default-constructed: empty frame, origin
                      lambda: node.inputs()["start_error"] is not None, "the empty-frame start to be rejected")
    resp = ros.plan_tour()
    assert resp.error_code == R.INVALID_START, resp.error_msg
    assert "start" in resp.error_msg and "empty header.frame_id" in resp.error_msg, resp.error_msg
    ros.start(START)
    answer = json.loads(ros.plan_tour().details_json)
    assert answer["start"] == START.tolist() and answer["frame_id"] == "/map"
    time.sleep(2.5)  # past start_timeout: the start is forgotten
    resp = ros.plan_tour()
    assert resp.error_code == R.NONE, resp.error_msg
    assert json.loads(resp.details_json)["start"] is None
    assert any("start_timeout" in w for w in resp.warnings), resp.warnings
    paths = ros.latched(Path, "tour")
    wait_for(lambda: paths, "the tour")
    assert paths[-1].header.frame_id == "map"


# ---------------------------------------------------------------------------- lifecycle
class _Lifecycle:
    def __init__(self, ros: Any) -> None:
        self.ros = ros
        self.change = ros.client.create_client(ChangeState, "/path_coordinator/change_state")
        self.get = ros.client.create_client(GetState, "/path_coordinator/get_state")
        wait_for(lambda: self.change.service_is_ready() and self.get.service_is_ready(), "lifecycle services")

    def state(self) -> str:
        return self.ros.call(self.get, GetState.Request(), "get_state").current_state.label

    def go(self, transition: int) -> bool:
        req = ChangeState.Request()
        req.transition.id = transition
        return self.ros.call(self.change, req, "change_state").success


def test_lifecycle_node_configure_activate_deactivate_cleanup(ros_factory, monkeypatch):
    from pathcoord_ros.ros.lifecycle import LifecyclePathCoordinator

    ros = ros_factory(node=False)
    node = ros.start_node(node_class=LifecyclePathCoordinator, wait=False)
    lc = _Lifecycle(ros)
    assert lc.state() == "unconfigured"
    assert not ros.tour_cli.service_is_ready() and node.count_subscribers("/goals") == 0
    assert lc.go(Transition.TRANSITION_CONFIGURE) and lc.state() == "inactive"
    ros.wait_services()
    ros.obstacles(shelf(), expect=["shelves/7"])  # inputs are taken in while inactive
    ros.goals(GOALS)
    resp = ros.plan_tour()
    assert resp.error_code == R.NOT_ACTIVE and "not active" in resp.error_msg, resp.error_msg
    assert not ros.send_goal(goals=GOALS).accepted  # an inactive node rejects goals at goal time
    assert lc.go(Transition.TRANSITION_ACTIVATE) and lc.state() == "active"
    resp = ros.plan_tour()
    assert resp.error_code == R.NONE, resp.error_msg
    paths = ros.latched(Path, "tour")
    wait_for(lambda: paths, "the latched tour of the active node")
    assert len(paths[-1].poses) > len(GOALS)

    # Deactivate under a running plan: the plan is aborted and answered first.
    entered, release = threading.Event(), threading.Event()
    real = planner.plan_request

    def slow_plan(*args: Any, **kwargs: Any) -> Any:
        entered.set()
        release.wait(TIMEOUT)
        return real(*args, **kwargs)

    monkeypatch.setattr(planner, "plan_request", slow_plan)
    fut = ros.tour_cli.call_async(tour_request())
    try:
        wait_for(entered.is_set, "the plan to start")
        assert lc.go(Transition.TRANSITION_DEACTIVATE) and lc.state() == "inactive"
        wait_for(fut.done, "the answer of the aborted plan")
        assert fut.result().error_code == R.NOT_ACTIVE and "not active" in fut.result().error_msg
    finally:
        release.set()
    monkeypatch.setattr(planner, "plan_request", real)
    assert ros.plan_tour().error_code == R.NOT_ACTIVE

    assert lc.go(Transition.TRANSITION_CLEANUP) and lc.state() == "unconfigured"
    wait_for(lambda: not ros.tour_cli.service_is_ready(), "plan_tour to go away")
    held = node.inputs()
    assert (held["obstacles"], held["rejected"], held["goals"], held["start"]) == ([], [], None, None)
    assert lc.go(Transition.TRANSITION_CONFIGURE) and lc.go(Transition.TRANSITION_ACTIVATE)
    ros.wait_services()
    resp = ros.plan_tour()
    assert resp.error_code == R.NO_GOALS and "none received yet" in resp.error_msg, resp.error_msg  # forgotten
    assert lc.go(Transition.TRANSITION_ACTIVE_SHUTDOWN) and lc.state() == "finalized"


class _FakeBond:
    """bondpy.Bond as Nav2's lifecycle manager expects it (topic ``bond``, id = the node's
    name): records what the node does with it."""

    made: list[_FakeBond] = []

    def __init__(self, node: Any, topic: str, bond_id: str) -> None:
        self.node, self.topic, self.id = node, topic, bond_id
        self.heartbeat_period = self.heartbeat_timeout = None
        self.started = self.shut = False
        _FakeBond.made.append(self)

    def start(self) -> None:
        self.started = True

    def shutdown(self) -> None:
        self.shut = True


def test_lifecycle_bond_formed_on_activate_broken_on_deactivate(ros_factory, monkeypatch):
    import sys
    import types

    from pathcoord_ros.ros import lifecycle
    from pathcoord_ros.ros.lifecycle import LifecyclePathCoordinator

    assert lifecycle.make_bond(None) is None  # no bondpy here: no bond (bond_timeout: 0.0 in the manager)
    fake = types.ModuleType("bondpy")
    fake.bondpy = types.SimpleNamespace(Bond=_FakeBond)
    monkeypatch.setitem(sys.modules, "bondpy", fake)
    _FakeBond.made.clear()
    ros = ros_factory(node=False)
    ros.start_node(node_class=LifecyclePathCoordinator, wait=False)
    lc = _Lifecycle(ros)
    assert lc.go(Transition.TRANSITION_CONFIGURE) and _FakeBond.made == []
    assert lc.go(Transition.TRANSITION_ACTIVATE)
    (bond,) = _FakeBond.made
    assert (bond.topic, bond.id, bond.started, bond.shut) == ("bond", "path_coordinator", True, False)
    assert (bond.heartbeat_period, bond.heartbeat_timeout) == (0.1, 4.0)  # Nav2's values
    assert lc.go(Transition.TRANSITION_DEACTIVATE) and bond.shut
    assert lc.go(Transition.TRANSITION_ACTIVATE) and len(_FakeBond.made) == 2 and _FakeBond.made[1].started

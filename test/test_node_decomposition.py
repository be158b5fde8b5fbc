"""The node never decomposes a mesh in its callbacks: a mesh marker that no cache holds is
decomposed in a worker process, the node answers other requests meanwhile, compute_tour
waits with the decomposition's progress as feedback, a failed or superseded job is said
(or its worker ended), and no plan is ever made in a world that lacks a pending mesh.

The jobs are real (a worker process running the real decomposition of the shared rack, a
CAD solid that CoACD splits); where a test must know a job is still running while it looks,
the job is held back at its start by a gate the test opens (test/gated_decomposition.py)."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from common import REPO
from gated_decomposition import HELD, Gate
from node_harness import FRAME, box_marker, wait_for
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.coordinator.verify import Verifier
from pathcoord_ros.core.world.geometry import read_mesh_file
from pathcoord_ros.core.world.mesh import cached_pieces
from pathcoord_ros.ros import conversions as conv

R = PlanTour.Response
RACK = REPO / "data" / "scenes" / "meshes" / "rack.stl"
#: goals in front of the rack, behind it and beside it (rack: 6 x 1.2 x 2.4 m): the tour
#: goes around it
GOALS = np.array([[3.0, -2.0, 1.0], [3.0, 3.0, 2.0], [-1.5, 0.6, 1.5]])
RADIUS = 0.05


def rack_marker(path=RACK, ns: str = "meshes", mid: int = 0) -> Marker:
    m = Marker(ns=ns, id=mid, type=Marker.MESH_RESOURCE, action=Marker.ADD)
    m.header.frame_id = FRAME
    m.mesh_resource = path.as_uri()
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    return m


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _start(ros_factory, tmp_path, monkeypatch, **overrides):
    """A harness whose node keeps its mesh cache in ``tmp_path`` (so every test decomposes)
    and holds its decompositions at a gate; the harness and the gate."""
    ros = ros_factory(mesh__cache_dir=str(tmp_path / "cache"), robot_radius=RADIUS, **overrides)
    return ros, Gate(tmp_path).install(ros.node, monkeypatch)


def _pending_pid(ros, names: list[str]) -> int:
    wait_for(lambda: ros.node.inputs()["pending"] == names and ros.node.store.jobs.pids(), f"the jobs of {names}")
    (pid,) = ros.node.store.jobs.pids()
    return pid


def test_conversion_defers_a_mesh_that_no_cache_holds(tmp_path):
    opts = {"mesh.cache_dir": str(tmp_path)}
    (u,), warnings = conv.markers_to_updates(MarkerArray(markers=[rack_marker()]), FRAME, conv.MeshCache(), opts,
                                             defer=True)
    assert u.action == "pending" and u.key == ("meshes", 0) and warnings == []
    assert u.request.name == "meshes/0" and len(u.request.faces) > 100
    assert not any(tmp_path.rglob("*.pieces"))                  # nothing was decomposed
    # without defer (the CLI, the scene files) the same marker is decomposed at once, and
    # cached: a deferring conversion now takes it from the disk cache, in this thread
    (v, f) = read_mesh_file(str(RACK), "rack")
    assert cached_pieces(v, f, "rack", cache_dir=str(tmp_path)) is None
    (now,), _ = conv.markers_to_updates(MarkerArray(markers=[rack_marker()]), FRAME, None, opts)
    assert now.action == "add" and len(now.pieces) > 1
    (again,), _ = conv.markers_to_updates(MarkerArray(markers=[rack_marker()]), FRAME, conv.MeshCache(), opts,
                                          defer=True)
    assert again.action == "add" and len(again.pieces) == len(now.pieces) and again.obstacle.name == "meshes/0"
    # a pending marker leaves the held set, and any later update of it ends its pending
    held = conv.apply_updates({u.key: now}, [u])
    pending = conv.apply_pending({}, [u])
    assert held == {} and set(pending) == {u.key}
    assert conv.apply_pending(pending, [conv.ObstacleUpdate("delete", key=u.key)]) == {}
    assert conv.apply_pending(pending, [conv.ObstacleUpdate("deleteall", ns="other")]) == pending
    assert conv.apply_pending(pending, [conv.ObstacleUpdate("deleteall")]) == {}


def test_a_small_convex_mesh_is_decomposed_at_once_not_left_pending(tmp_path):
    """A 32-triangle cylinder (the soak's periodic mesh) is one small convex solid: the
    deferring conversion takes its hull in this thread, so the obstacle set is never
    pending for it; the rack (a non-convex solid) still goes to a worker, and so does a
    convex mesh with its bottom missing (open: walls)."""
    import trimesh

    opts = {"mesh.cache_dir": str(tmp_path)}
    cyl = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=8)
    path = tmp_path / "cylinder.stl"
    cyl.export(path)
    (u,), _ = conv.markers_to_updates(MarkerArray(markers=[rack_marker(path)]), FRAME, conv.MeshCache(), opts,
                                      defer=True)
    assert u.action == "add" and len(u.pieces) == 1 and u.pieces[0].contains([0.0, 0.0, 0.0])
    (r,), _ = conv.markers_to_updates(MarkerArray(markers=[rack_marker()]), FRAME, conv.MeshCache(), opts,
                                      defer=True)
    assert r.action == "pending"
    bottom = np.asarray(cyl.triangles_center)[:, 2] < -0.49
    open_path = tmp_path / "open.stl"
    trimesh.Trimesh(cyl.vertices, cyl.faces[~bottom]).export(open_path)
    (o,), _ = conv.markers_to_updates(MarkerArray(markers=[rack_marker(open_path)]), FRAME, conv.MeshCache(), opts,
                                      defer=True)
    assert o.action == "pending"


def test_compute_tour_waits_for_the_decomposition_with_feedback_then_plans_around_the_mesh(
        ros_factory, tmp_path, monkeypatch):
    ros, gate = _start(ros_factory, tmp_path, monkeypatch)
    node = ros.node
    ros.obstacles(rack_marker())
    pid = _pending_pid(ros, ["meshes/0"])
    assert pid != os.getpid() and node.inputs()["obstacles"] == []
    # while it runs, the node answers: goals are taken in, parameters are set through its
    # services, and plan_tour answers within obstacles_wait, naming the pending mesh
    ros.goals(GOALS)
    (res,) = ros.set_params(Parameter("obstacles_wait", value=0.3))
    assert res.successful, res.reason
    resp = ros.plan_tour()
    assert resp.error_code == R.STALE_OBSTACLES, resp.error_msg
    assert "'meshes/0'" in resp.error_msg and "not complete" in resp.error_msg
    assert all(len(t.poses) == 0 for t in ros.tours)             # nothing planned without the rack
    # compute_tour is accepted and waits, telling which obstacle and where its decomposition is
    feedback: list = []
    handle = ros.compute_tour(feedback)
    wait_for(lambda: any(f.stage.startswith("decomposing obstacle 'meshes/0'") and HELD in f.stage for f in feedback),
             "feedback naming the pending mesh and its worker's stage")
    assert node.inputs()["pending"] == ["meshes/0"]
    gate.open()
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.error_code == R.NONE, result.error_msg
    assert node.inputs()["pending"] == [] and node.inputs()["obstacles"] == ["meshes/0"]
    wait_for(lambda: _gone(pid), "the worker process to end")
    stages = [f.stage for f in feedback]
    decomposing = [i for i, s in enumerate(stages) if s.startswith("decomposing obstacle 'meshes/0'")]
    planning = [i for i, s in enumerate(stages) if not s.startswith("decomposing")]
    assert decomposing and planning and max(decomposing) < min(planning), stages  # first the mesh, then the plan
    assert sorted(result.order) == list(range(len(GOALS)))
    # the tour avoids the rack's original triangles (fcl, robot radius), and it is not the
    # straight tour: the rack is in its way
    pts = conv.path_to_points(result.tour)
    snap = node.snapshot()
    assert set(snap.meshes) == {"meshes/0"} and len(snap.obstacles) > 1
    assert Verifier([], clearance=RADIUS, meshes=snap.meshes).verify_path(pts) == []
    straight = sum(np.linalg.norm(GOALS[b] - GOALS[a]) for a, b in
                   zip(result.order, list(result.order[1:]) + [result.order[0]]))
    assert result.length > straight + 1e-6
    assert node.store.jobs.started == 1                          # one real job in a worker process
    assert any((tmp_path / "cache").rglob("*.pieces"))           # which wrote the disk cache
    # a plan_tour now plans at once, in the same world
    again = ros.plan_tour()
    assert again.error_code == R.NONE and np.isclose(again.length, result.length, rtol=1e-9), again.error_msg


def test_a_decomposition_past_its_budget_rejects_the_marker_naming_it_and_the_step(ros_factory, tmp_path):
    ros = ros_factory(mesh__cache_dir=str(tmp_path / "cache"), mesh__decomposition_budget=0.001)
    ros.obstacles(rack_marker(), box_marker("boxes", 0, [10, 10, 0], [11, 11, 1]))
    wait_for(lambda: ros.node.inputs()["rejected"] == ["meshes/0"], "the mesh to be rejected")
    assert ros.node.inputs()["obstacles"] == ["boxes/0"] and ros.node.inputs()["pending"] == []
    handle = ros.compute_tour(goals=GOALS)
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_ABORTED and result.error_code == R.OBSTACLE_REJECTED, result.error_msg
    msg = result.error_msg
    assert "'meshes/0'" in msg and "time budget of 0.001 s while" in msg and "mesh.decomposition_budget" in msg
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.OBSTACLE_REJECTED and "'meshes/0'" in resp.error_msg
    assert not any((tmp_path / "cache").rglob("*.pieces"))      # nothing half-done was cached


def test_cancel_while_waiting_for_a_decomposition(ros_factory, tmp_path, monkeypatch):
    ros, gate = _start(ros_factory, tmp_path, monkeypatch)
    ros.obstacles(rack_marker())
    pid = _pending_pid(ros, ["meshes/0"])
    feedback: list = []
    handle = ros.compute_tour(feedback, goals=GOALS)
    wait_for(lambda: any(f.stage.startswith("decomposing") for f in feedback), "the decomposition's feedback")
    ros.api.cancel(handle)
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_CANCELED and result.error_code == R.CANCELED, result.error_msg
    assert not ros.node.is_planning() and ros.tours == []
    # the decomposition goes on for the next plan (a goal's cancel is not the world's)
    assert ros.node.store.jobs.pids() == [pid] and ros.node.inputs()["pending"] == ["meshes/0"]
    gate.open()
    wait_for(lambda: ros.node.inputs()["obstacles"] == ["meshes/0"], "the rack")
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.NONE, resp.error_msg


def test_a_newer_obstacles_message_supersedes_a_running_decomposition(ros_factory, tmp_path, monkeypatch):
    ros, gate = _start(ros_factory, tmp_path, monkeypatch)
    ros.obstacles(rack_marker())
    first = _pending_pid(ros, ["meshes/0"])
    # the same marker with another mesh (a copy of the rack, scaled): the first job ends
    other = tmp_path / "rack_copy.stl"
    shutil.copy(RACK, other)
    moved = rack_marker(other)
    moved.scale.x = moved.scale.y = moved.scale.z = 0.5
    ros.obstacles(moved)
    wait_for(lambda: _gone(first), "the first worker to be ended")
    second = _pending_pid(ros, ["meshes/0"])
    assert second != first
    # a compute_tour waits for the set of the newest message: a DELETEALL and one box
    feedback: list = []
    handle = ros.compute_tour(feedback, goals=GOALS)
    wait_for(lambda: any(f.stage.startswith("decomposing") for f in feedback), "the decomposition's feedback")
    ros.obstacles(box_marker("", 0, [0, 0, 0], [0, 0, 0], action=Marker.DELETEALL),
                  box_marker("boxes", 0, [2.5, -0.5, 0.0], [3.5, 1.5, 3.0]))
    wait_for(lambda: _gone(second), "the second worker to be ended")
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.error_code == R.NONE, result.error_msg
    assert ros.node.inputs()["obstacles"] == ["boxes/0"] and ros.node.inputs()["pending"] == []
    assert ros.node.store.jobs.pids() == [] and ros.node.store.jobs.started == 2
    gate.open()


@pytest.mark.parametrize("kind", ["delete", "destroy"])
def test_a_deleted_marker_or_a_destroyed_node_ends_the_worker(ros_factory, tmp_path, monkeypatch, kind):
    ros, _ = _start(ros_factory, tmp_path, monkeypatch)
    ros.obstacles(rack_marker())
    pid = _pending_pid(ros, ["meshes/0"])
    if kind == "delete":
        ros.obstacles(box_marker("meshes", 0, None, None, action=Marker.DELETE))
        wait_for(lambda: ros.node.inputs()["pending"] == [], "the pending mesh to go")
        assert ros.node.inputs()["obstacles"] == []
    else:
        ros.close_node()
    wait_for(lambda: _gone(pid), "the worker to be ended")


def test_compute_fleet_tour_waits_for_the_decomposition_too(ros_factory, tmp_path, monkeypatch):
    ros, gate = _start(ros_factory, tmp_path, monkeypatch)
    ros.obstacles(rack_marker())
    _pending_pid(ros, ["meshes/0"])
    feedback: list = []
    handle = ros.api.send_fleet_goal(feedback=feedback.append, goals=GOALS[:2],
                                     robot_starts=[[-1.5, -1.0, 1.0], [7.5, 2.0, 1.0]])
    assert handle.accepted
    wait_for(lambda: any(f.stage.startswith("decomposing obstacle 'meshes/0'") for f in feedback),
             "feedback naming the pending mesh")
    gate.open()
    status, result = ros.action_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.error_code == R.NONE, result.error_msg
    assert len(result.tours) == 2 and sorted(i for t in result.tours for i in t.order) == [0, 1]
    meshes = ros.node.snapshot().meshes
    for t in result.tours:
        if len(t.path.poses) > 1:
            assert Verifier([], clearance=RADIUS, meshes=meshes).verify_path(conv.path_to_points(t.path)) == []

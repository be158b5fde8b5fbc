"""A building's mesh markers through the node: TRIANGLE_LIST and MESH_RESOURCE of a room
whose door wall is one U-shaped polygon; the node's tour goes through the door."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from common import REPO
from geometry_msgs.msg import Point
from nav_msgs.msg import Path
from node_harness import FRAME, NodeHarness, wait_for
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.coordinator.verify import Verifier
from pathcoord_ros.ros import conversions as conv

ROOM = REPO / "data" / "scenes" / "meshes" / "room_door.obj"
#: the door of the room's south wall (y = 0): x 1.5-2.5, z 0-2
DOOR = (1.5, 2.5, 0.0, 2.0)
RADIUS = 0.2


@pytest.fixture
def ros(ros_factory) -> NodeHarness:
    return ros_factory(node=False)


def _markers(shift: np.ndarray) -> MarkerArray:
    """The room as a TRIANGLE_LIST (a soup, as a building exporter sends it) and, shifted
    by ``shift``, as a MESH_RESOURCE of its file."""
    mesh = trimesh.load(ROOM, force="mesh", process=False)
    soup = Marker(ns="building", id=0, type=Marker.TRIANGLE_LIST, action=Marker.ADD)
    soup.header.frame_id = FRAME
    soup.pose.orientation.w = 1.0
    soup.scale.x = soup.scale.y = soup.scale.z = 1.0
    soup.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in np.asarray(mesh.triangles).reshape(-1, 3)]
    res = Marker(ns="building", id=1, type=Marker.MESH_RESOURCE, action=Marker.ADD)
    res.header.frame_id = FRAME
    res.mesh_resource = ROOM.as_uri()
    res.pose.position.x, res.pose.position.y, res.pose.position.z = (float(c) for c in shift)
    res.pose.orientation.w = 1.0
    res.scale.x = res.scale.y = res.scale.z = 1.0
    return MarkerArray(markers=[soup, res])


def _door_crossings(points: np.ndarray, y: float) -> list[np.ndarray]:
    """Where the polyline crosses the plane of the door wall."""
    return [p + (q - p) * ((y - p[1]) / (q[1] - p[1])) for p, q in zip(points[:-1], points[1:])
            if (p[1] - y) * (q[1] - y) < 0]


def test_node_plans_through_the_door_of_a_building_mesh(ros, tmp_path):
    ros.start_node(mesh__cache_dir=str(tmp_path), robot_radius=RADIUS)
    node = ros.node
    shift = np.array([10.0, 0.0, 0.0])
    # one goal outside and one inside each room: every route between them passes a door
    goals = np.array([[1.0, -1.5, 1.0], [3.0, 3.0, 1.2], [11.0, -1.5, 1.0], [13.0, 3.0, 1.2]])
    ros.publish(ros.obstacles_pub, _markers(shift))
    wait_for(lambda: node.inputs()["obstacles"] == ["building/0", "building/1"], "the two rooms")
    snap = node.snapshot()
    assert set(snap.meshes) == {"building/0", "building/1"}
    assert all(mp.walls > 0 for mp in snap.meshes.values())         # walls, not a hull
    ros.publish(ros.goals_pub, conv.goals_to_pose_array(goals, FRAME))
    wait_for(lambda: node.inputs()["goals"] == len(goals), "the goals")
    resp = ros.plan_tour()
    assert resp.error_code == PlanTour.Response.NONE, resp.error_msg
    assert json.loads(resp.details_json)["verified"] is True
    paths = ros.latched(Path, "tour")
    wait_for(lambda: paths, "the latched tour")
    pts = conv.path_to_points(paths[0])
    # no closer than the radius to any triangle of either room (fcl against the meshes)
    assert Verifier([], clearance=RADIUS, meshes=node.snapshot().meshes).verify_path(pts) == []
    # the tour enters and leaves each room through its door, with the robot's radius to spare
    x0, x1, z0, z1 = DOOR
    for dx in (0.0, shift[0]):
        inside_x = [c for c in _door_crossings(pts, 0.0) if dx - 1 < c[0] < dx + 5]
        assert len(inside_x) == 2, inside_x
        for c in inside_x:
            assert dx + x0 + RADIUS - 1e-6 <= c[0] <= dx + x1 - RADIUS + 1e-6
            assert z0 + RADIUS - 1e-6 <= c[2] <= z1 - RADIUS + 1e-6

"""Tests of pathcoord_ros.ros.conversions: message <-> core data, no ROS graph needed."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_ros.core.base.errors import InputError, InvalidGoalError
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.ros import conversions as conv

FRAME = "map"


# ---------------------------------------------------------------------------- helpers
def random_rotation(rng: np.random.Generator) -> tuple[np.ndarray, Quaternion]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return conv.quaternion_to_matrix(q), Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])


def make_marker(ns: str = "obs", mid: int = 0, mtype: int = Marker.CUBE, scale=(1.0, 1.0, 1.0),
                position=(0.0, 0.0, 0.0), orientation: Quaternion | None = None, frame: str = FRAME,
                action: int = Marker.ADD, points=None) -> Marker:
    m = Marker(ns=ns, id=mid, type=mtype, action=action)
    m.header.frame_id = frame
    m.scale.x, m.scale.y, m.scale.z = (float(s) for s in scale)
    m.pose.position = Point(x=float(position[0]), y=float(position[1]), z=float(position[2]))
    m.pose.orientation = orientation if orientation is not None else Quaternion(w=1.0)
    if points is not None:
        m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points]
    return m


def same_point_sets(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    """Each point of a is near a point of b and vice versa."""
    d = np.linalg.norm(np.asarray(a)[:, None, :] - np.asarray(b)[None, :, :], axis=2)
    return bool(d.min(axis=1).max() <= tol and d.min(axis=0).max() <= tol)


def inside_or_on(poly: ConvexPolyhedron, pts: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(np.all(pts @ poly.normals.T <= poly.offsets + tol))


def rotate_vec(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return conv.quaternion_to_matrix(q) @ v


# ---------------------------------------------------------------------------- poses
def test_quaternion_to_matrix_is_a_rotation_and_normalises():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        R = conv.quaternion_to_matrix(q * 7.3)  # not unit: normalised first
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R, conv.quaternion_to_matrix(-q))  # q and -q: same rotation
    s = math.sqrt(0.5)  # 90 degrees about z maps +x to +y
    assert np.allclose(conv.quaternion_to_matrix([0, 0, s, s]) @ [1, 0, 0], [0, 1, 0])


@pytest.mark.parametrize("q", [[0, 0, 0, 0], [0, 0, 0, 1e-12], [math.nan, 0, 0, 1], [0, math.inf, 0, 1]])
def test_zero_or_non_finite_quaternion_rejected(q):
    with pytest.raises(InputError, match="quaternion"):
        conv.quaternion_to_matrix(q)


def test_pose_array_to_goals_is_all_or_nothing():
    msg = PoseArray()
    for p in [(0, 0, 0), (2, 2, 2), (3, 4, 5)]:
        msg.poses.append(Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))))
    msg.header.frame_id = "/" + FRAME  # tf2's spelling with a slash is the same frame
    assert conv.pose_array_to_goals(msg, FRAME).tolist() == [[0, 0, 0], [2, 2, 2], [3, 4, 5]]
    # one bad pose refuses the whole list, naming the first bad index
    msg.poses.insert(1, Pose(position=Point(x=1.0, y=math.nan, z=0.0)))
    msg.poses.append(Pose(position=Point(x=math.inf, y=0.0, z=0.0)))
    with pytest.raises(InvalidGoalError, match=r"goal 1 of the goals message has a non-finite position .*"
                                               r"\(1 more bad poses\); the whole goal list of 5 poses") as e:
        conv.pose_array_to_goals(msg, FRAME)
    assert e.value.index == 1
    msg.header.frame_id = "odom"
    with pytest.raises(InvalidGoalError, match="frame 'odom'.*whole goal list is refused"):
        conv.pose_array_to_goals(msg, FRAME)
    msg.header.frame_id = ""  # never taken as the node's frame: refused by name
    with pytest.raises(InvalidGoalError, match="goals message has an empty header.frame_id"):
        conv.pose_array_to_goals(msg, FRAME)


def test_pose_stamped_to_point():
    ps = conv.point_to_pose_stamped([1.5, -2.0, 3.0], FRAME)
    assert conv.pose_stamped_to_point(ps, FRAME).tolist() == [1.5, -2.0, 3.0]
    ps.header.frame_id = "base_link"
    with pytest.raises(InputError, match="base_link"):
        conv.pose_stamped_to_point(ps, FRAME)
    ps.header.frame_id = "/" + FRAME
    assert conv.pose_stamped_to_point(ps, FRAME).tolist() == [1.5, -2.0, 3.0]
    assert conv.pose_stamped_to_point(conv.point_to_pose_stamped([1, 2, 3], FRAME), "/" + FRAME).tolist() == [1, 2, 3]
    ps = PoseStamped(header=Header(frame_id=FRAME))
    ps.pose.position.x = math.nan
    with pytest.raises(InputError, match="non-finite"):
        conv.pose_stamped_to_point(ps, FRAME)


def test_empty_frame_is_refused_by_name():
    # A default-constructed PoseStamped must not silently become the origin of the node's frame.
    with pytest.raises(InputError, match="start has an empty header.frame_id.*'map'"):
        conv.pose_stamped_to_point(PoseStamped(), FRAME, "start")
    m = make_marker("pallets", 4, frame="")
    updates, warnings = conv.markers_to_updates(MarkerArray(markers=[m]), FRAME)
    assert updates == [] and "'pallets/4'" in warnings[0] and "empty header.frame_id" in warnings[0]
    assert warnings[0].key == ("pallets", 4)
    m.header.frame_id = "/map"
    updates, _ = conv.markers_to_updates(MarkerArray(markers=[m]), FRAME)
    assert len(updates) == 1 and updates[0].frame_id == "map"


# ---------------------------------------------------------------------------- obstacles
def test_cube_marker_is_the_posed_box():
    rng = np.random.default_rng(2)
    R, q = random_rotation(rng)
    t = np.array([3.0, -1.0, 2.0])
    s = np.array([2.0, 1.0, 0.5])
    poly, warnings = conv.marker_to_obstacle(make_marker("shelves", 7, Marker.CUBE, s, t, q), FRAME)
    assert warnings == [] and poly.name == "shelves/7"
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * s / 2
    assert same_point_sets(poly.vertices, corners @ R.T + t)
    assert math.isclose(poly.volume, float(np.prod(s)), rel_tol=1e-9)


@pytest.mark.parametrize("scale", [(1.0, 1.0, 1.0), (2.0, 0.6, 1.2)])
def test_sphere_marker_circumscribes_the_ellipsoid(scale):
    rng = np.random.default_rng(3)
    R, q = random_rotation(rng)
    t = np.array([1.0, 2.0, 3.0])
    s = np.array(scale)
    poly, _ = conv.marker_to_obstacle(make_marker(mtype=Marker.SPHERE, scale=s, position=t, orientation=q),
                                      FRAME)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    surface = (u * s / 2) @ R.T + t
    assert inside_or_on(poly, surface)
    # ... and not grossly larger: every vertex within 15 % of the ellipsoid's largest radius.
    assert np.linalg.norm(poly.vertices - t, axis=1).max() < 1.15 * s.max() / 2


@pytest.mark.parametrize("scale", [(1.0, 1.0, 2.0), (2.0, 0.5, 1.0)])
def test_cylinder_marker_circumscribes_the_cylinder(scale):
    rng = np.random.default_rng(4)
    R, q = random_rotation(rng)
    t = np.array([-2.0, 0.5, 1.0])
    s = np.array(scale)
    poly, _ = conv.marker_to_obstacle(make_marker(mtype=Marker.CYLINDER, scale=s, position=t, orientation=q),
                                      FRAME)
    a = rng.uniform(0, 2 * math.pi, 2000)
    h = rng.uniform(-0.5, 0.5, 2000)
    local = np.column_stack([np.cos(a) * s[0] / 2, np.sin(a) * s[1] / 2, h * s[2]])
    assert inside_or_on(poly, local @ R.T + t)
    # The axis is the pose's z axis: the extent along it is the height.
    along = (poly.vertices - t) @ R[:, 2]
    assert np.isclose(along.max(), s[2] / 2) and np.isclose(along.min(), -s[2] / 2)


def test_triangle_list_marker_is_the_hull_of_scaled_posed_points():
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    tris = tet[[0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3]]
    rng = np.random.default_rng(5)
    R, q = random_rotation(rng)
    t = np.array([5.0, 5.0, 0.0])
    s = np.array([2.0, 3.0, 4.0])
    m = make_marker("rocks", 1, Marker.TRIANGLE_LIST, s, t, q, points=tris)
    poly, _ = conv.marker_to_obstacle(m, FRAME)
    assert same_point_sets(poly.vertices, (tet * s) @ R.T + t)


def _write_box_mesh(path: str, size=(1.0, 2.0, 3.0)) -> None:
    import trimesh

    trimesh.creation.box(extents=size).export(path)


def test_mesh_resource_file_uri_scaled_and_posed(tmp_path):
    mesh = tmp_path / "box.stl"
    _write_box_mesh(str(mesh))
    R, q = random_rotation(np.random.default_rng(6))
    t = np.array([1.0, 1.0, 1.0])
    m = make_marker("meshes", 3, Marker.MESH_RESOURCE, (2.0, 1.0, 0.5), t, q)
    m.mesh_resource = "file://" + str(mesh)
    poly, _ = conv.marker_to_obstacle(m, FRAME)
    half = np.array([1.0, 2.0, 3.0]) * np.array([2.0, 1.0, 0.5]) / 2
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    assert poly.name == "meshes/3"
    assert same_point_sets(poly.vertices, corners @ R.T + t, tol=1e-7)


def test_mesh_resource_package_uri_resolved_through_ament_index(tmp_path, monkeypatch):
    prefix = tmp_path / "prefix"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "fake_meshes").write_text("")
    (prefix / "share" / "fake_meshes" / "meshes").mkdir(parents=True)
    _write_box_mesh(str(prefix / "share" / "fake_meshes" / "meshes" / "crate.obj"), (1.0, 1.0, 1.0))
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    assert conv.resolve_mesh_uri("package://fake_meshes/meshes/crate.obj") == os.path.join(
        str(prefix / "share" / "fake_meshes"), "meshes/crate.obj")
    m = make_marker("crates", 0, Marker.MESH_RESOURCE, (1.0, 1.0, 1.0), (0.0, 0.0, 0.5))
    m.mesh_resource = "package://fake_meshes/meshes/crate.obj"
    poly, _ = conv.marker_to_obstacle(m, FRAME)
    assert np.allclose(poly.bounds, [[-0.5, -0.5, 0.0], [0.5, 0.5, 1.0]], atol=1e-7)
    m.mesh_resource = "package://no_such_package_xyz/mesh.stl"
    with pytest.raises(InputError, match="no_such_package_xyz"):
        conv.marker_to_obstacle(m, FRAME)


def test_mesh_resource_embedded(tmp_path):
    mesh = tmp_path / "box.stl"
    _write_box_mesh(str(mesh), (2.0, 2.0, 2.0))
    m = make_marker("emb", 0, Marker.MESH_RESOURCE)
    m.mesh_resource = "embedded://box"
    m.mesh_file.filename = "box.stl"
    m.mesh_file.data = list(mesh.read_bytes())
    poly, _ = conv.marker_to_obstacle(m, FRAME)
    assert np.allclose(poly.bounds, [[-1, -1, -1], [1, 1, 1]], atol=1e-7)


def test_bad_markers_rejected_by_name_rest_kept(tmp_path):
    zero_q = Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)
    flat = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0], [0, 1, 0]]
    line = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [1, 0, 0], [2, 0, 0]]
    bad = [
        make_marker("bad", 1, Marker.ARROW),
        make_marker("bad", 2, frame="odom"),
        make_marker("bad", 3, frame=""),
        make_marker("bad", 4, position=(math.nan, 0, 0)),
        make_marker("bad", 5, scale=(1.0, 0.0, 1.0)),
        make_marker("bad", 6, scale=(1.0, -1.0, 1.0)),
        make_marker("bad", 7, scale=(1.0, math.inf, 1.0)),
        make_marker("bad", 8, orientation=zero_q),
        make_marker("bad", 9, Marker.TRIANGLE_LIST, points=line),  # collinear: degenerate
        make_marker("bad", 10, Marker.TRIANGLE_LIST, points=flat[:4]),  # not a multiple of 3
        make_marker("bad", 11, action=1),  # deprecated action
        make_marker("bad", 12, Marker.TRIANGLE_LIST, points=[[0, 0, 0], [1, 0, 0], [math.nan, 1, 0]]),
        make_marker("bad", 13, Marker.MESH_RESOURCE),  # no mesh_resource
    ]
    missing = make_marker("bad", 14, Marker.MESH_RESOURCE)
    missing.mesh_resource = "file://" + str(tmp_path / "nope.stl")
    bad.append(missing)
    http = make_marker("bad", 15, Marker.MESH_RESOURCE)
    http.mesh_resource = "http://example.com/a.stl"
    bad.append(http)
    good = [make_marker("good", 1, position=(5, 0, 0)),
            make_marker("good", 2, Marker.SPHERE, position=(0, 5, 0))]
    msg = MarkerArray(markers=[good[0], *bad, good[1]])
    updates, warnings = conv.markers_to_updates(msg, FRAME)
    assert [u.key for u in updates] == [("good", 1), ("good", 2)]
    assert all(u.action == "add" and u.frame_id == FRAME for u in updates)
    assert len(warnings) == len(bad)
    # a flat TRIANGLE_LIST is a surface (a thin wall), no longer refused
    wall = conv.markers_to_updates(MarkerArray(markers=[make_marker("wall", 1, Marker.TRIANGLE_LIST, points=flat)]),
                                   FRAME, mesh_options={"mesh.cache_dir": str(tmp_path)})[0]
    assert len(wall) == 1 and wall[0].mesh.walls == 1
    for m, w in zip(bad, warnings):
        assert f"'bad/{m.id}'" in w, w
    assert "ARROW" in warnings[0] and "odom" in warnings[1] and "quaternion" in warnings[7]


def test_lifetime_is_kept_with_the_update_without_a_warning():
    m = make_marker("tmp", 0)
    m.lifetime = Duration(sec=5, nanosec=250_000_000)
    updates, warnings = conv.markers_to_updates(MarkerArray(markers=[m]), FRAME)
    assert len(updates) == 1 and warnings == [] and updates[0].lifetime == pytest.approx(5.25)
    updates, _ = conv.markers_to_updates(MarkerArray(markers=[make_marker("tmp", 1)]), FRAME)
    assert updates[0].lifetime == 0.0  # forever


def test_mesh_cache_converts_an_unchanged_mesh_once(tmp_path, monkeypatch):
    mesh = tmp_path / "box.stl"
    _write_box_mesh(str(mesh))
    calls = []
    real = ConvexPolyhedron.from_mesh_file.__func__

    def counting(cls, *args, **kwargs):
        calls.append(args[0])
        return real(cls, *args, **kwargs)

    monkeypatch.setattr(ConvexPolyhedron, "from_mesh_file", classmethod(counting))
    cache = conv.MeshCache()

    def convert(mid, position, scale=(1.0, 1.0, 1.0)):
        m = make_marker("meshes", mid, Marker.MESH_RESOURCE, scale, position)
        m.mesh_resource = "file://" + str(mesh)
        poly, _ = conv.marker_to_obstacle(m, FRAME, cache)
        return poly

    a = convert(1, (0.0, 0.0, 0.0))
    b = convert(2, (5.0, 0.0, 0.0))  # same mesh and scale, another pose: no new conversion
    assert len(calls) == 1 and cache.hits == 1
    assert b.name == "meshes/2" and np.allclose(b.bounds, a.bounds + [[5, 0, 0], [5, 0, 0]])
    assert np.allclose(a.bounds, [[-0.5, -1, -1.5], [0.5, 1, 1.5]])
    convert(1, (0.0, 0.0, 0.0), scale=(2.0, 1.0, 1.0))  # another scale: converted
    assert len(calls) == 2
    _write_box_mesh(str(mesh), (4.0, 4.0, 4.0))  # the file changes (size): converted again
    os.utime(mesh, ns=(1, 1))
    c = convert(1, (0.0, 0.0, 0.0))
    assert len(calls) == 3 and np.allclose(c.bounds, [[-2, -2, -2], [2, 2, 2]])
    # Without a cache every marker is converted (the old behaviour).
    convert_plain = make_marker("meshes", 9, Marker.MESH_RESOURCE, (1.0, 1.0, 1.0))
    convert_plain.mesh_resource = "file://" + str(mesh)
    conv.marker_to_obstacle(convert_plain, FRAME)
    conv.marker_to_obstacle(convert_plain, FRAME)
    assert len(calls) == 5


def test_actions_add_modify_delete_deleteall_in_message_order():
    def add(ns, i, x):
        return make_marker(ns, i, position=(x, 0, 0))

    def updates(*markers):
        ups, warnings = conv.markers_to_updates(MarkerArray(markers=list(markers)), FRAME)
        assert warnings == []
        return ups

    store = conv.apply_updates({}, updates(add("a", 0, 0), add("a", 1, 3), add("b", 0, 6)))
    assert sorted(store) == [("a", 0), ("a", 1), ("b", 0)]
    # MODIFY (== ADD) replaces; DELETE removes; DELETE of an unknown key is a no-op.
    new = conv.apply_updates(store, updates(add("a", 0, 10), make_marker("a", 1, action=Marker.DELETE),
                                            make_marker("zz", 9, action=Marker.DELETE)))
    assert sorted(new) == [("a", 0), ("b", 0)]
    assert np.isclose(new[("a", 0)].obstacle.centroid[0], 10.0)
    assert sorted(store) == [("a", 0), ("a", 1), ("b", 0)]  # the old store is untouched
    # DELETEALL with a namespace clears that namespace only, without one everything
    # (whatever its frame); markers after it in the same message are applied afterwards.
    ups = updates(make_marker("a", 0, action=Marker.DELETEALL))
    assert sorted(conv.apply_updates(new, ups)) == [("b", 0)]
    ups = updates(make_marker("", 0, action=Marker.DELETEALL, frame="other"), add("c", 5, 1))
    assert sorted(conv.apply_updates(new, ups)) == [("c", 5)]


def test_obstacle_to_marker_round_trip():
    box = ConvexPolyhedron.box([1, 2, 3], [4, 6, 5], "box")
    rock = ConvexPolyhedron.from_points([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.6, 0.6, 0.6]], "rock")
    tilted = box.transformed(conv.quaternion_to_matrix([0.2, 0.1, 0.3, 0.9]), [0, 0, 0])
    for poly, mtype in [(box, Marker.CUBE), (rock, Marker.TRIANGLE_LIST), (tilted, Marker.TRIANGLE_LIST)]:
        m = conv.obstacle_to_marker(poly, "demo", 4, FRAME)
        assert m.type == mtype and m.header.frame_id == FRAME and (m.ns, m.id) == ("demo", 4)
        back, _ = conv.marker_to_obstacle(m, FRAME)
        assert same_point_sets(back.vertices, poly.vertices, tol=1e-9)


# ---------------------------------------------------------------------------- outputs
def test_direction_quaternions_face_the_next_segment_without_roll():
    rng = np.random.default_rng(7)
    pts = np.vstack([rng.normal(size=(30, 3)) * 5, [[0, 0, 0], [0, 0, 3], [0, 0, 3], [1, 0, 3]]])
    q = conv.direction_quaternions(pts)
    assert q.shape == (len(pts), 4)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    for i in range(len(pts) - 1):
        d = pts[i + 1] - pts[i]
        R = conv.quaternion_to_matrix(q[i])
        if np.linalg.norm(d) > 0:
            assert np.allclose(R[:, 0], d / np.linalg.norm(d), atol=1e-9), i
        assert abs(R[2, 1]) < 1e-9  # body y axis horizontal: no roll
    # The zero-length segment keeps the previous orientation; the last point the last segment's.
    zero = len(pts) - 3
    assert np.allclose(q[zero], q[zero - 1])
    assert np.allclose(q[-1], q[-2])
    # A 2D path turns only about z.
    flat = conv.direction_quaternions([[0, 0, 0], [1, 1, 0], [0, 2, 0]])
    assert np.allclose(flat[:, :2], 0.0) and np.allclose(rotate_vec(flat[1], np.array([1, 0, 0])),
                                                         np.array([-1, 1, 0]) / math.sqrt(2))


def test_points_to_path():
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0], [0, 0, 0.0]])
    path = conv.points_to_path(pts, "world")
    assert path.header.frame_id == "world" and len(path.poses) == 4
    assert all(p.header.frame_id == "world" for p in path.poses)
    assert np.allclose(conv.path_to_points(path), pts)
    o = path.poses[1].pose.orientation
    assert np.allclose(conv.quaternion_to_matrix(o)[:, 0], [0, 1, 0])
    final = Quaternion(x=0.0, y=0.0, z=1.0, w=0.0)
    assert conv.points_to_path(pts, "world", final_orientation=final).poses[-1].pose.orientation == final


def test_tour_to_markers():
    goals = np.array([[0, 0, 0], [4, 0, 0], [4, 4, 0.0]])
    order = [0, 2, 1]
    tour = np.vstack([goals[order], goals[:1]])
    obstacles = [ConvexPolyhedron.box([1, 1, -1], [2, 2, 1], "box/0")]
    arr = conv.tour_to_markers(tour, goals, order, obstacles, FRAME, start=np.array([-1.0, 0, 0]))
    ms = arr.markers
    assert ms[0].action == Marker.DELETEALL
    by_ns: dict[str, list[Marker]] = {}
    for m in ms[1:]:
        by_ns.setdefault(m.ns, []).append(m)
        assert m.header.frame_id == FRAME and m.frame_locked is False and m.action == Marker.ADD
        assert m.color.a > 0
    (line,) = by_ns["tour"]
    assert line.type == Marker.LINE_STRIP and line.scale.x > 0
    assert np.allclose([[p.x, p.y, p.z] for p in line.points], tour)
    assert [m.type for m in by_ns["goals"]] == [Marker.SPHERE] * 3
    assert [m.id for m in by_ns["goals"]] == [0, 1, 2]
    labels = {m.id: m.text for m in by_ns["labels"]}
    assert labels == {0: "1", 2: "2", 1: "3"}  # visit numbers
    assert all(m.type == Marker.TEXT_VIEW_FACING and m.scale.z > 0 for m in by_ns["labels"])
    (obs,) = by_ns["obstacles"]
    assert obs.type == Marker.TRIANGLE_LIST and len(obs.points) == 3 * len(obstacles[0].triangles)
    assert len(by_ns["start"]) == 1
    keys = [(m.ns, m.id) for m in ms[1:]]
    assert len(keys) == len(set(keys))


def test_triangle_list_and_mesh_markers_are_decomposed_like_meshes(tmp_path):
    import sys

    sys.path.insert(0, os.path.dirname(__file__))
    from meshgen import ARCH_PARTS, union_surface

    v, f = union_surface(ARCH_PARTS, 0.5)
    t = np.array([10.0, 0.0, 0.0])
    m = make_marker("arches", 2, Marker.TRIANGLE_LIST, (1.0, 1.0, 1.0), t, Quaternion(w=1.0),
                    points=v[f].reshape(-1, 3))
    opts = {"mesh.cache_dir": str(tmp_path)}
    pieces, warnings, mp = conv.marker_to_pieces(m, FRAME, opts)
    assert len(pieces) > 1 and {p.name for p in pieces} == {"arches/2"} and mp is not None
    # the goal under the arch is outside every piece; the hull would contain it
    under = t + [0.0, 0.0, 1.0]
    assert not any(p.contains(under) for p in pieces)
    hull, _, none = conv.marker_to_pieces(m, FRAME, {**opts, "mesh.decomposition": "hull"})
    assert len(hull) == 1 and none is None and hull[0].contains(under)
    # MESH_RESOURCE: the same through a file; one update per marker, carrying every piece
    path = tmp_path / "arch.stl"
    import trimesh

    trimesh.Trimesh(v, f).export(path)
    mm = make_marker("arches", 3, Marker.MESH_RESOURCE, (1.0, 1.0, 1.0), t, Quaternion(w=1.0))
    mm.mesh_resource = path.as_uri()
    updates, w = conv.markers_to_updates(MarkerArray(markers=[mm]), FRAME, mesh_options=opts)
    assert len(updates) == 1 and len(updates[0].all_pieces) == len(pieces)
    assert updates[0].mesh.vertices.shape[1] == 3
    # a CUBE stays one piece
    cube = conv.markers_to_updates(MarkerArray(markers=[make_marker()]), FRAME)[0][0]
    assert cube.pieces == () and len(cube.all_pieces) == 1

"""Property-based tests (hypothesis) of the two doors bad input comes in by: the scene
loader (YAML / dict -> Scene) and the marker conversion (MarkerArray -> obstacles).

Properties, over random and hostile input:

1. nothing but the project's own error types escapes (PathcoordError; SceneError from
   the scene loader), so the CLI can always answer exit 2 and the node a warning;
2. whatever is accepted is valid (finite coordinates, goals outside the grown obstacles,
   obstacles in the node's frame);
3. the obstacle set already held is never corrupted: a held Scene, its polyhedra and a
   held marker store stay exactly as they were.

"Never hangs" is shown by every example finishing (hypothesis deadline off, since a
loaded 2-core machine makes wall-clock limits flaky; a hang fails the whole run).
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import tempfile

import numpy as np
import trimesh
import yaml
from geometry_msgs.msg import Point, Quaternion
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_ros.core.base.errors import PathcoordError, SceneError
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.scene import Scene, load_scene, scene_from_dict, scene_from_parts
from pathcoord_ros.ros import conversions as conv

# Modest and reproducible by default; PATHCOORD_HYPOTHESIS_EXAMPLES=2000 hunts with random seeds.
_HUNT = int(os.environ.get("PATHCOORD_HYPOTHESIS_EXAMPLES", "0"))
SETTINGS = settings(max_examples=_HUNT or 60, deadline=None, derandomize=not _HUNT,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FRAME = "map"

# ---------------------------------------------------------------------------- fixtures on disk
DATA = tempfile.mkdtemp(prefix="pathcoord_props_")
atexit.register(shutil.rmtree, DATA, True)
trimesh.creation.box(extents=[1.0, 2.0, 3.0]).export(os.path.join(DATA, "box.stl"))
trimesh.creation.icosphere(subdivisions=1).export(os.path.join(DATA, "ball.obj"))
open(os.path.join(DATA, "empty.stl"), "wb").close()
with open(os.path.join(DATA, "garbage.stl"), "wb") as f:
    f.write(b"solid nothing\nfacet normal 0 0\nendsolid\n" * 3)
with open(os.path.join(DATA, "flat.obj"), "w") as f:
    f.write("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
with open(os.path.join(DATA, "badindex.obj"), "w") as f:
    f.write("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
os.makedirs(os.path.join(DATA, "folder.stl"), exist_ok=True)
MESH_NAMES = ["box.stl", "ball.obj", "empty.stl", "garbage.stl", "flat.obj", "badindex.obj", "folder.stl",
              "missing.stl"]

# ---------------------------------------------------------------------------- strategies
special = st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e-12, 1e12, 1e9, -1e9, 1e308, -1e308,
                           math.inf, -math.inf, math.nan, 5e-324])
floats = st.one_of(st.floats(-20, 20), st.floats(allow_nan=True, allow_infinity=True), special)
numbers = st.one_of(floats, st.integers(-50, 50), st.integers())
junk = st.one_of(st.none(), st.booleans(), st.text(max_size=6), st.binary(max_size=6))
scalar = st.one_of(numbers, junk)
vec3 = st.one_of(st.lists(floats, min_size=3, max_size=3), st.lists(scalar, max_size=5), scalar)
good_vec3 = st.lists(st.floats(-20, 20), min_size=3, max_size=3)


def point_lists(min_size: int = 0) -> st.SearchStrategy:
    return st.one_of(st.lists(good_vec3, min_size=min_size, max_size=12), st.lists(vec3, max_size=8), scalar)


box = st.one_of(
    st.fixed_dictionaries({"min": vec3, "max": vec3}),
    st.builds(lambda lo, d: {"min": lo, "max": [a + b for a, b in zip(lo, d)]},
              good_vec3, st.lists(st.floats(-1, 5), min_size=3, max_size=3)),
    st.dictionaries(st.text(max_size=4), scalar, max_size=3), scalar)
mesh = st.one_of(st.sampled_from(MESH_NAMES).map(lambda n: os.path.join(DATA, n)),
                 st.sampled_from(MESH_NAMES), st.text(max_size=12), scalar)
names = st.one_of(st.text(max_size=8), st.integers(-3, 3), st.sampled_from(["a", "b", "a"]), junk)


@st.composite
def obstacles(draw: st.DrawFn) -> object:
    kind = draw(st.sampled_from(["box", "vertices", "mesh", "two", "none", "junk"]))
    o: dict = {"name": draw(names)}
    if kind == "box":
        o["box"] = draw(box)
    elif kind == "vertices":
        o["vertices"] = draw(point_lists())
    elif kind == "mesh":
        o["mesh"] = draw(mesh)
        if draw(st.booleans()):
            o["scale"] = draw(st.one_of(vec3, floats))
    elif kind == "two":
        o["box"], o["vertices"] = draw(box), draw(point_lists())
    elif kind == "junk":
        return draw(scalar)
    if draw(st.booleans()):
        o[draw(st.text(max_size=5))] = draw(scalar)
    return o


@st.composite
def scene_dicts(draw: st.DrawFn) -> object:
    d: dict = {}
    if draw(st.booleans()):
        d["frame_id"] = draw(st.one_of(st.sampled_from(["map", "odom", ""]), scalar))
    if draw(st.booleans()):
        d["robot_radius"] = draw(st.one_of(st.floats(0, 1), scalar))
    if draw(st.integers(0, 4)):
        d["obstacles"] = draw(st.one_of(st.lists(obstacles(), max_size=4), scalar))
    if draw(st.integers(0, 6)):
        d["goals"] = draw(st.one_of(point_lists(min_size=1), st.lists(good_vec3, min_size=1, max_size=1)))
    if draw(st.booleans()):
        d["start"] = draw(vec3)
    if draw(st.integers(0, 3)) == 0:
        d["params"] = draw(st.one_of(
            st.dictionaries(st.sampled_from(["mga.population", "tsp.solver", "no.such", "frame_id",
                                             "obstacles_transient_local", "planning.time_budget"]),
                            scalar, max_size=3), scalar))
    if draw(st.integers(0, 4)) == 0:
        d[draw(st.text(max_size=5))] = draw(scalar)
    return d


# Anything YAML can hold, for the crudest input.
yamlish = st.recursive(scalar, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner,
                                                                       max_size=4)), max_leaves=20)


# ---------------------------------------------------------------------------- the held state
HELD_DICT = {
    "obstacles": [{"name": "shelf", "box": {"min": [2, -1, -1], "max": [3, 1, 1]}},
                  {"name": "rock", "vertices": [[5, 0, 0], [6, 0, 0], [5, 1, 0], [5, 0, 1]]}],
    "goals": [[0, 0, 0], [4, 0, 0], [7, 2, 2]],
}
HELD = scene_from_dict(HELD_DICT)
HELD_WORLD = HELD.world()


def fingerprint(polys: list[ConvexPolyhedron]) -> list[tuple]:
    return [(p.name, p.vertices.tobytes(), p.normals.tobytes(), p.offsets.tobytes(), p.edges.tobytes(),
             p.vertices.flags.writeable) for p in polys]


HELD_PRINT = fingerprint(HELD.obstacles)


def check_held_scene() -> None:
    assert fingerprint(HELD.obstacles) == HELD_PRINT
    assert HELD.world() is HELD_WORLD
    assert HELD.goals.tolist() == HELD_DICT["goals"]
    assert HELD_WORLD.segments_blocked([[0, 0, 0]], [[4, 0, 0]]).tolist() == [True]


def check_valid_scene(s: Scene) -> None:
    assert isinstance(s, Scene)
    g = np.asarray(s.goals)
    assert g.ndim == 2 and g.shape[1] == 3 and len(g) >= 1 and np.all(np.isfinite(g))
    assert len(set(s.obstacle_names)) == len(s.obstacles)
    for o in s.obstacles:
        assert np.all(np.isfinite(o.vertices)) and len(o.normals) >= 4 and o.volume > 0
    assert np.all(s.world().points_inside(g) < 0)
    if s.start is not None:
        assert s.start.shape == (3,) and np.all(np.isfinite(s.start))


# ---------------------------------------------------------------------------- scene loader
@SETTINGS
@given(scene_dicts())
def test_scene_loader_raises_only_scene_errors(data: object) -> None:
    try:
        s = scene_from_dict(data, base_dir=DATA)
    except SceneError:
        pass
    else:
        check_valid_scene(s)
    check_held_scene()


@SETTINGS
@given(yamlish)
def test_scene_loader_on_arbitrary_yaml_values(data: object) -> None:
    try:
        check_valid_scene(scene_from_dict(data, base_dir=DATA))
    except SceneError:
        pass
    check_held_scene()


@SETTINGS
@given(st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode),
                 scene_dicts().map(lambda d: yaml.safe_dump(d, allow_unicode=True).encode())))
def test_load_scene_on_arbitrary_file_contents(content: bytes) -> None:
    fd, path = tempfile.mkstemp(suffix=".yaml", dir=DATA)
    with os.fdopen(fd, "wb") as f:
        f.write(content)
    try:
        check_valid_scene(load_scene(path))
    except SceneError as e:
        assert os.path.basename(path) in str(e)
    finally:
        os.unlink(path)
    check_held_scene()


@SETTINGS
@given(goals=st.one_of(st.lists(vec3, max_size=5), st.lists(good_vec3, min_size=1, max_size=5), scalar),
       start=st.one_of(st.none(), vec3), radius=st.one_of(st.floats(0, 2), scalar),
       frame=st.one_of(st.just("map"), scalar))
def test_scene_from_parts_with_held_obstacles(goals, start, radius, frame) -> None:
    """The node's path: held obstacles, hostile goals/start/radius/frame."""
    try:
        check_valid_scene(scene_from_parts(frame, radius, HELD.obstacles, goals, start))
    except SceneError:
        pass
    check_held_scene()


# ---------------------------------------------------------------------------- markers
KNOWN_TYPES = [Marker.ARROW, Marker.CUBE, Marker.SPHERE, Marker.CYLINDER, Marker.LINE_STRIP,
               Marker.LINE_LIST, Marker.CUBE_LIST, Marker.SPHERE_LIST, Marker.POINTS,
               Marker.TEXT_VIEW_FACING, Marker.MESH_RESOURCE, Marker.TRIANGLE_LIST, Marker.ARROW_STRIP]
OBSTACLE_TYPES = [Marker.CUBE, Marker.SPHERE, Marker.CYLINDER, Marker.MESH_RESOURCE, Marker.TRIANGLE_LIST]
int32 = st.integers(-2**31, 2**31 - 1)
msg_float = st.one_of(st.floats(-10, 10), st.floats(0.05, 5), st.floats(allow_nan=True, allow_infinity=True),
                      special)
uris = st.one_of(st.sampled_from(MESH_NAMES).map(lambda n: "file://" + os.path.join(DATA, n)),
                 st.sampled_from(["", "package://no_such_pkg/m.stl", "package:///x.stl", "http://x/y.stl",
                                  "file://", "embedded://blob", "/" + os.path.join(DATA, "box.stl")[1:]]),
                 st.text(max_size=10))


NAMESPACES = st.sampled_from(["a", "b", ""])


@st.composite
def markers(draw: st.DrawFn, ns: st.SearchStrategy = NAMESPACES) -> Marker:
    m = Marker()
    m.ns = draw(st.one_of(ns, st.text(max_size=6)))
    m.id = draw(st.one_of(st.integers(0, 4), int32))
    m.type = draw(st.one_of(st.sampled_from(OBSTACLE_TYPES), st.sampled_from(KNOWN_TYPES), int32))
    m.action = draw(st.one_of(st.sampled_from([Marker.ADD, Marker.ADD, Marker.DELETE, Marker.DELETEALL]), int32))
    m.header.frame_id = draw(st.one_of(st.just(FRAME), st.sampled_from(["odom", "", "Map"]), st.text(max_size=5)))
    sc = draw(st.one_of(st.lists(st.floats(0.05, 5), min_size=3, max_size=3), st.lists(msg_float, min_size=3,
                                                                                        max_size=3)))
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in sc)
    pos = draw(st.lists(msg_float, min_size=3, max_size=3))
    m.pose.position = Point(x=float(pos[0]), y=float(pos[1]), z=float(pos[2]))
    q = draw(st.one_of(st.just([0.0, 0.0, 0.0, 1.0]), st.lists(msg_float, min_size=4, max_size=4)))
    m.pose.orientation = Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
    if m.type in (Marker.TRIANGLE_LIST, Marker.POINTS) or draw(st.integers(0, 5)) == 0:
        pts = draw(st.one_of(st.lists(st.lists(st.floats(-3, 3), min_size=3, max_size=3), max_size=15),
                             st.lists(st.lists(msg_float, min_size=3, max_size=3), max_size=9)))
        m.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in pts]
    if m.type == Marker.MESH_RESOURCE or draw(st.integers(0, 5)) == 0:
        m.mesh_resource = draw(uris)
        if m.mesh_resource.startswith("embedded://"):
            m.mesh_file.filename = draw(st.sampled_from(["x.stl", "x.obj", "x.ply", "x", "x.zip"]))
            m.mesh_file.data = list(draw(st.binary(max_size=400)))
    return m


def held_store() -> dict:
    ups, w = conv.markers_to_updates(MarkerArray(markers=[
        conv.obstacle_to_marker(o, "held", i, FRAME) for i, o in enumerate(HELD.obstacles)]), FRAME)
    assert not w
    return conv.apply_updates({}, ups)


@SETTINGS
@given(markers())
def test_marker_to_obstacle_raises_only_project_errors(m: Marker) -> None:
    try:
        poly, warnings = conv.marker_to_obstacle(m, FRAME)
    except PathcoordError as e:
        assert repr(conv.marker_name(m.ns, m.id)) in str(e)  # names the culprit
        return
    assert m.type in OBSTACLE_TYPES and m.header.frame_id == FRAME
    assert np.all(np.isfinite(poly.vertices)) and poly.volume > 0
    assert poly.name == conv.marker_name(m.ns, m.id)
    assert all(isinstance(w, str) for w in warnings)


@SETTINGS
@given(st.lists(markers(st.sampled_from(["held", "a", ""])), max_size=6))
def test_marker_arrays_never_raise_and_never_corrupt_the_held_store(ms: list[Marker]) -> None:
    store = held_store()
    before = {k: (u, fingerprint([u.obstacle])) for k, u in store.items()}
    updates, warnings = conv.markers_to_updates(MarkerArray(markers=ms), FRAME)
    new = conv.apply_updates(store, updates)
    # the held store is untouched: same keys, same update objects, same geometry
    assert {k: (u, fingerprint([u.obstacle])) for k, u in store.items()} == before
    # every accepted obstacle is valid and in the node's frame; every rejected marker is named
    for u in updates:
        assert u.action in ("add", "delete", "deleteall")
        if u.action == "add":
            assert u.frame_id == FRAME and np.all(np.isfinite(u.obstacle.vertices))
    n_add_like = sum(1 for m in ms if m.action not in (Marker.DELETE, Marker.DELETEALL))
    assert len(warnings) >= n_add_like - sum(1 for u in updates if u.action == "add")
    for k, u in new.items():
        assert u.obstacle is not None and k == (u.key[0], u.key[1])
    # a rejected marker leaves the obstacle it would have replaced in place
    for m in ms:
        key = (m.ns, int(m.id))
        later = [x for x in ms if (x.ns, int(x.id)) == key or x.action == Marker.DELETEALL]
        if key in store and later == [m] and m.action not in (Marker.DELETE, Marker.DELETEALL) \
                and not any(u.key == key for u in updates):
            assert new[key] is store[key]

"""Hardening (issue 5): every bad input answered by name, nothing lost, the node never
dies, and no tour that failed the independent collision check is ever published.

Part 1 drives the scene loader and the ``pathcoord`` command line (exit status 2 and one
line on stderr naming the culprit; the accepted edge cases plan), the mesh loader
(missing, empty, unreadable, a directory, 200k triangles) and the marker conversion.
Part 2 drives the node in-process (its own rclpy Context on a private ROS domain): goal
numbers in messages, duplicate / empty / single / unreachable goals, a broken message
that must not kill the node, a slow mesh that must not hold up the goals, and the
verification-before-publishing policy with a saved failing scene.
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import pytest
import trimesh
import yaml
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from node_harness import FRAME, TIMEOUT, wait_for
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker, MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros import cli
from pathcoord_ros.core.base.errors import InvalidGoalError, PlanningError, SceneError, ShapeError, VerificationError
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator import planner
from pathcoord_ros.core.coordinator.verify import Verifier, Violation
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.scene import load_scene, save_scene, scene_from_dict
from pathcoord_ros.core.world.world import World
from pathcoord_ros.ros import conversions as conv

DATA = FsPath(__file__).resolve().parent / "data" / "failures"

BOX = {"name": "shelf", "box": {"min": [2.0, -1.0, -1.0], "max": [3.0, 1.0, 1.0]}}
BASE: dict[str, Any] = {"frame_id": "map", "obstacles": [BOX], "goals": [[0, 0, 0], [4, 0, 0], [4, 2, 0]]}


def scene(**changes: Any) -> dict[str, Any]:
    d = json.loads(json.dumps(BASE))
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


def enclosure(c: list[float], r: float, t: float) -> list[dict]:
    """Six overlapping slabs that close a cube of half-side r around c (a sealed room)."""
    out = []
    for ax in range(3):
        for sgn in (-1, 1):
            lo = [c[i] - r - t for i in range(3)]
            hi = [c[i] + r + t for i in range(3)]
            if sgn < 0:
                lo[ax], hi[ax] = c[ax] - r - t, c[ax] - r
            else:
                lo[ax], hi[ax] = c[ax] + r, c[ax] + r + t
            out.append({"name": f"wall{'xyz'[ax]}{'-+'[sgn > 0]}", "box": {"min": lo, "max": hi}})
    return out


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> dict[str, FsPath]:
    d = tmp_path_factory.mktemp("meshes")
    files = {"box": d / "box.stl", "empty": d / "empty.stl", "garbage": d / "garbage.stl",
             "flat": d / "flat.obj", "dir": d / "dir.stl", "missing": d / "missing.stl", "huge": d / "huge.stl"}
    trimesh.creation.box(extents=[1.0, 1.0, 1.0]).export(files["box"])
    files["empty"].write_bytes(b"")
    files["garbage"].write_bytes(b"this is not a mesh\n" * 20)
    files["flat"].write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    files["dir"].mkdir()
    # 200k triangles, every vertex on the hull (the worst case for Qhull): a UV sphere
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[225, 225])
    assert len(sphere.faces) >= 200_000
    sphere.export(files["huge"])
    return files


def run_cli(capsys, *argv: Any) -> tuple[int, str, str]:
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def write_scene(tmp_path: FsPath, data: Any, name: str = "scene.yaml") -> FsPath:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


# ============================================================================ part 1: offline
BAD_SCENES = [
    ("goal non-finite", scene(goals=[[0, 0, 0], [1, float("nan"), 0]]), "goal 1"),
    ("start infinite", scene(start=[0, 0, float("inf")]), "start"),
    ("goal beyond 1e9 m", scene(goals=[[0, 0, 0], [1e12, 0, 0]]), "goal 1"),
    ("box corner non-finite", scene(obstacles=[{"name": "crate", "box": {"min": [0, 0, float("nan")],
                                                                       "max": [1, 1, 1]}}]), "crate"),
    ("vertices infinite", scene(obstacles=[{"name": "rock", "vertices": [[5, 0, 0], [6, 0, 0], [5, 1, 0],
                                                                       [5, 0, float("-inf")]]}]), "rock"),
    ("vertices huge", scene(obstacles=[{"name": "moon", "vertices": [[5, 0, 0], [6, 0, 0], [5, 1, 0],
                                                                   [5, 0, 3e9]]}]), "moon"),
    ("flat", scene(obstacles=[{"name": "sheet", "vertices": [[5, 0, 0], [6, 0, 0], [5, 1, 0], [6, 1, 0]]}]),
     "sheet.*flat"),
    ("collinear", scene(obstacles=[{"name": "pole", "vertices": [[5, 0, 0], [6, 0, 0], [7, 0, 0], [8, 0, 0]]}]),
     "pole.*collinear"),
    ("fewer than 4 points", scene(obstacles=[{"name": "tri", "vertices": [[5, 0, 0], [6, 0, 0], [5, 1, 0]]}]),
     "tri.*at least 4"),
    ("box min >= max", scene(obstacles=[{"name": "thin", "box": {"min": [0, 0, 0], "max": [1, 1, 0]}}]),
     "thin.*fails in z"),
    ("unknown shape", scene(obstacles=[{"name": "ball", "sphere": {"radius": 1}}]), "ball.*exactly one of"),
    ("goal inside", scene(goals=[[0, 0, 0], [2.5, 0, 0]]), "goal 1 .*inside obstacle 'shelf'"),
    ("goal inside grown", scene(robot_radius=0.5, goals=[[0, 0, 0], [1.7, 0, 0]]),
     r"goal 1 .*'shelf' \(grown by robot_radius 0.5\)"),
    ("start inside grown", scene(robot_radius=0.5, start=[3.2, 0, 0]), "start .*'shelf'"),
    ("duplicate goals", scene(goals=[[0, 0, 0], [4, 0, 0], [0, 0, 0]]), "goals 0 and 2 coincide"),
    ("near-coincident goals", scene(goals=[[0, 0, 0], [4, 0, 0], [4, 1e-12, 0]]), "goals 1 and 2 coincide"),
    ("empty goal list", scene(goals=[]), "goals must be a non-empty list"),
    ("no goals", scene(goals=None), "no goals"),
    ("negative robot_radius", scene(robot_radius=-1), "robot_radius"),
    ("bad params", scene(params={"mga.population": 1}), "params.*mga.population"),
]


@pytest.mark.parametrize("case, data, match", BAD_SCENES, ids=[c[0] for c in BAD_SCENES])
def test_bad_scene_loader_and_cli_exit_2_one_line(capsys, tmp_path, case, data, match):
    with pytest.raises(SceneError, match=match):
        scene_from_dict(data)
    rc, out, err = run_cli(capsys, "plan", write_scene(tmp_path, data))
    assert rc == 2, (case, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pathcoord: error: "), err
    import re

    assert re.search(match, lines[0]), lines[0]


@pytest.mark.parametrize("which, scale, match", [
    ("missing", None, "does not exist"),
    ("empty", None, "is empty"),
    ("garbage", None, "holds no triangles|cannot read"),
    ("dir", None, "is a directory"),
    ("box", 0.0, "scale must be positive"),
    ("box", [1.0, -2.0, 1.0], "scale must be positive"),
    ("box", [1.0, float("nan"), 1.0], "scale has a non-finite"),
])
def test_bad_mesh_in_scene_exit_2_naming_the_obstacle(capsys, tmp_path, meshes, which, scale, match):
    o: dict[str, Any] = {"name": "cad", "mesh": str(meshes[which])}
    if scale is not None:
        o["scale"] = scale
    data = scene(obstacles=[BOX, o])
    with pytest.raises(SceneError, match=f"'cad'.*({match})"):
        scene_from_dict(data)
    rc, _, err = run_cli(capsys, "plan", write_scene(tmp_path, data))
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "'cad'" in err, err


def test_flat_mesh_is_a_wall_and_refused_only_as_a_hull(tmp_path, meshes):
    # a flat mesh is a surface: a thin wall under mesh.decomposition auto/components
    o = {"name": "cad", "mesh": str(meshes["flat"])}
    s = scene_from_dict(scene(obstacles=[BOX, o], goals=[[0.5, 0.5, 1.0], [4, 0, 0]]),
                        options={"mesh.cache_dir": str(tmp_path)})
    assert s.meshes["cad"].walls == 1
    with pytest.raises(SceneError, match="goal 0 .*inside obstacle 'cad'"):          # on the wall
        scene_from_dict(scene(obstacles=[BOX, o], goals=[[0.5, 0.5, 0.0], [4, 0, 0]]),
                        options={"mesh.cache_dir": str(tmp_path)})
    with pytest.raises(SceneError, match="'cad'.*flat"):
        scene_from_dict(scene(obstacles=[BOX, o], goals=[[0.5, 0.5, 1.0], [4, 0, 0]]),
                        options={"mesh.decomposition": "hull"})


def test_huge_mesh_is_simplified_through_its_hull_and_says_so(meshes):
    poly, warnings = ConvexPolyhedron.from_mesh_file(meshes["huge"], "tank")
    text = " ".join(warnings)
    assert "triangles" in text and "convexity not checked" in text and "simplified" in text, warnings
    assert len(poly.normals) <= 512
    # conservative: every vertex of the mesh is inside or on the simplification
    v = trimesh.load(meshes["huge"], force="mesh").vertices
    assert np.all(v @ poly.normals.T <= poly.offsets + 1e-9)
    # ... and not grossly bigger than the unit sphere
    assert np.abs(poly.vertices).max() < 1.1
    # the scene loader passes the warnings on
    s = scene_from_dict(scene(obstacles=[BOX, {"name": "tank", "mesh": str(meshes["huge"]),
                                               "scale": 0.5}], goals=[[-2, 0, 0], [4, 0, 0], [6, 6, 6]]))
    assert any("'tank'" in w and "simplified" in w for w in s.warnings)


def test_mesh_file_size_limit(tmp_path, monkeypatch):
    from pathcoord_ros.core.world import meshfile

    f = tmp_path / "big.stl"
    trimesh.creation.box().export(f)
    monkeypatch.setattr(meshfile, "MAX_MESH_BYTES", 100)
    with pytest.raises(ShapeError, match="'big'.*MiB limit"):
        ConvexPolyhedron.from_mesh_file(f, "big")


def test_accepted_edge_cases_plan(capsys, tmp_path):
    # touching the surface (r = 0) and touching the grown surface (r = 0.5) are allowed
    for r, touch in [(0.0, [2.0, 0.5, 0.0]), (0.5, [1.5, 0.0, 0.0])]:
        data = scene(robot_radius=r, goals=[[0, 0, 0], touch, [4, 2, 0]])
        rc, out, err = run_cli(capsys, "plan", write_scene(tmp_path, data), "--json", "-", "-q")
        assert rc == 0, err
        assert sorted(json.loads(out)["order"]) == [0, 1, 2]
    # near but distinct goals (1e-6 m apart in a 5 m scene, tolerance 5e-9 m) are two goals
    data = scene(goals=[[0, 0, 0], [4, 0, 0], [4, 1e-6, 0]])
    rc, out, err = run_cli(capsys, "plan", write_scene(tmp_path, data), "--json", "-", "-q")
    assert rc == 0, err
    res = json.loads(out)
    assert sorted(res["order"]) == [0, 1, 2] and math.isclose(res["pair_lengths"][1][2], 1e-6, rel_tol=1e-6)
    # a single goal, with and without a start; a start on a goal
    for extra in [{}, {"start": [-1, 0, 0]}, {"start": [0, 0, 0]}]:
        data = scene(goals=[[0, 0, 0]], **extra)
        rc, out, err = run_cli(capsys, "plan", write_scene(tmp_path, data), "--json", "-", "-q")
        assert rc == 0, err
        res = json.loads(out)
        assert res["order"] == [0] and res["tour_path"][0] == res["tour_path"][-1]
        assert math.isclose(res["tour_length"], 2.0 if extra.get("start") == [-1, 0, 0] else 0.0, abs_tol=1e-12)


def test_goals_that_cannot_reach_each_other(capsys, tmp_path):
    data = scene(obstacles=enclosure([6.0, 6.0, 6.0], 1.0, 0.2), goals=[[0, 0, 0], [6, 6, 6], [9, 9, 9]])
    s = scene_from_dict(data)  # a valid scene: the sealed goal is outside every obstacle
    with pytest.raises(PlanningError, match="goal 1 cannot be reached from goals 0, 2"):
        planner.plan(s, Params({"planning.time_budget": 0.0}))
    rc, out, err = run_cli(capsys, "plan", write_scene(tmp_path, data))
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "goal 1 cannot be reached" in err, err


# ---------------------------------------------------------------------------- markers
def marker(ns: str, mid: int, mtype: int = Marker.CUBE, scale=(1.0, 1.0, 1.0), position=(0.0, 0.0, 0.0),
           frame: str = FRAME, action: int = Marker.ADD) -> Marker:
    m = Marker(ns=ns, id=mid, type=mtype, action=action)
    m.header.frame_id = frame
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in position)
    m.pose.orientation.w = 1.0
    return m


def test_bad_markers_each_named_rest_kept(meshes):
    from geometry_msgs.msg import Point

    bad = []
    for t in (Marker.CUBE, Marker.SPHERE, Marker.CYLINDER, Marker.MESH_RESOURCE, Marker.TRIANGLE_LIST):
        bad.append(marker("zero", t, t, scale=(1.0, 0.0, 1.0)))
        bad.append(marker("neg", t, t, scale=(1.0, 1.0, -1.0)))
        bad.append(marker("nan", t, t, scale=(math.nan, 1.0, 1.0)))
        bad.append(marker("far", t, t, position=(2e9, 0.0, 0.0)))
    bad.append(marker("act", 7, action=7))
    bad.append(marker("type", 99, mtype=99))
    bad.append(marker("frame", 1, frame="base_link"))
    line = marker("line", 1, Marker.TRIANGLE_LIST)
    line.points = [Point(x=float(i), y=0.0, z=0.0) for i in range(6)]  # collinear
    bad.append(line)
    for which in ("missing", "empty", "garbage", "dir"):        # (a flat mesh is a wall: accepted)
        m = marker("mesh", len(bad), Marker.MESH_RESOURCE)
        m.mesh_resource = "file://" + str(meshes[which])
        bad.append(m)
    good = [marker("good", 1, position=(10, 0, 0)), marker("good", 2, Marker.SPHERE, position=(0, 10, 0))]
    updates, warnings = conv.markers_to_updates(MarkerArray(markers=[good[0], *bad, good[1]]), FRAME)
    assert [u.key for u in updates] == [("good", 1), ("good", 2)]
    assert len(warnings) == len(bad)
    for m, w in zip(bad, warnings):
        assert repr(conv.marker_name(m.ns, m.id)) in w, w
    assert "collinear" in warnings[-5] and "unknown action 7" in warnings[-8] and "99" in warnings[-7]


def test_a_marker_that_crashes_the_converter_costs_only_itself(monkeypatch):
    real = conv.marker_to_obstacle

    def flaky(m: Marker, frame: str, *args: Any) -> Any:
        if m.ns == "boom":
            raise ZeroDivisionError("simulated bug")
        return real(m, frame, *args)

    monkeypatch.setattr(conv, "marker_to_obstacle", flaky)
    msg = MarkerArray(markers=[marker("ok", 1), marker("boom", 1), marker("ok", 2, position=(5, 0, 0))])
    updates, warnings = conv.markers_to_updates(msg, FRAME)
    assert [u.key for u in updates] == [("ok", 1), ("ok", 2)]
    assert len(warnings) == 1 and "'boom/1'" in warnings[0] and "ZeroDivisionError" in warnings[0]


def test_quaternion_of_huge_components_is_normalised_without_overflow():
    R = conv.quaternion_to_matrix([1e308, 0.0, 0.0, 1e308])  # 90 degrees about x
    assert np.allclose(R, [[1, 0, 0], [0, 0, -1], [0, 1, 0]])


def test_pose_array_with_a_far_goal_is_refused_whole_by_index():
    msg = conv.goals_to_pose_array(np.array([[0, 0, 0], [1e10, 0, 0], [1, 1, 1]]), FRAME)
    with pytest.raises(InvalidGoalError, match="goal 1 .*beyond.*whole goal list of 3 poses is refused") as e:
        conv.pose_array_to_goals(msg, FRAME)
    assert e.value.index == 1


# ---------------------------------------------------------------------------- planner / scene files
class FlagTour(Verifier):
    """A verifier that reports one violation on the assembled tour (a simulated bug)."""

    def verify_paths(self, paths):  # type: ignore[override]
        out = list(super().verify_paths(paths))
        if "tour" in paths:
            out.append(Violation("tour", 0, "shelf", 0.1, -0.1, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
        return out


def test_planner_verifies_the_assembled_tour(monkeypatch):
    s = scene_from_dict(scene())
    assert planner.plan(s).verified
    monkeypatch.setattr(planner, "Verifier", FlagTour)
    with pytest.raises(VerificationError, match="path tour segment 0 .*'shelf'.*planner bug"):
        planner.plan(s)
    r = planner.plan(s, Params({"planning.verify": False}))  # skipped, so not verified ...
    assert not r.verified
    with pytest.raises(VerificationError):  # ... and the node's own check catches it
        planner.verify_tour_path(s.obstacles, s.robot_radius, r.tour_path)


def test_verifier_reuses_fcl_objects(monkeypatch):
    """python-fcl leaks ~30 bytes per CollisionObject ever made (the soak test's memory
    creep): the verifier must not make one per segment, nor per plan for a held obstacle."""
    import fcl

    made = []
    real = fcl.CollisionObject

    def counting(*args: Any) -> Any:
        made.append(1)
        return real(*args)

    monkeypatch.setattr(fcl, "CollisionObject", counting)
    obstacles = [ConvexPolyhedron.box([2, -1, -1], [3, 1, 1], "a"), ConvexPolyhedron.box([5, 1, -1], [6, 3, 1], "b")]
    rng = np.random.default_rng(3)
    P = rng.uniform([-1, -2, -2], [8, 4, 2], size=(400, 3))
    Q = P + rng.normal(size=(400, 3)) * rng.uniform(0.3, 3.0, size=(400, 1))
    v = Verifier(obstacles)
    flagged = v.segments_violate(P, Q)
    assert len(made) <= 2 * len(obstacles) + 2 * 8  # obstacles (+ eroded) and a few capsule lengths
    before = len(made)
    again = Verifier(obstacles).segments_violate(P, Q)  # held obstacles: cached objects
    assert len(made) == before and np.array_equal(flagged, again)
    # and the pooled pieces answer like the exact half-space test
    assert np.array_equal(flagged, World(obstacles, tol=v.tol).segments_blocked(P, Q))


def test_scene_round_trip_through_save_scene(tmp_path):
    s = scene_from_dict(scene(robot_radius=0.1, start=[-1, -1, 0],
                              obstacles=[BOX, {"name": "rock", "vertices": [[5, 5, 0], [6, 5, 0], [5, 6, 0],
                                                                            [5.2, 5.3, 1.5]]}]))
    params = Params({"mga.population": 30, "planning.time_budget": 5.0})
    f = save_scene(s, tmp_path / "sub" / "x.yaml", params=dict(params), comment="line one\nline two")
    assert FsPath(f).read_text().startswith("# line one\n# line two\n")
    t = load_scene(f)
    assert t.warnings == [] and t.frame_id == s.frame_id and t.robot_radius == s.robot_radius
    assert np.array_equal(t.goals, s.goals) and np.array_equal(t.start, s.start)
    assert t.params == {"mga.population": 30, "planning.time_budget": 5.0}
    for a, b in zip(s.obstacles, t.obstacles):
        assert a.name == b.name and np.allclose(a.bounds, b.bounds) and len(a.normals) == len(b.normals)
        assert math.isclose(a.volume, b.volume, rel_tol=1e-12)
        # the same vertices, to rounding (the hull is recomputed from them)
        d = np.linalg.norm(a.vertices[:, None] - b.vertices[None], axis=2)
        assert len(a.vertices) == len(b.vertices) and d.min(axis=1).max() < 1e-12


@pytest.mark.parametrize("path", sorted(DATA.glob("*.yaml")), ids=lambda p: p.name)
def test_saved_failing_scenes_now_verify(path):
    """Scenes the node saved after a failed verification (test/data/failures/): each must
    now plan and pass the independent check (a regression test per planner bug)."""
    s = load_scene(path)
    r = planner.plan(s, Params({**s.params, "frame_id": s.frame_id, "robot_radius": s.robot_radius}))
    assert r.verified


# ============================================================================ part 2: the node
def shelf_marker() -> Marker:
    return conv.obstacle_to_marker(ConvexPolyhedron.box([2, -1, -1], [3, 1, 1], "x"), "shelves", 7, FRAME)


GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2]])
R = PlanTour.Response


def test_node_goal_lists_are_one_unit_and_duplicates_empty_single_answer_by_code(ros_factory):
    ros = ros_factory()
    paths = ros.latched(Path, "tour")
    ros.obstacles(shelf_marker(), expect=["shelves/7"])
    # One NaN pose among four on the topic: the whole message is refused, the next plan
    # over the topic says which pose (nothing of it is planned).
    ros.goals(np.array([[0, 0, 0], [np.nan, 0, 0], [4, 0, 0], [4, 2, 0]]))
    assert ros.node.inputs()["goals"] is None
    resp = ros.plan_tour()
    assert resp.error_code == R.INVALID_GOAL, resp.error_msg
    assert "goal 1 of the goals message" in resp.error_msg and "nan" in resp.error_msg, resp.error_msg
    # ... and in the request: the same, naming the pose by its index in the request.
    resp = ros.plan_tour(goals=[[0, 0, 0], [4, 0, 0], [np.inf, 0, 0], [4, 2, 0], [7, 2, 0]])
    assert resp.error_code == R.INVALID_GOAL and "goal 2 of the request's goals" in resp.error_msg, resp.error_msg
    resp = ros.plan_tour(goals=[[0, 0, 0], [4, 0, 0], [2e9, 0, 0]])
    assert resp.error_code == R.INVALID_GOAL and "goal 2" in resp.error_msg and "beyond" in resp.error_msg
    # a goal inside an obstacle, named by index and obstacle
    resp = ros.plan_tour(goals=[[0, 0, 0], [4, 0, 0], [4, 2, 0], [2.5, 0, 0]])
    assert resp.error_code == R.GOAL_IN_OBSTACLE, resp.error_msg
    assert "goal 3 at [2.5, 0, 0]" in resp.error_msg and "shelves/7" in resp.error_msg, resp.error_msg
    # duplicates, named as sent
    resp = ros.plan_tour(goals=[[0, 0, 0], [4, 2, 0], [4, 0, 0], [0, 0, 0]])
    assert resp.error_code == R.DUPLICATE_GOALS and "goals 0 and 3 coincide" in resp.error_msg, resp.error_msg
    # a start inside an obstacle (request) and a bad start on the topic
    resp = ros.plan_tour(goals=GOALS, start=[2.5, 0.5, 0])
    assert resp.error_code == R.INVALID_START and "start" in resp.error_msg and "shelves/7" in resp.error_msg
    resp = ros.plan_tour(goals=GOALS, start=[0, np.nan, 0])
    assert resp.error_code == R.INVALID_START and "non-finite" in resp.error_msg, resp.error_msg
    ros.publish(ros.start_pub, conv.point_to_pose_stamped([0.0, 0.0, 5.0], "odom"))
    wait_for(lambda: ros.node.inputs()["start_error"] is not None, "the bad start to be refused")
    resp = ros.plan_tour(goals=GOALS)
    assert resp.error_code == R.TF_ERROR and "'odom'" in resp.error_msg, resp.error_msg  # no tf2 here
    resp = ros.plan_tour(goals=GOALS, start=[-1, -1, 0])  # the request's start overrides it
    assert resp.error_code == R.NONE, resp.error_msg
    ros.start([-1.0, -1.0, 0.0])
    # an empty goals message, no goals in the request
    ros.goals(np.zeros((0, 3)))
    resp = ros.plan_tour()
    assert resp.error_code == R.NO_GOALS and resp.error_msg.startswith("no goals"), resp.error_msg
    # a bad time budget in the request
    resp = ros.plan_tour(goals=GOALS, time_budget=-1.0)
    assert resp.error_code == R.INVALID_REQUEST and "time_budget" in resp.error_msg, resp.error_msg
    # a single goal: the trivial tour (from the start to it and back)
    resp = ros.plan_tour(goals=[[4.0, 0.0, 0.0]])
    assert resp.error_code == R.NONE, resp.error_msg
    assert list(resp.order) == [0] and len(resp.leg_lengths) == 2
    # Only the good plans published a tour; every failed one published at most an empty
    # (cleared) one.
    wait_for(lambda: sum(1 for p in paths if p.poses) == 2, "the two good tours")


def test_node_unreachable_goals_fail_by_name_and_node_stays_ready(ros_factory):
    ros = ros_factory()
    walls = [conv.obstacle_to_marker(ConvexPolyhedron.box(o["box"]["min"], o["box"]["max"], "w"), "walls", i, FRAME)
             for i, o in enumerate(enclosure([6.0, 6.0, 6.0], 1.0, 0.2))]
    ros.obstacles(*walls, expect=[f"walls/{i}" for i in range(6)])
    ros.goals(np.array([[0, 0, 0], [6, 6, 6], [9, 9, 9]]))
    resp = ros.plan_tour()
    assert resp.error_code == R.UNREACHABLE and "goal 1 cannot be reached" in resp.error_msg, resp.error_msg
    ros.goals(np.array([[0, 0, 0], [9, 9, 9]]))
    assert ros.plan_tour().error_code == R.NONE


def test_a_broken_obstacles_message_does_not_kill_the_node(ros_factory, monkeypatch):
    ros = ros_factory()
    ros.obstacles(shelf_marker(), expect=["shelves/7"])
    real = conv.markers_to_updates
    calls = []

    def broken(msg: MarkerArray, frame: str, *args: Any, **kw: Any) -> Any:
        calls.append(len(msg.markers))
        if any(m.ns == "boom" for m in msg.markers):
            raise MemoryError("simulated") if len(calls) % 2 else RuntimeError("simulated")
        return real(msg, frame, *args, **kw)

    monkeypatch.setattr(conv, "markers_to_updates", broken)
    for _ in range(2):
        ros.obstacles(marker("boom", 1), marker("boom", 2, action=Marker.DELETEALL))
    wait_for(lambda: len(calls) >= 2, "the broken messages to be handled")
    assert ros.node.inputs()["obstacles"] == ["shelves/7"]  # kept as held
    ros.obstacles(marker("crate", 1, position=(10, 10, 10)), expect=["crate/1", "shelves/7"])
    ros.goals(GOALS)
    assert ros.plan_tour().error_code == R.NONE


def test_a_slow_mesh_does_not_hold_up_the_goals(ros_factory, monkeypatch):
    """Obstacles and goals have separate callback groups: while an obstacle message is
    being converted (a big mesh), goals are still taken in and plan_tour answers."""
    ros = ros_factory()
    entered, release = threading.Event(), threading.Event()
    real = conv.markers_to_updates

    def slow(msg: MarkerArray, frame: str, *args: Any, **kw: Any) -> Any:
        if any(m.ns == "slow" for m in msg.markers):
            entered.set()
            assert release.wait(TIMEOUT)
        return real(msg, frame, *args, **kw)

    monkeypatch.setattr(conv, "markers_to_updates", slow)
    try:
        ros.obstacles(marker("slow", 1, position=(10, 10, 10)))
        wait_for(entered.is_set, "the slow obstacle message")
        ros.goals(GOALS)  # taken in while the obstacle message is still being converted
        resp = ros.plan_tour()
        assert resp.error_code == R.NONE and json.loads(resp.details_json)["obstacles"] == 0, resp.error_msg
    finally:
        release.set()
    wait_for(lambda: ros.node.inputs()["obstacles"] == ["slow/1"], "the slow obstacle")


def test_huge_mesh_marker_is_taken_in(ros_factory, meshes):
    ros = ros_factory()
    m = marker("cad", 1, Marker.MESH_RESOURCE, scale=(0.5, 0.5, 0.5), position=(6.0, 6.0, 6.0))
    m.mesh_resource = "file://" + str(meshes["huge"])
    ros.obstacles(m, expect=["cad/1"])
    ros.goals(GOALS)
    resp = ros.plan_tour()
    assert resp.error_code == R.NONE, resp.error_msg


def test_verification_failure_publishes_nothing_and_saves_the_scene(ros_factory, monkeypatch, tmp_path):
    folder = tmp_path / "failures"
    ros = ros_factory(failure_dir=str(folder))
    paths = ros.latched(Path, "tour")
    ros.obstacles(shelf_marker(), expect=["shelves/7"])
    ros.publish(ros.start_pub, conv.point_to_pose_stamped([-1.0, -1.0, 0.0], FRAME))
    wait_for(lambda: ros.node.inputs()["start"] is not None, "the start")
    ros.goals(GOALS)
    monkeypatch.setattr(planner, "Verifier", FlagTour)
    resp = ros.plan_tour()
    assert resp.error_code == R.PLANNER_BUG and resp.error_msg.startswith("planner bug"), resp.error_msg
    assert "not published" in resp.error_msg and "scene saved in" in resp.error_msg
    saved = sorted(folder.glob("plan_tour_*.yaml"))
    assert len(saved) == 1 and str(saved[0]) in resp.error_msg
    s = load_scene(saved[0])
    assert np.array_equal(s.goals, GOALS) and s.start.tolist() == [-1.0, -1.0, 0.0]
    assert s.obstacle_names == ["shelves/7"] and np.allclose(s.obstacles[0].bounds, [[2, -1, -1], [3, 1, 1]])
    assert s.params.get("planning.time_budget") == 30.0 and s.warnings == []
    assert "independent fcl check" in saved[0].read_text().splitlines()[1]
    # With planning.verify off, the node's own check of the tour still refuses it.
    ros.node.set_parameters([Parameter("planning.verify", value=False)])
    resp = ros.plan_tour()
    assert resp.error_code == R.PLANNER_BUG and resp.error_msg.startswith("planner bug"), resp.error_msg
    assert len(list(folder.glob("plan_tour_*.yaml"))) == 2
    # plan_path: an empty plan, and its scene saved too
    req = GetPlan.Request()
    req.start = conv.point_to_pose_stamped(GOALS[0], FRAME)
    req.goal = conv.point_to_pose_stamped(GOALS[1], FRAME)
    real_single = planner.plan_single_path

    def flagged(*args: Any, **kwargs: Any) -> Any:
        raise VerificationError("independent fcl check failed: simulated (planner bug; please report)")

    monkeypatch.setattr(planner, "plan_single_path", flagged)
    assert ros.call(ros.path_cli, req, "plan_path").plan.poses == []
    wait_for(lambda: list(folder.glob("plan_path_*.yaml")), "the saved plan_path scene")
    assert load_scene(next(folder.glob("plan_path_*.yaml"))).goals.shape == (2, 3)
    monkeypatch.setattr(planner, "plan_single_path", real_single)
    # Back to a sound verifier: the good tour is the first and only tour ever published
    # (messages of one publisher arrive in order, so a failed tour would come first);
    # the failed plans published only empty Paths (clearing the latched tour).
    monkeypatch.setattr(planner, "Verifier", Verifier)
    resp = ros.plan_tour()
    assert resp.error_code == R.NONE, resp.error_msg
    wait_for(lambda: paths and paths[-1].poses, "the tour")
    time.sleep(0.2)
    assert [bool(p.poses) for p in paths] == [False] * (len(paths) - 1) + [True]
    pts = conv.path_to_points(paths[-1])
    assert not World([ConvexPolyhedron.box([2, -1, -1], [3, 1, 1], "s")]).segments_blocked(pts[:-1], pts[1:]).any()

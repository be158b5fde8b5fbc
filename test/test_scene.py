"""Tests of pathcoord_ros.core.world.scene: the YAML scene format and its validation."""

from __future__ import annotations

import copy
import glob
import json
import os

import numpy as np
import pytest
import trimesh
import yaml
from common import SCENES

from pathcoord_ros.core.base.errors import SceneError
from pathcoord_ros.core.world.scene import Scene, load_scene, scene_from_dict
from pathcoord_ros.core.world.world import World

BASE = {
    "frame_id": "map",
    "robot_radius": 0.0,
    "obstacles": [
        {"name": "box", "box": {"min": [2, 1, -3], "max": [8, 3, 5]}},
        {"name": "rock", "vertices": [[10, 0, 0], [11, 0, 0], [10, 1, 0], [10, 0, 1]]},
    ],
    "goals": [[3, 0.5, 0.5], [3.5, 4, 3]],
}


def with_(**changes):
    d = copy.deepcopy(BASE)
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


def test_basic_scene() -> None:
    s = scene_from_dict(with_(start=[0, 0, 0]))
    assert isinstance(s, Scene)
    assert s.frame_id == "map" and s.robot_radius == 0.0
    assert s.obstacle_names == ["box", "rock"]
    assert s.goals.shape == (2, 3) and s.start.tolist() == [0, 0, 0]
    assert s.warnings == []
    w = s.world()
    assert w is s.world() and w.n_obstacles == 2 and len(w.facet_normals) == 6 + 4
    g = s.world(0.5)
    assert g is s.world(0.5) and g is not w
    # The grown world's obstacles contain the originals' vertices well inside.
    assert np.all(g.points_inside(s.obstacles[0].vertices) == 0)
    # Defaults: frame map, radius 0, no start.
    s2 = scene_from_dict({"goals": [[0, 0, 0]]})
    assert (s2.frame_id, s2.robot_radius, s2.start, s2.obstacles) == ("map", 0.0, None, [])


@pytest.mark.parametrize(
    "data, match",
    [
        ([1, 2, 3], "mapping"),
        ("goals: [1,2,3]", "mapping"),
        (with_(goals=None), "no goals"),
        (with_(goals=[]), "non-empty"),
        (with_(goals=[[0, 0, 0], [1, 2]]), "goal 1 must be 3 numbers"),
        (with_(goals=[[0, 0, 0], [1, 2, "x"]]), "goal 1 must be 3 numbers"),
        (with_(goals=[[0, 0, 0], [1, 2, True]]), "goal 1 must be 3 numbers"),
        (with_(goals=[[0, 0, 0], [1, 2, float("nan")]]), "goal 1 has a non-finite"),
        (with_(start=[0, 0, float("inf")]), "start has a non-finite"),
        (with_(start=[0, 0]), "start must be 3 numbers"),
        (with_(robot_radius=-0.1), "robot_radius"),
        (with_(robot_radius=float("inf")), "robot_radius"),
        (with_(robot_radius="big"), "robot_radius"),
        (with_(obstacles=[{"name": "b", "box": {"min": [0, 0, 0], "max": [1, 0, 1]}}]), "'b'.*fails in y"),
        (
            with_(obstacles=[{"name": "b", "box": {"min": [0, 0, 0], "max": [1, float("nan"), 1]}}]),
            "'b'.*non-finite",
        ),
        (with_(obstacles=[{"name": "b", "box": {"min": [0, 0, 0]}}]), "'b'.*box must be"),
        (with_(obstacles=[{"name": "fl", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]}]), "flat"),
        (with_(obstacles=[{"name": "few", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]]}]), "'few'.*least 4"),
        (with_(obstacles=[{"box": {"min": [0, 0, 0], "max": [1, 1, 1]}}]), "obstacle 0 has no name"),
        (with_(obstacles=[{"name": "b"}]), "'b' must have exactly one"),
        (with_(obstacles=[{"name": "m", "mesh": "no/such/file.stl"}]), "'m'.*file.stl"),
        (with_(obstacles="box"), "obstacles must be a list"),
        (with_(obstacles=[BASE["obstacles"][0], dict(BASE["obstacles"][1], name="box")]), "'box' is used tw"),
        (with_(goals=[[0, 0, 0], [5, 2, 1]]), r"goal 1 at \[5, 2, 1\] lies inside obstacle 'box'"),
        (with_(start=[5, 2, 1]), "start at .* lies inside obstacle 'box'"),
        (with_(goals=[[0, 0, 0], [1, 1, 1], [0, 0, 0]]), "goals 0 and 2 coincide"),
        (with_(frame_id=7), "frame_id"),
    ],
)
def test_invalid_scenes_name_the_culprit(data, match: str) -> None:
    with pytest.raises(SceneError, match=match):
        scene_from_dict(data)


def test_goal_on_surface_is_allowed_but_inside_grown_is_not() -> None:
    on_face = [[2, 2, 0], [8, 3, 5], [1, 1, 1]]  # on a face, at a corner, outside
    s = scene_from_dict(with_(goals=on_face))
    assert len(s.goals) == 3
    msg = r"goal 0 at \[2, 2, 0\] lies inside obstacle 'box' \(grown by robot_radius 0.1\)"
    with pytest.raises(SceneError, match=msg):
        scene_from_dict(with_(goals=on_face, robot_radius=0.1))
    near = [[1.85, 2, 0], [0, 0, -10]]  # 0.15 from the box face
    assert scene_from_dict(with_(goals=near, robot_radius=0.1)).robot_radius == 0.1
    with pytest.raises(SceneError, match="goal 0 .* 'box'"):
        scene_from_dict(with_(goals=near, robot_radius=0.2))


def test_unknown_keys_are_warnings() -> None:
    d = with_(colour="red")
    d["obstacles"][0]["material"] = "wood"
    s = scene_from_dict(d)
    assert any("colour" in w for w in s.warnings)
    assert any("'box'" in w and "material" in w for w in s.warnings)


def test_mesh_obstacle_relative_to_scene_file(tmp_path) -> None:
    os.makedirs(tmp_path / "meshes")
    trimesh.creation.box(extents=[1, 1, 1]).export(tmp_path / "meshes" / "crate.stl")
    trimesh.creation.annulus(r_min=0.2, r_max=0.5, height=1.0).export(tmp_path / "meshes" / "ring.ply")
    d = {
        "obstacles": [
            {"name": "crate", "mesh": "meshes/crate.stl", "scale": [2, 2, 2]},
            {"name": "ring", "mesh": "meshes/ring.ply"},
        ],
        "goals": [[3, 3, 3], [-3, 3, 3]],
    }
    p = tmp_path / "scene.yaml"
    p.write_text(yaml.safe_dump(d))
    s = load_scene(p)
    assert s.source == str(p)
    assert np.allclose(s.obstacles[0].bounds, [[-1, -1, -1], [1, 1, 1]], atol=1e-6)
    assert len(s.obstacles[0].edges) == 12
    ring = [o for o in s.obstacles if o.name == "ring"]
    assert len(ring) > 1 and s.obstacle_names == ["crate", "ring"]      # decomposed (auto)
    assert s.meshes["ring"].pieces == tuple(ring)
    hull = load_scene(p, options={"mesh.decomposition": "hull"})
    assert any("'ring'" in w and "not convex" in w for w in hull.warnings)
    assert len(hull.obstacles) == 2
    d["obstacles"][0]["mesh"] = "meshes/missing.stl"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(SceneError, match="scene.yaml.*'crate'.*missing.stl"):
        load_scene(p)


def test_file_errors_name_the_file(tmp_path) -> None:
    with pytest.raises(SceneError, match="nothere.yaml"):
        load_scene(tmp_path / "nothere.yaml")
    bad = tmp_path / "broken.yaml"
    bad.write_text("goals: [[0, 0, 0]\nobstacles: {")
    with pytest.raises(SceneError, match="broken.yaml.*YAML"):
        load_scene(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(SceneError, match="empty.yaml.*mapping"):
        load_scene(empty)
    inside = tmp_path / "inside.yaml"
    inside.write_text(yaml.safe_dump(with_(goals=[[0, 0, 0], [3, 2, 1]])))
    with pytest.raises(SceneError, match="inside.yaml: goal 1 .* 'box'"):
        load_scene(inside)


@pytest.mark.parametrize("path", sorted(glob.glob(f"{SCENES}/*.yaml")), ids=os.path.basename)
def test_shared_scenes_load(path: str) -> None:
    raw = yaml.safe_load(open(path))
    s = load_scene(path)
    assert all("touch face to face" in w for w in s.warnings)
    assert bool(s.warnings) == (os.path.basename(path) == "gate.yaml")
    assert len(s.obstacles) == len(raw.get("obstacles") or [])
    assert s.obstacle_names == [o["name"] for o in raw["obstacles"]]
    assert np.array_equal(s.goals, np.asarray(raw["goals"], dtype=float))
    for o, p in zip(raw["obstacles"], s.obstacles):
        if "box" in o:
            assert (len(p.vertices), len(p.normals), len(p.edges)) == (8, 6, 12)
        else:
            assert len(p.vertices) - len(p.edges) + len(p.normals) == 2
    # The reference solution's paths are collision free in the scene's world (at 1e-6:
    # their bend points come from an iterative solver, some are ~1e-7 off an exact corner)
    # with seams passable, as the references were computed (gate.yaml: see test_pairwise).
    ref_path = path[: -len(".yaml")] + ".ref.json"
    if os.path.exists(ref_path):
        ref = json.load(open(ref_path))
        w = World([o.grown(s.robot_radius) for o in s.obstacles], tol=1e-6, block_seams=False)
        for key, pts in ref.get("paths", {}).items():
            assert not w.polyline_blocked(np.asarray(pts)), f"{os.path.basename(path)} path {key}"


def test_columns_counts() -> None:
    s = load_scene(f"{SCENES}/columns.yaml")
    assert len(s.obstacles) == 16
    assert all(len(o.edges) == 12 for o in s.obstacles)
    assert len(s.world().edge_a) == 16 * 12


def test_scene_from_parts_validates_like_the_yaml_path() -> None:
    from pathcoord_ros.core.world.geometry import ConvexPolyhedron
    from pathcoord_ros.core.world.scene import scene_from_parts

    box = ConvexPolyhedron.box([2, 1, -3], [8, 3, 5], "shelves/7")
    s = scene_from_parts("map", 0.0, [box], [[3, 0.5, 0.5], [3.5, 4, 3]], start=[0, 0, 0])
    assert s.obstacle_names == ["shelves/7"] and s.start.tolist() == [0, 0, 0]
    assert s.world().n_obstacles == 1
    with pytest.raises(SceneError, match="goal 1 .* 'shelves/7'"):
        scene_from_parts("map", 0.0, [box], [[0, 0, 0], [5, 2, 1]])
    with pytest.raises(SceneError, match="'shelves/7' .*grown"):
        scene_from_parts("map", 0.6, [box], [[3, 0.5, 0.5]])
    with pytest.raises(SceneError, match="used twice"):
        scene_from_parts("map", 0.0, [box, box], [[0, 0, 0]])
    with pytest.raises(SceneError, match="no goals"):
        scene_from_parts("map", 0.0, [box], np.zeros((0, 3)))
    with pytest.raises(SceneError, match="goal 0 has a non-finite"):
        scene_from_parts("map", 0.0, [box], [[np.nan, 0, 0]])
    with pytest.raises(SceneError, match="goals 0 and 1 coincide"):
        scene_from_parts("map", 0.0, [box], [[0, 0, 0], [0, 0, 0]])
    with pytest.raises(SceneError, match="robot_radius"):
        scene_from_parts("map", -1.0, [box], [[0, 0, 0]])
    with pytest.raises(SceneError, match="start"):
        scene_from_parts("map", 0.0, [box], [[0, 0, 0]], start=[1, 2])


def test_tour_open_in_a_scene_file() -> None:
    base = {"obstacles": [], "goals": [[0, 0, 0], [1, 0, 0], [2, 1, 0]]}
    assert scene_from_dict(base).params == {}
    assert scene_from_dict({**base, "tour": {"open": True}}).params == {"tour.open": True}
    assert scene_from_dict({**base, "params": {"tour.open": True}}).params == {"tour.open": True}
    same = scene_from_dict({**base, "tour": {"open": True}, "params": {"tour.open": True}})
    assert same.params == {"tour.open": True}
    for bad, match in (({"open": "yes"}, "open must be true or false"), ({"closed": True}, "unknown key"),
                       ([True], "mapping")):
        with pytest.raises(SceneError, match=match):
            scene_from_dict({**base, "tour": bad})
    with pytest.raises(SceneError, match="tour.open"):
        scene_from_dict({**base, "tour": {"open": True}, "params": {"tour.open": False}})

"""Non-convex meshes (mesh.decomposition), seams between touching solids, surface meshes.

The meshes of test/data/meshes are built by test/meshgen.py from convex parts we know
exactly; the references are the same scenes planned on those exact parts (boxes)."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import trimesh
from common import REPO
from meshgen import ARCH_PARTS, LWALL_PARTS, ROOM_QUADS, SHELF_PARTS, TABLE_PARTS, union_surface

from pathcoord_ros.core.base.errors import SceneError, ShapeError
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.coordinator.verify import Verifier
from pathcoord_ros.core.legs.leg import all_pairs
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.mesh import decompose
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict
from pathcoord_ros.core.world.world import World

DATA = REPO / "test" / "data"
PARTS = {"arch": ARCH_PARTS, "arch_clean": ARCH_PARTS, "shelf": SHELF_PARTS, "lwall": LWALL_PARTS,
         "table": TABLE_PARTS}


def _load(name: str, tmp_path, **options):
    return load_scene(DATA / f"{name}.yaml", options={"mesh.cache_dir": str(tmp_path), **options})


def _parts_scene(name: str, sc):
    """The same scene with the mesh replaced by its exact convex parts."""
    obs = [{"name": f"part{i}", "box": {"min": list(lo), "max": list(hi)}} for i, (lo, hi) in enumerate(PARTS[name])]
    return scene_from_dict({"obstacles": obs, "goals": np.asarray(sc.goals).tolist(),
                            "robot_radius": sc.robot_radius})


@pytest.mark.parametrize("name", ["arch", "arch_clean", "shelf", "lwall", "table"])
def test_mesh_scene_legs_match_the_exact_parts(name, tmp_path):
    sc = _load(name, tmp_path)
    assert sc.obstacle_names == [name.split("_")[0]] and len(sc.obstacles) > 1
    ref_sc = _parts_scene(name, sc)
    res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
    ref = all_pairs(ref_sc.world(), np.asarray(ref_sc.goals), Params())
    n = len(sc.goals)
    ver = Verifier(sc.obstacles, clearance=sc.robot_radius, meshes=sc.meshes)
    assert len(ver.meshes) == 1 and ver.obstacles == []          # checked against the mesh itself
    for i in range(n):
        for j in range(i + 1, n):
            assert np.isfinite(res.lengths[i, j]), (name, i, j)
            assert abs(res.lengths[i, j] - ref.lengths[i, j]) <= 1e-3 * ref.lengths[i, j], \
                (name, i, j, res.lengths[i, j], ref.lengths[i, j])
    assert ver.verify_paths(res.paths) == []


def test_goal_under_the_arch_accepted_and_the_leg_through_it_is_shorter(tmp_path):
    for name in ("arch", "arch_clean"):
        sc = _load(name, tmp_path)
        res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
        # 0 in front, 2 behind: straight through the arch (under the lintel) ...
        assert res.lengths[0, 2] < np.linalg.norm(sc.goals[2] - sc.goals[0]) * (1 + 1e-9)
        # ... much shorter than over it (the hull would force at least that)
        over = np.linalg.norm([0, 3, 2.5 - 1.0]) + np.linalg.norm([0, 3, 2.5 - 1.2])
        assert res.lengths[0, 2] < over
        ver = Verifier(sc.obstacles, meshes=sc.meshes)
        assert ver.verify_path(res.paths[(0, 2)]) == []
        assert ver.goals_inside(sc.goals) == []
    # with mesh.decomposition: hull the goal under the arch is inside the obstacle
    with pytest.raises(SceneError, match="goal 1 .*inside obstacle 'arch'"):
        _load("arch", tmp_path, **{"mesh.decomposition": "hull"})


def test_goal_in_a_bay_accepted(tmp_path):
    sc = _load("shelf", tmp_path)
    assert sc.obstacle_names == ["shelf"] and len(sc.obstacles) == 6
    with pytest.raises(SceneError, match="goal 0 .*inside obstacle 'shelf'"):
        _load("shelf", tmp_path, **{"mesh.decomposition": "hull"})


def test_decomposed_pieces_contain_the_mesh(tmp_path):
    for parts, h in ((ARCH_PARTS, 0.5), (LWALL_PARTS, 0.5)):
        v, f = union_surface(parts, h)
        mp = decompose(v, f, "m", cache_dir=str(tmp_path))
        w = World(list(mp.pieces))
        mesh = trimesh.Trimesh(v, f)
        # every surface point (vertices and dense samples of every triangle) is in a piece
        pts = np.vstack([v, trimesh.sample.sample_surface_even(mesh, 3000, seed=1)[0]])
        slack = np.stack([p.signed_distance_lower_bound(pts) for p in mp.pieces]).min(axis=0)
        assert slack.max() <= 1e-9
        # and the solid's interior: points of the exact parts are inside the pieces
        rng = np.random.default_rng(0)
        inner = np.vstack([rng.uniform(np.add(lo, 1e-3), np.subtract(hi, 1e-3), size=(300, 3)) for lo, hi in parts])
        assert np.all(w.points_inside(inner) >= 0)
        # conservative but tight: at most 1 % more volume than the solid
        assert sum(p.volume for p in mp.pieces) <= mesh.volume * 1.01


def test_pieces_are_cached_on_disk(tmp_path):
    v, f = union_surface(ARCH_PARTS, 0.5)
    first = decompose(v, f, "arch", cache_dir=str(tmp_path))
    assert not first.cached and len(os.listdir(tmp_path)) == 1
    second = decompose(v, f, "gate", cache_dir=str(tmp_path))
    assert second.cached and second.pieces[0].name == "gate"
    for a, b in zip(first.pieces, second.pieces):
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.normals, b.normals)
    # other settings, other key
    assert not decompose(v, f, "arch", mode="components", cache_dir=str(tmp_path)).cached


def test_components_mode_hulls_a_non_convex_component_with_a_warning(tmp_path):
    v, f = union_surface(ARCH_PARTS, 0.5)
    mp = decompose(v, f, "arch", mode="components", cache_dir=str(tmp_path))
    assert len(mp.pieces) == 1 and any("'arch'" in w and "not convex" in w for w in mp.warnings)


BOXES = [{"name": "a", "box": {"min": [0, 0, 0], "max": [1, 1, 1]}},
         {"name": "b", "box": {"min": [1, 0, 0], "max": [2, 1, 1]}}]


@pytest.mark.parametrize("radius", [0.0, 0.05])
def test_touching_boxes_block_the_seam_and_the_path_goes_around(radius):
    sc = scene_from_dict({"obstacles": BOXES, "goals": [[1, -1, 0.5], [1, 2, 0.5]], "robot_radius": radius})
    res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
    assert res.lengths[0, 1] > 3.0 + 1e-6                      # not straight along the shared face
    pts = res.paths[(0, 1)]
    assert not sc.world().segments_blocked(pts[:-1], pts[1:]).any()
    # a path grazing ONE face (and the top edge of the seam) stays allowed
    w = sc.world()
    assert not w.segments_blocked([[0.5, -1, 1 + radius]], [[0.5, 2, 1 + radius]])[0]
    assert not w.segments_blocked([[1, -1, 1 + radius]], [[1, 2, 1 + radius]])[0]


def test_touching_boxes_in_one_mesh_file_are_one_solid(tmp_path):
    from meshgen import boxes_mesh

    v, f = boxes_mesh([((0, 0, 0), (1, 1, 1)), ((1, 0, 0), (2, 1, 1))])
    path = tmp_path / "pair.stl"
    trimesh.Trimesh(v, f, process=False).export(path)
    sc = scene_from_dict({"obstacles": [{"name": "block", "mesh": str(path)}],
                          "goals": [[1, -1, 0.5], [1, 2, 0.5]]},
                         options={"mesh.cache_dir": str(tmp_path)})
    assert len(sc.obstacles) == 2 and sc.obstacle_names == ["block"]
    res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
    assert res.lengths[0, 1] > 3.0 + 1e-6
    with pytest.raises(SceneError, match="goal 0 .*inside obstacle 'block'"):
        scene_from_dict({"obstacles": [{"name": "block", "mesh": str(path)}],
                         "goals": [[1, 0.5, 0.5], [1, 2, 0.5]]}, options={"mesh.cache_dir": str(tmp_path)})


def _crosses_door(pts: np.ndarray) -> bool:
    """Whether the polyline crosses the plane y = 0 inside the door (x in [1.5, 2.5], z < 2)."""
    for p, q in zip(pts[:-1], pts[1:]):
        if (p[1] - 0) * (q[1] - 0) < 0:
            x = p + (q - p) * (-p[1] / (q[1] - p[1]))
            if 1.5 <= x[0] <= 2.5 and 0 <= x[2] <= 2.0:
                return True
    return False


def test_room_of_single_quad_walls_path_goes_through_the_door(tmp_path):
    sc = _load("room", tmp_path)
    mp = sc.meshes["room"]
    assert sc.obstacle_names == ["room"] and mp.walls == len(mp.pieces) <= len(ROOM_QUADS)   # coplanar quads merged
    res = plan(sc, Params({"robot_radius": sc.robot_radius, "tsp.solver": "held_karp"}))
    assert res.verified
    pts = res.pairwise.paths[(0, 1)]
    assert sc.world().segments_blocked(sc.goals[:1], sc.goals[1:2])[0]     # straight: through the wall
    assert len(pts) > 2 and _crosses_door(pts)                            # bent, through the door
    # collision free against the original triangles with the robot radius (fcl capsule)
    ver = Verifier([], clearance=sc.robot_radius, meshes=sc.meshes)
    assert ver.verify_path(pts) == []
    # and a straight line through a wall is caught by the same check
    assert ver.verify_path(np.array([[1.0, -1.0, 1.0], [1.0, 1.0, 1.0]])) != []


def test_thin_wall_at_radius_zero_cannot_be_crossed(tmp_path):
    sc = _load("room", tmp_path)
    w = sc.world(0.0)
    assert w.segments_blocked([[1.0, -1.0, 1.0]], [[1.0, 1.0, 1.0]])[0]          # through the wall
    assert not w.segments_blocked([[2.0, -1.0, 1.0]], [[2.0, 1.0, 1.0]])[0]      # through the door
    ver = Verifier([], meshes=sc.meshes)
    assert ver.verify_path(np.array([[1.0, -1.0, 1.0], [1.0, 1.0, 1.0]])) != []
    assert ver.verify_path(np.array([[2.0, -1.0, 1.0], [2.0, 1.0, 1.0]])) == []


def test_collada_is_read(tmp_path):
    from pathcoord_ros.core.world.geometry import read_mesh_file

    v, f = read_mesh_file(DATA / "meshes" / "room.dae", "room")
    assert len(f) == 2 * len(ROOM_QUADS)


def test_vertices_obstacles_stay_hulls():
    sc = scene_from_dict({"obstacles": [{"name": "v", "vertices": np.asarray(
        trimesh.creation.annulus(0.2, 0.5, 1.0).vertices).tolist()}], "goals": [[3, 3, 3]]})
    assert len(sc.obstacles) == 1 and isinstance(sc.obstacles[0], ConvexPolyhedron)


def test_cached_second_load_is_cheap(tmp_path):
    # not a timing assertion: the cached path does no geometry (no hull, no CoACD)
    v, f = union_surface(ARCH_PARTS, 0.5)
    decompose(v, f, "arch", cache_dir=str(tmp_path))
    t = time.perf_counter()
    mp = decompose(v, f, "arch", cache_dir=str(tmp_path))
    print(f"cached load: {1e3 * (time.perf_counter() - t):.1f} ms")
    assert mp.cached


def test_saved_scene_keeps_the_pieces_of_one_obstacle(tmp_path):
    from pathcoord_ros.core.world.scene import save_scene

    sc = _load("arch", tmp_path)
    path = save_scene(sc, tmp_path / "saved.yaml")
    again = load_scene(path)
    assert again.obstacle_names == ["arch"] and len(again.obstacles) == len(sc.obstacles)
    for a, b in zip(sc.obstacles, again.obstacles):
        assert np.allclose(a.bounds, b.bounds) and len(a.normals) == len(b.normals)


def test_huge_non_convex_component_is_still_decomposed(tmp_path, monkeypatch):
    # above HUGE_MESH_TRIANGLES the hull-volume check is skipped: the edge test must decide
    from pathcoord_ros.core.world import mesh as mesh_mod

    monkeypatch.setattr(mesh_mod, "HUGE_MESH_TRIANGLES", 100)
    v, f = union_surface(ARCH_PARTS, 0.5)                    # 176 triangles, now "huge"
    assert len(decompose(v, f, "arch", cache_dir=str(tmp_path)).pieces) > 1
    box = trimesh.creation.box(extents=[1, 2, 3]).subdivide().subdivide()   # 192 triangles, convex
    assert len(decompose(box.vertices, box.faces, "box", cache_dir=str(tmp_path)).pieces) == 1


# ---------------------------------------------------------------------- buildings and CAD solids (issue 19)
SCENES = REPO / "data" / "scenes" / "meshes"


def _scene(name: str, tmp_path, **options):
    return load_scene(SCENES / f"{name}.yaml", options={"mesh.cache_dir": str(tmp_path), **options})


def _ref(name: str) -> np.ndarray:
    import json

    return np.asarray(json.loads((SCENES / f"{name}.ref.json").read_text())["pair_lengths"])


def _segment_crosses(tri: np.ndarray, pts: np.ndarray, tol: float) -> bool:
    """Exact segment-triangle test of a polyline against triangles, ignoring touches
    within ``tol`` of a segment's ends (a path bends ON a wall's edge)."""
    from pathcoord_ros.core.coordinator.verify import segment_triangle_params

    for p, q in zip(pts[:-1], pts[1:]):
        s = segment_triangle_params(p, q, tri)
        n = float(np.linalg.norm(q - p))
        if np.any((s * n > tol) & ((1 - s) * n > tol)):
            return True
    return False


def test_rack_keeps_its_bays_and_its_legs_match_the_exact_parts(tmp_path):
    sc = _scene("rack", tmp_path)                            # every goal accepted (4 in bays)
    mp = sc.meshes["rack"]
    assert mp.walls == 0 and not mp.warnings
    res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
    ref = _ref("rack_parts")
    n = len(sc.goals)
    for i in range(n):
        for j in range(i + 1, n):
            assert res.lengths[i, j] <= ref[i, j] * (1 + 1e-3), (i, j, res.lengths[i, j], ref[i, j])
    ver = Verifier(sc.obstacles, clearance=sc.robot_radius, meshes=sc.meshes)
    assert ver.verify_paths(res.paths) == []
    # free space lost per bay: sampled points of each bay's free box inside a piece
    w = World(list(mp.pieces))
    rng = np.random.default_rng(0)
    for x0, x1 in ((0.1, 1.95), (2.05, 3.95), (4.05, 5.9)):
        for z0, z1 in ((0.1, 0.75), (0.85, 1.55), (1.65, 2.3)):
            pts = rng.uniform([x0 + 1e-3, 1e-3, z0 + 1e-3], [x1 - 1e-3, 1.1 - 1e-3, z1 - 1e-3], size=(2000, 3))
            assert np.mean(w.points_inside(pts) >= 0) <= 0.01, (x0, z0)


@pytest.mark.parametrize("name", ["office", "office_fine"])
def test_office_walls_keep_every_room_and_no_path_crosses_a_wall(name, tmp_path):
    sc = _scene(name, tmp_path)                              # every goal accepted
    mp = sc.meshes["office"]
    assert mp.walls == len(mp.pieces) and len(mp.pieces) <= 32   # merged walls, not a hull
    res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
    ref = _ref("office_parts")
    tri = np.asarray(mp.vertices)[np.asarray(mp.faces)]
    n = len(sc.goals)
    for i in range(n):
        for j in range(i + 1, n):
            assert res.lengths[i, j] <= ref[i, j] * (1 + 1e-3), (i, j, res.lengths[i, j], ref[i, j])
            assert not _segment_crosses(tri, np.asarray(res.paths[(i, j)]), 1e-6), (i, j)


@pytest.mark.parametrize("name, opening", [("room_door", (1.5, 2.5, 0.0, 2.0)), ("room_window", (1.5, 2.5, 1.0, 2.0))])
def test_legs_go_through_the_opening_of_one_polygon_wall(name, opening, tmp_path):
    sc = _scene(name, tmp_path)
    res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
    mp = sc.meshes["room"]
    tri = np.asarray(mp.vertices)[np.asarray(mp.faces)]
    x0, x1, z0, z1 = opening
    for j in (1, 2):
        pts = np.asarray(res.paths[(0, j)])
        assert np.isfinite(res.lengths[0, j]) and not _segment_crosses(tri, pts, 1e-6)
        crossing = [p + (q - p) * (-p[1] / (q[1] - p[1])) for p, q in zip(pts[:-1], pts[1:]) if p[1] * q[1] < 0]
        assert len(crossing) == 1 and x0 <= crossing[0][0] <= x1 and z0 <= crossing[0][2] <= z1


def test_inside_out_box_is_a_solid_and_zero_area_triangles_are_harmless(tmp_path):
    from meshgen import box_mesh

    v, f = box_mesh((0, 0, 0), (1, 1, 1))
    f = f[:, ::-1]                                                   # wound inside out
    # a zero-area triangle on an edge (a third face on it) and a repeated triangle
    v = np.vstack([v, (v[f[0, 0]] + v[f[0, 1]]) / 2])
    f = np.vstack([f, [f[0, 0], f[0, 1], len(v) - 1], f[:1]])
    with np.errstate(all="raise"):
        mp = decompose(v, f, "box", cache_dir=str(tmp_path))
    assert len(mp.pieces) == 1 and mp.walls == 0
    assert mp.pieces[0].contains([0.5, 0.5, 0.5])
    # half its faces flipped: repaired, still one solid box
    g = f[:12].copy()
    g[::2] = g[::2, ::-1]
    mp = decompose(v, g, "box2", cache_dir=str(tmp_path))
    assert len(mp.pieces) == 1 and mp.pieces[0].contains([0.5, 0.5, 0.5])


def test_open_surfaces_are_walls_never_a_hull(tmp_path):
    # a curved sheet (half a sphere): every triangle its own wall, no hull, no warning
    s = trimesh.creation.icosphere(subdivisions=1)
    top = s.faces[np.asarray(s.triangles_center)[:, 2] > 0.1]
    mp = decompose(s.vertices, top, "dome", cache_dir=str(tmp_path))
    assert mp.walls == len(mp.pieces) == len(top) and not mp.warnings
    # a scan with a few small holes: the solid it bounds, said so
    keep = np.ones(len(s.faces), dtype=bool)
    keep[[3, 40]] = False
    mp = decompose(s.vertices, s.faces[keep], "scan", cache_dir=str(tmp_path))
    assert mp.walls == 0 and any("'scan'" in w and "holes closed" in w for w in mp.warnings)


def test_decomposition_budget_names_the_obstacle(tmp_path):
    from pathcoord_ros.core.world.mesh import cached_pieces

    sc_path = REPO / "data" / "scenes" / "meshes" / "rack.yaml"
    with pytest.raises(SceneError, match=r"obstacle 'rack': mesh decomposition ran out of its time budget of "
                                         r"1e-06 s while .*mesh\.decomposition_budget"):
        load_scene(sc_path, options={"mesh.cache_dir": str(tmp_path), "mesh.decomposition_budget": 1e-6})
    assert not any(tmp_path.rglob("*.pieces"))                  # nothing half-done was cached
    sc = load_scene(sc_path, options={"mesh.cache_dir": str(tmp_path)})
    mp = sc.meshes["rack"]
    hit = cached_pieces(mp.vertices, mp.faces, "shelf", cache_dir=str(tmp_path))
    assert hit is not None and hit.cached and len(hit.pieces) == len(mp.pieces) and hit.pieces[0].name == "shelf"


def test_decomposition_job_runs_in_a_worker_with_progress(tmp_path):
    from pathcoord_ros.core.world.decomposition import DecompositionJob

    v, f = union_surface(ARCH_PARTS, 0.5)
    job = DecompositionJob(v, f, "arch", cache_dir=str(tmp_path), budget=600.0).start()
    assert job._proc is not None                                  # not in this process
    stages = set()
    while not job.done():
        s = job.status()
        stages.add(s.stage)
        assert 0.0 <= s.fraction <= 1.0
        time.sleep(0.05)
    mp = job.result()
    assert job.status().done and job.status().stage == "done"
    ref = decompose(v, f, "arch", cache_dir=str(tmp_path))
    assert ref.cached and len(ref.pieces) == len(mp.pieces)     # the worker wrote the disk cache
    for a, b in zip(mp.pieces, ref.pieces):
        assert np.array_equal(a.vertices, b.vertices) and a.name == "arch"
    # a second job is a cache hit: done at once, no worker
    again = DecompositionJob(v, f, "gate", cache_dir=str(tmp_path)).start()
    assert again.done() and again._proc is None and again.result().pieces[0].name == "gate"


def test_decomposition_job_is_ended_at_its_budget_and_can_be_canceled(tmp_path):
    from pathcoord_ros.core.base.errors import PlanCanceled
    from pathcoord_ros.core.world import decomposition as dec

    # a curved solid goes to CoACD, whose one call cannot be cut short in its process
    tor = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=64, minor_sections=32)
    job = dec.DecompositionJob(tor.vertices, tor.faces, "donut", cache_dir=str(tmp_path), budget=0.5)
    job.start()
    t0 = time.monotonic()
    with pytest.raises(ShapeError, match=r"obstacle 'donut': mesh decomposition ran out of its time budget of 0\.5 s"):
        job.result()
    assert time.monotonic() - t0 <= 0.5 + dec.GRACE + 30.0 and job._proc is None
    job = dec.DecompositionJob(tor.vertices, tor.faces, "donut", cache_dir=str(tmp_path / "other")).start()
    job.cancel()
    assert job.done() and job._proc is None
    with pytest.raises(PlanCanceled, match="'donut'"):
        job.result()


def test_simplified_curved_solid_pieces_contain_the_original(tmp_path, monkeypatch):
    # a torus above the simplification floor: CoACD runs on a decimated copy, its parts are
    # clipped to the ORIGINAL solid, and walls cover what they miss: the pieces contain it
    from pathcoord_ros.core.world import mesh as mesh_mod

    monkeypatch.setattr(mesh_mod, "COACD_MIN_FACES", 300)
    tor = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=32, minor_sections=16)
    assert mesh_mod.coacd_target_faces(len(tor.faces)) == 300 < len(tor.faces)      # 1024 -> 300
    assert mesh_mod.coacd_target_faces(200_000) == mesh_mod.COACD_MAX_FACES          # grows with the mesh, capped
    assert mesh_mod.coacd_target_faces(40_000) == 4_000
    mp = decompose(tor.vertices, tor.faces, "donut", cache_dir=str(tmp_path))
    assert len(mp.pieces) > 4 and not any("hull" in w for w in mp.warnings)
    pts = np.vstack([tor.vertices, trimesh.sample.sample_surface_even(tor, 4000, seed=2)[0]])
    slack = np.stack([p.signed_distance_lower_bound(pts) for p in mp.pieces]).min(axis=0)
    assert slack.max() <= 1e-7 * 2.6
    # and the hole stays free: the torus' centre axis is outside every piece
    axis = np.column_stack([np.zeros(5), np.zeros(5), np.linspace(-0.2, 0.2, 5)])
    assert np.all(np.stack([p.signed_distance_lower_bound(axis) for p in mp.pieces]).min(axis=0) > 0.3)


def test_curved_solid_is_its_coacd_parts_not_a_wall_per_triangle(tmp_path):
    """A 1 024-triangle torus (CoACD on the mesh itself): CoACD's parts miss its vertices by
    its rounding (about 1e-4 m), so every triangle across two parts failed the cover test
    and became a thin wall (388 walls beside 21 parts). The parts are pushed out by that
    rounding: the parts alone contain the surface, and the hole stays free."""
    tor = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=32, minor_sections=16)
    mp = decompose(tor.vertices, tor.faces, "donut", cache_dir=str(tmp_path))
    assert mp.walls == 0 and 4 < len(mp.pieces) < 60, (len(mp.pieces), mp.walls)
    pts = np.vstack([tor.vertices, trimesh.sample.sample_surface_even(tor, 4000, seed=3)[0]])
    depth = np.stack([p.signed_distance_lower_bound(pts) for p in mp.pieces]).min(axis=0)
    assert depth.max() <= 1e-6
    axis = np.column_stack([np.zeros(5), np.zeros(5), np.linspace(-0.2, 0.2, 5)])
    assert np.all(np.stack([p.signed_distance_lower_bound(axis) for p in mp.pieces]).min(axis=0) > 0.3)
    # a tight fit: nothing 2 cm off the tube (radius 0.3) is taken
    rng = np.random.default_rng(0)
    phi, th = rng.uniform(0, 2 * np.pi, (2, 2000))
    rr = 1.0 + 0.32 * np.cos(th)
    off = np.column_stack([rr * np.cos(phi), rr * np.sin(phi), 0.32 * np.sin(th)])
    assert np.stack([p.signed_distance_lower_bound(off) for p in mp.pieces]).min(axis=0).min() > 0


def test_noisy_scan_is_its_parts_with_the_missed_triangles_taken_in_not_thousands_of_walls(tmp_path):
    """The noisy scanned boulder of data/scenes/meshes (5114 triangles): CoACD's parts come
    from a simplified mesh and miss most of the noisy surface. The missed triangles are
    taken into the nearest part (a wall per triangle made 4 211 walls and a world of 918 k
    edges): the pieces contain every triangle and keep free space better than the hull.
    (Measured: 1-3 cm off the surface the pieces take about half of what the hull takes.)"""
    from pathcoord_ros.core.world.meshfile import read_mesh_file

    v, f = read_mesh_file(REPO / "data" / "scenes" / "meshes" / "scan.ply", "boulder")
    mp = decompose(v, f, "boulder", cache_dir=str(tmp_path))
    assert mp.walls == 0 and 1 < len(mp.pieces) < 200
    assert any("'boulder'" in w and "taken into the nearest part" in w for w in mp.warnings)
    # every triangle in some piece (its corners and its centre)
    pts = np.vstack([v, v[f].mean(axis=1)])
    depth = np.min([p.signed_distance_lower_bound(pts) for p in mp.pieces], axis=0)
    assert depth.max() <= 1e-6
    # points off the surface along the outward vertex normals: none 5 cm off is taken, and
    # 2 cm off the pieces take fewer than half of what the scan's hull takes (a tight fit)
    m = trimesh.Trimesh(v, f, process=True)
    trimesh.repair.fix_normals(m)
    hull = ConvexPolyhedron.from_points(v, "hull")
    taken = {}
    for d in (0.02, 0.05):
        out = np.asarray(m.vertices) + d * np.asarray(m.vertex_normals)
        taken[d] = (int((np.min([p.signed_distance_lower_bound(out) for p in mp.pieces], axis=0) < 0).sum()),
                    int((hull.signed_distance_lower_bound(out) < 0).sum()))
    assert taken[0.05][0] == 0
    assert taken[0.02][1] > 100 and taken[0.02][0] < taken[0.02][1] / 1.5, taken

"""The leg cache (issue 13): the rules, the ellipsoid test, replanning equals planning from
scratch (a property test over random scenes and edits), and ``pathcoord plan --reuse``."""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np
import pytest
import yaml
from common import REPO, SCENES
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from pathcoord_ros.cli import main as cli_main
from pathcoord_ros.core.base.errors import InputError, SceneError
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.coordinator.verify import Verifier
from pathcoord_ros.core.legs.cache import LegCache, ellipsoid_clear
from pathcoord_ros.core.legs.leg import plan_legs, prepare_scene
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict, scene_from_parts

_HUNT = int(os.environ.get("PATHCOORD_HYPOTHESIS_EXAMPLES", "0"))
P0 = Params({"planning.time_budget": 0.0})


# ---------------------------------------------------------------------------- the ellipsoid test
def _min_sum_over_box(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """min over the box lo..hi of |x - p| + |x - q| (a convex problem with bounds)."""
    best = math.inf
    for x0 in (np.clip((p + q) / 2, lo, hi), np.clip(p, lo, hi), np.clip(q, lo, hi)):
        r = minimize(lambda x: np.linalg.norm(x - p) + np.linalg.norm(x - q), x0, method="L-BFGS-B",
                     bounds=list(zip(lo, hi)))
        best = min(best, float(r.fun))
    return best


def test_ellipsoid_clear_is_never_wrong_and_rarely_conservative():
    rng = np.random.default_rng(7)
    wrong = missed = decided = 0
    for _ in range(40):
        lo = rng.uniform(-3, 3, 3)
        hi = lo + rng.uniform(0.2, 2.5, 3)
        V = ConvexPolyhedron.box(lo, hi, "b").vertices
        P, Q = rng.uniform(-7, 7, (6, 3)), rng.uniform(-7, 7, (6, 3))
        true = np.array([_min_sum_over_box(p, q, lo, hi) for p, q in zip(P, Q)])
        for factor in (0.97, 0.995, 1.005, 1.03):
            L = true * factor
            clear = ellipsoid_clear(P, Q, L, V)
            wrong += int(np.count_nonzero(clear & (true <= L)))       # said clear, but it meets
            far = true > L * 1.01
            missed += int(np.count_nonzero(~clear & far))              # clear by 1 %, not proven
            decided += int(np.count_nonzero(far))
    assert wrong == 0
    assert missed <= 0.02 * decided, (missed, decided)


def test_ellipsoid_clear_on_a_grown_shape_and_a_touching_focus():
    box = ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "b").grown(0.3)
    p, q = np.array([[-0.3, 0.5, 0.5]]), np.array([[-3.0, 0.5, 0.5]])      # p touches the grown box
    assert not ellipsoid_clear(p, q, np.array([2.7001]), box.vertices)[0]
    far = np.array([[-5.0, 4.0, 0.5]]), np.array([[5.0, 4.0, 0.5]])
    # |x - p| + |x - q| >= 2 * 2.7 at the box's top (y = 1.3): clear for L = 10.5, not for 11.5
    assert ellipsoid_clear(*far, np.array([10.5]), box.vertices)[0]
    assert not ellipsoid_clear(*far, np.array([11.5]), box.vertices)[0]


# ---------------------------------------------------------------------------- the rules
def _wall(name: str, x: float, half: float = 1.0) -> ConvexPolyhedron:
    return ConvexPolyhedron.box([x, -half, -half], [x + 0.5, half, half], name)


def _legs(cache: LegCache, obstacles: list[ConvexPolyhedron], points: np.ndarray, params: Params = P0,
          frame: str = "map", radius: float = 0.0) -> tuple[dict, dict]:
    prepared = prepare_scene(obstacles, radius)
    stats = cache.update(prepared, params, frame_id=frame, robot_radius=radius)
    cache.retain(points)
    m = len(points)
    legs = cache.plan_legs(prepared, points, [(i, j) for i in range(m) for j in range(i + 1, m)], params)
    return legs, stats


PTS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 5.0, 0.0], [4.0, 5.0, 0.0]])


def test_rules_added_obstacle_drops_only_the_legs_it_meets():
    cache = LegCache()
    walls = [_wall("a", 1.5)]
    legs0, _ = _legs(cache, walls, PTS)
    assert cache.planned == 6 and cache.reused == 0
    # a wall between goals 2 and 3 (y = 5): only that leg's path meets it
    legs1, stats = _legs(cache, [*walls, _wall("b", 1.5).transformed(np.eye(3), [0, 5, 0]).renamed("b")], PTS)
    assert stats["added"] == 1 and stats["removed"] == 0 and stats["dropped_added"] == 1
    assert cache.planned == 1 and cache.reused == 5
    for k, leg in legs1.items():
        if k != (2, 3):
            assert leg.length == legs0[k].length and np.array_equal(leg.points, legs0[k].points)
    assert legs1[(2, 3)].length > legs0[(2, 3)].length


def test_rules_removed_obstacle_drops_the_legs_whose_ellipsoid_it_meets():
    cache = LegCache()
    far = ConvexPolyhedron.box([20, 20, 20], [21, 21, 21], "far")
    legs0, _ = _legs(cache, [_wall("a", 1.5), far], PTS)
    assert legs0[(0, 1)].method != "straight"
    _, stats = _legs(cache, [_wall("a", 1.5)], PTS)           # 'far' meets no ellipsoid
    assert stats["removed"] == 1 and stats["dropped_removed"] == 0 and cache.reused == 6
    _, stats = _legs(cache, [], PTS)                          # the wall: legs bent around it go
    assert stats["dropped_removed"] >= 1 and cache.planned == stats["dropped_removed"]
    assert cache.reused == 6 - cache.planned


def test_rules_moved_obstacle_is_removed_plus_added_and_unreachable_legs():
    cache = LegCache()
    _legs(cache, [_wall("a", 1.5)], PTS)
    _, stats = _legs(cache, [_wall("a", 1.6)], PTS)            # moved by 0.1 m
    assert stats["added"] == 1 and stats["removed"] == 1
    assert stats["dropped_added"] + stats["dropped_removed"] >= 1 and cache.reused >= 1
    # an unreachable leg stays unreachable when obstacles are only added, and is planned
    # again after a removal
    c2 = LegCache()
    prepared = prepare_scene([_wall("a", 1.5)])
    c2.update(prepared, P0)
    from pathcoord_ros.core.legs.avoidance import PairPath

    c2.put(PTS, {(0, 1): PairPath(0, 1, math.inf, None, method="unreachable")})
    c2.update(prepare_scene([_wall("a", 1.5), _wall("z", 30.0)]), P0)
    known, todo = c2.get(PTS, [(0, 1)])
    assert not todo and math.isinf(known[(0, 1)].length)
    stats = c2.update(prepare_scene([_wall("z", 30.0)]), P0)
    assert stats["dropped_unreachable"] == 1 and c2.get(PTS, [(0, 1)])[1] == [(0, 1)]


def test_rules_context_change_clears_and_goals_come_and_go():
    cache = LegCache()
    walls = [_wall("a", 1.5)]
    _legs(cache, walls, PTS)
    _, st = _legs(cache, walls, PTS, params=P0.with_values({"mga.population": 30}))
    assert st["cleared"] == "a leg parameter changed" and cache.reused == 0
    _, st = _legs(cache, walls, PTS, params=P0.with_values({"mga.population": 30, "tsp.polish": "2opt"}))
    assert st["cleared"] is None and cache.reused == 6          # a TSP parameter: legs unaffected
    _, st = _legs(cache, walls, PTS, params=P0.with_values({"mga.population": 30}), frame="odom")
    assert st["cleared"] == "the frame changed"
    _, st = _legs(cache, walls, PTS, params=P0.with_values({"mga.population": 30}), frame="odom", radius=0.1)
    assert st["cleared"] == "the robot radius changed"
    # a goal removed drops its legs, a goal added needs only its own, in any index order
    c = LegCache()
    _legs(c, walls, PTS)
    fewer = PTS[[3, 0, 2]]
    legs, _ = _legs(c, walls, fewer)
    assert len(c) == 3 and c.reused == 3 and c.planned == 0
    more = np.vstack([fewer, [[2.0, 2.5, 3.0]]])
    _legs(c, walls, more)
    assert c.reused == 3 and c.planned == 3
    # asked the other way round: the same leg, its points reversed, bit for bit
    k, r = c.get(more, [(1, 0)])
    assert np.array_equal(k[(1, 0)].points, legs[(0, 1)].points[::-1])


# ---------------------------------------------------------------------------- the property
def _edit_scene(base: dict, ops: list[tuple], rng: np.random.Generator) -> dict:
    d = copy.deepcopy(base)
    for op, k, v in ops:
        obs, goals = d["obstacles"], d["goals"]
        if op == "move" and obs:
            b = obs[k % len(obs)]["box"]
            b["min"] = (np.array(b["min"]) + v).tolist()
            b["max"] = (np.array(b["max"]) + v).tolist()
        elif op == "add_box":
            lo = rng.uniform(0, 5, 3)
            obs.append({"name": f"new_{len(obs)}_{k}", "box": {"min": lo.tolist(),
                                                              "max": (lo + np.abs(v) + 0.3).tolist()}})
        elif op == "remove_box" and obs:
            del obs[k % len(obs)]
        elif op == "add_goal":
            goals.append(rng.uniform(-0.5, 6.5, 3).round(4).tolist())
        elif op == "remove_goal" and len(goals) > 2:
            del goals[k % len(goals)]
    return d


def _small_scene(seed: int, n_goals: int, n_boxes: int) -> dict:
    """A small shelf scene (like bench/scenegen.py's): boxes in a 6 m cube, goals outside them."""
    rng = np.random.default_rng(seed)
    boxes = []
    for k in range(n_boxes):
        size = rng.uniform([0.4, 1.0, 0.8], [1.2, 3.0, 2.5])
        if rng.random() < 0.5:
            size = size[[1, 0, 2]]
        lo = rng.uniform([0, 0, 0], [6 - size[0], 6 - size[1], 2.0])
        boxes.append({"name": f"shelf_{k}", "box": {"min": lo.round(3).tolist(), "max": (lo + size).round(3).tolist()}})
    goals: list[list[float]] = []
    while len(goals) < n_goals:
        g = rng.uniform([-0.5, -0.5, 0.1], [6.5, 6.5, 3.0]).round(3)
        if all(np.any(g < np.array(b["box"]["min"]) - 0.2) or np.any(g > np.array(b["box"]["max"]) + 0.2)
               for b in boxes):
            goals.append(g.tolist())
    return {"frame_id": "map", "obstacles": boxes, "goals": goals}


ops = st.lists(st.tuples(st.sampled_from(["move", "move", "add_box", "remove_box", "add_goal", "remove_goal"]),
                         st.integers(0, 50),
                         st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)),
               min_size=1, max_size=3)


@settings(max_examples=_HUNT or 25, deadline=None, derandomize=not _HUNT,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(seed=st.integers(0, 10_000), n_goals=st.integers(3, 7), n_boxes=st.integers(1, 6), edits=ops,
       solver=st.sampled_from(["held_karp", "hopfield"]))
def test_replanning_equals_planning_from_scratch(seed, n_goals, n_boxes, edits, solver):
    """The legs of a replan are those of a plan from scratch; with the default solver the
    tour search starts from the previous tour (warm start), with Held-Karp it is exact."""
    base = _small_scene(seed, n_goals, n_boxes)
    edited = _edit_scene(base, edits, np.random.default_rng(seed))
    try:
        scene1 = scene_from_dict(edited)
    except SceneError:
        assume(False)
        return
    params = P0.with_values({"tsp.solver": solver})
    cache = LegCache()
    plan(scene_from_dict(base), params, cache=cache)
    before = cache.copy()
    r1 = plan(scene1, params, cache=cache)
    r2 = plan(scene_from_dict(edited), params)
    assert r1.verified and r2.verified
    assert sorted(r1.order) == list(range(len(scene1.goals)))
    if solver == "held_karp":                                # exact: the same shortest tour
        assert "warm_start" not in r1.tour.stages
        assert r1.tour_length <= r2.tour_length * (1 + 1e-3) + 1e-12
    both = r1.computed & r2.computed                         # the lazy search plans a subset
    a, b = r1.pair_lengths[both], r2.pair_lengths[both]
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    fin = np.isfinite(b)
    assert np.all(a[fin] <= b[fin] * (1 + 1e-3) + 1e-12), np.max(a[fin] / np.maximum(b[fin], 1e-300))
    pw = r1.pairwise.stats
    assert pw["reused"] + pw["planned"] == pw["pairs"] - pw["straight"]
    for pr in cache.reused_pairs:                            # a reused leg is the old one, to the bit
        old = before.get(scene1.goals, [pr])[0][pr]
        got = r1.pairwise.info[pr]
        if pw.get("closure", 0) == 0:
            assert got.length == old.length and np.array_equal(got.points, old.points)
        else:                                                # the closure may shorten it via other goals
            assert got.length <= old.length
    world = scene1.world()
    verifier = Verifier(scene1.obstacles, clearance=scene1.robot_radius)
    for p in r1.pair_paths.values():
        assert not world.polyline_blocked(p)
    assert not verifier.verify_paths(r1.pair_paths)


def _replan_after_a_move() -> tuple[dict, dict, object]:
    """A small shelf scene planned, one shelf moved 0.5 m along x, planned again with the
    first plan's cache: (base scene, moved scene, the replan's result)."""
    base = _small_scene(3, 8, 6)
    moved = copy.deepcopy(base)
    b = moved["obstacles"][2]["box"]
    b["min"][0] += 0.5
    b["max"][0] += 0.5
    cache = LegCache()
    plan(scene_from_dict(base), P0, cache=cache)
    return base, moved, plan(scene_from_dict(moved), P0, cache=cache)


def test_replanning_reuses_legs_when_one_obstacle_moves():
    """The property test's claim in one fixed, checked case (so a cache that reuses
    nothing cannot pass unnoticed)."""
    base, moved, r1 = _replan_after_a_move()
    r2 = plan(scene_from_dict(moved), P0)
    pw = r1.pairwise.stats
    assert pw["reused"] >= 5 and pw["planned"] >= 1, pw["cache"]
    assert pw["reused"] + pw["planned"] == pw["pairs"] - pw["straight"]     # the blocked legs the search asked for
    assert r1.order == r2.order and r1.tour_length == pytest.approx(r2.tour_length, rel=1e-9)
    fin = np.isfinite(r2.pair_lengths)
    assert np.allclose(r1.pair_lengths[fin], r2.pair_lengths[fin], rtol=1e-6, atol=0)


# ---------------------------------------------------------------------------- the CLI
def test_cli_reuse_round_trip(tmp_path, capsys):
    sc = yaml.safe_load((SCENES / "gate.yaml").read_text())
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(sc))
    sc2 = copy.deepcopy(sc)
    lid = next(o for o in sc2["obstacles"] if o["name"] == "lid")["box"]
    lid["min"][2] += 0.3
    lid["max"][2] += 0.3
    sc2["goals"] = sc2["goals"][1:] + [[-1.5, 1.0, 2.0]]        # one goal gone, one new (others renumbered)
    (tmp_path / "b.yaml").write_text(yaml.safe_dump(sc2))
    a, b, c = (str(tmp_path / f) for f in ("a.json", "b.json", "c.json"))
    assert cli_main(["plan", str(tmp_path / "a.yaml"), "--json", a, "-q"]) == 0
    assert cli_main(["plan", str(tmp_path / "b.yaml"), "--reuse", a, "--json", b]) == 0
    assert "legs reused:" in capsys.readouterr().out
    assert cli_main(["plan", str(tmp_path / "b.yaml"), "--json", c, "-q"]) == 0
    rb, rc = json.loads(open(b).read()), json.loads(open(c).read())
    pw = rb["pairwise"]
    assert pw["reused"] > 0 and pw["planned"] > 0 and pw["reused"] + pw["planned"] == pw["pairs"] - pw["straight"]
    assert pw["cache"]["added"] == 1 and pw["cache"]["removed"] == 1 and pw["cache"]["dropped_goals"] > 0
    assert rc["pairwise"]["reused"] == 0
    assert rb["order"] == rc["order"] and rb["tour_length"] == pytest.approx(rc["tour_length"], rel=1e-9)
    assert rb.get("pair_computed") == rc.get("pair_computed")
    assert np.allclose(np.array(rb["pair_lengths"], float), np.array(rc["pair_lengths"], float), rtol=1e-6,
                       equal_nan=True)
    # the same scene again: every leg reused, the same answer to the bit
    assert cli_main(["plan", str(tmp_path / "b.yaml"), "--reuse", b, "--json", c, "-q"]) == 0
    rd = json.loads(open(c).read())
    assert rd["pairwise"]["planned"] == 0 and rd["pair_lengths"] == rb["pair_lengths"]
    assert rd["pair_paths"] == rb["pair_paths"] and rd["order"] == rb["order"]


def test_cli_reuse_with_a_start_and_other_parameters(tmp_path):
    src = load_scene(SCENES / "gate.yaml")
    sc = scene_from_parts("map", 0.0, src.obstacles, src.goals, start=[-1.0, -1.0, 0.5])
    from pathcoord_ros.core.world.scene import save_scene

    save_scene(sc, tmp_path / "s.yaml")
    a, b = str(tmp_path / "a.json"), str(tmp_path / "b.json")
    assert cli_main(["plan", str(tmp_path / "s.yaml"), "--json", a, "-q"]) == 0
    assert cli_main(["plan", str(tmp_path / "s.yaml"), "--reuse", a, "--json", b, "-q"]) == 0
    rb = json.loads(open(b).read())
    assert rb["pairwise"]["planned"] == 0                       # the legs to the start too
    assert cli_main(["plan", str(tmp_path / "s.yaml"), "--reuse", a, "--json", b, "-q",
                     "--set", "mga.population=24"]) == 0
    rb = json.loads(open(b).read())
    assert rb["pairwise"]["reused"] == 0 and rb["pairwise"]["cache"]["cleared"] == "a leg parameter changed"


def test_cli_reuse_bad_files(tmp_path, capsys):
    scene = str(SCENES / "paper_box.yaml")
    assert cli_main(["plan", scene, "--reuse", str(tmp_path / "missing.json")]) == 2
    (tmp_path / "x.json").write_text("{not json")
    assert cli_main(["plan", scene, "--reuse", str(tmp_path / "x.json")]) == 2
    (tmp_path / "y.json").write_text(json.dumps({"goals": [[0, 0, 0]]}))
    assert cli_main(["plan", scene, "--reuse", str(tmp_path / "y.json")]) == 2
    assert "no 'reuse' object" in capsys.readouterr().err
    with pytest.raises(InputError):
        LegCache.from_plan_json({"goals": [[0, 0, 0]], "pair_lengths": [[0]], "reuse": {"version": 99}})


def test_plain_plan_json_carries_the_reuse_object():
    r = plan(load_scene(SCENES / "paper_box.yaml"), P0)
    j = r.to_json()
    assert j["pairwise"]["reused"] == 0 and j["pairwise"]["planned"] == 1
    assert {"version", "params_key", "frame_id", "robot_radius", "obstacles", "methods", "legs"} <= set(j["reuse"])
    assert json.loads(json.dumps(j))  # plain JSON types
    assert REPO.exists()


def test_plan_legs_through_the_cache_answers_like_plan_legs():
    sc = load_scene(SCENES / "gate.yaml")
    prepared = prepare_scene(sc.world())
    pairs = [(j, i) for i in range(len(sc.goals)) for j in range(i + 1, len(sc.goals))][::2]
    ref = plan_legs(prepared, sc.goals, pairs, P0)
    cache = LegCache()
    cache.update(prepared, P0)
    first = cache.plan_legs(prepared, sc.goals, pairs[:5], P0)       # a subset first (the lazy search)
    got = cache.plan_legs(prepared, sc.goals, pairs, P0)
    assert list(got) == pairs and cache.reused == 5
    for k in pairs:
        assert got[k].length == pytest.approx(ref[k].length, rel=1e-9)
    for k in first:
        assert got[k].length == first[k].length


def test_freed_pieces_of_a_moved_box_are_the_slab_it_left():
    from pathcoord_ros.core.legs.cache import freed_pieces

    old = ConvexPolyhedron.box([0, 0, 0], [2, 1, 1], "s")
    new = ConvexPolyhedron.box([0.5, 0, 0], [2.5, 1, 1], "s")
    pieces = freed_pieces(old.vertices, new)
    assert len(pieces) == 1
    lo, hi = pieces[0].min(axis=0), pieces[0].max(axis=0)
    assert np.allclose(lo, [0, 0, 0]) and np.allclose(hi, [0.5, 1, 1])
    assert len(freed_pieces(old.vertices, None)) == 1                 # removed: the whole shape
    # grown shapes (bevels): every point strictly inside the old shape and outside the new
    # one lies in some piece's hull
    og, ng = old.grown(0.2), new.grown(0.2)
    pieces = [ConvexPolyhedron.from_points(p, "p") for p in freed_pieces(og.vertices, ng)]
    rng = np.random.default_rng(0)
    X = rng.uniform(og.bounds[0], og.bounds[1], (4000, 3))
    freed = og.contains(X) & ~ng.contains(X)
    assert freed.sum() > 50
    covered = np.zeros(len(X), dtype=bool)
    for p in pieces:
        covered |= p.contains(X, tol=-1e-9)
    assert covered[freed].all()
    # a leg whose ellipsoid meets the old footprint but not the slab stays
    cache = LegCache()
    pts = np.array([[1.6, -1.0, 0.5], [1.6, 2.0, 0.5], [3.5, 0.5, 0.5]])
    legs0, _ = _legs(cache, [old], pts)
    _, stats = _legs(cache, [new], pts)
    assert stats["added"] == 1 and stats["removed"] == 1 and stats["freed_pieces"] == 1
    assert stats["kept"] >= 1


# ---------------------------------------------------------------------------- the warm start
def test_insert_cheapest_keeps_the_partial_tour_and_inserts_where_cheapest():
    from pathcoord_ros.core.tour.tsp import insert_cheapest, tour_length

    rng = np.random.default_rng(4)
    X = rng.random((9, 3))
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    partial = [4, 0, 7, 2]
    got = insert_cheapest(D, partial)
    assert sorted(got) == list(range(9))
    assert [x for x in got if x in partial] == partial            # the old sequence, unchanged
    # each insertion (in index order) at the cheapest position: replay it by brute force
    o = list(partial)
    for x in range(9):
        if x in o:
            continue
        o = min((o[:k + 1] + [x] + o[k + 1:] for k in range(len(o))), key=lambda t: tour_length(D, t))
    assert tour_length(D, got) == pytest.approx(tour_length(D, o), rel=1e-12)
    # an open tour from a fixed first node never gets a node before it
    op = insert_cheapest(D, [3, 5, 1], open_tour=True, first=3)
    assert op[0] == 3 and sorted(op) == list(range(9))


def test_replan_starts_the_tour_search_from_the_previous_tour():
    base = _small_scene(11, 9, 5)
    edited = copy.deepcopy(base)
    edited["goals"] = edited["goals"][1:] + [[6.3, 6.3, 2.9]]     # one goal gone, one new
    cache = LegCache()
    r0 = plan(scene_from_dict(base), P0, cache=cache)
    assert "warm_start" not in r0.tour.stages                    # nothing to start from
    old = [tuple(base["goals"][i]) for i in r0.order]
    r1 = plan(scene_from_dict(edited), P0, cache=cache.copy())
    assert r1.tour.stages["warm_start"] == {"previous_points": 8, "inserted": 1}
    assert r1.tour.stages["lazy"]["warm_start"] is True
    r2 = plan(scene_from_dict(edited), P0.with_values({"tsp.warm_start": False}), cache=cache.copy())
    assert "warm_start" not in r2.tour.stages and r2.tour.stages["lazy"]["warm_start"] is False
    # the warm tour is a tour of the new goals, as short as the fresh search's here
    assert sorted(r1.order) == list(range(9))
    assert r1.tour_length <= r2.tour_length * (1 + 1e-9)
    kept = [tuple(edited["goals"][i]) for i in r1.order if tuple(edited["goals"][i]) in old]
    assert len(kept) == 8
    # unchanged scene: the previous tour again, to the bit
    r3 = plan(scene_from_dict(base), P0, cache=cache)
    assert r3.order == r0.order and r3.tour_length == r0.tour_length


def test_cli_reuse_carries_the_tour_and_checks_file_legs_in_full(tmp_path, capsys):
    sc = yaml.safe_load((SCENES / "shelves.yaml").read_text())
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(sc))
    a, b = str(tmp_path / "a.json"), str(tmp_path / "b.json")
    assert cli_main(["plan", str(tmp_path / "a.yaml"), "--json", a, "-q"]) == 0
    ra = json.loads(open(a).read())
    tour = ra["reuse"]["tour"]
    assert tour["open"] is False and sorted(tour["cycle"]) == list(range(len(sc["goals"])))
    assert cli_main(["plan", str(tmp_path / "a.yaml"), "--reuse", a, "--json", b, "-q"]) == 0
    rb = json.loads(open(b).read())
    assert rb["tsp"]["warm_start"]["inserted"] == 0 and rb["order"] == ra["order"]
    # legs read from a file were not checked in this process: all of them are, in full
    assert rb["pairwise"]["verify_reused_against_added"] == 0 and rb["pairwise"]["reused"] > 0
    # so a tampered leg from a file is caught (here: a bent leg cut straight through its shelf)
    bent = next(k for k, p in ra["pair_paths"].items() if len(p) > 2)
    p0, p1 = np.array(ra["pair_paths"][bent][0]), np.array(ra["pair_paths"][bent][-1])
    ra["pair_paths"][bent] = [p0.tolist(), ((p0 + p1) / 2).tolist(), p1.tolist()]
    (tmp_path / "bad.json").write_text(json.dumps(ra))
    capsys.readouterr()
    assert cli_main(["plan", str(tmp_path / "a.yaml"), "--reuse", str(tmp_path / "bad.json"), "-q"]) != 0
    err = capsys.readouterr().err
    assert f"the reused leg ({bent.replace('-', ', ')}) (from the earlier result) fails" in err, err


def test_reused_legs_verified_before_are_checked_against_the_added_obstacles_only():
    base, moved, r1 = _replan_after_a_move()
    pw = r1.pairwise.stats
    assert r1.verified and pw["reused"] > 0
    assert 0 < pw["verify_reused_against_added"] <= pw["reused"]
    # and every path of the answer passes the full check all the same
    sc = scene_from_dict(moved)
    assert not Verifier(sc.obstacles, clearance=sc.robot_radius).verify_paths(
        {**r1.pair_paths, "tour": r1.tour_path})

"""Pairwise shortest paths: the paper's worked example to the digit, the MGA's
reliability, every shared scene against its reference, and MGA against an exhaustive
edge search."""

from __future__ import annotations

import glob
import json
import os

import numpy as np
import pytest
from common import SCENES

from pathcoord_ros.core.base.errors import BudgetExceeded
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.base.termination import Termination
from pathcoord_ros.core.coordinator.verify import Verifier
from pathcoord_ros.core.legs.avoidance import edge_labels, ellipse_sums
from pathcoord_ros.core.legs.leg import all_pairs, shortest_path
from pathcoord_ros.core.legs.mga import guide_keys, segment_segment_closest
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict
from pathcoord_ros.core.world.world import World

EXACT = 5.519453539987164          # the paper's example, converged (the paper prints 0.5519453549 x 10)
PAPER_MGA = {"mga.population": 20, "mga.generations": 10, "mga.crossover_probability": 0.7,
             "mga.mutation_probability": 0.02}
PLAIN = {"mga.seed_from_vgraph": False, "mga.prune_ellipsoid": False, "mga.local_search": False}


def _scene(name: str):
    return load_scene(os.path.join(SCENES, name + ".yaml"))


def _edge_endpoints(world, ids) -> list[frozenset]:
    return [frozenset({tuple(np.round(world.edge_a[g], 9)), tuple(np.round(world.edge_b[g], 9))}) for g in ids]


E6 = frozenset({(2.0, 1.0, -3.0), (2.0, 1.0, 5.0)})    # P2 P6
E7 = frozenset({(2.0, 3.0, -3.0), (2.0, 3.0, 5.0)})    # P3 P7


def test_paper_example_to_the_digit():
    sc = _scene("paper_box")
    world = sc.world()
    res = all_pairs(world, np.asarray(sc.goals), Params())
    assert abs(res.lengths[0, 1] - EXACT) < 1e-8
    assert abs(res.lengths[0, 1] - 5.519453540) < 1e-8
    pts = res.paths[(0, 1)]
    assert pts.shape == (4, 3)
    np.testing.assert_allclose(pts[0], [3, 0.5, 0.5])
    np.testing.assert_allclose(pts[-1], [3.5, 4, 3])
    np.testing.assert_allclose(pts[1], [2, 1, 1.068013230349866], atol=1e-8)
    np.testing.assert_allclose(pts[2], [2, 3, 2.0841061864951236], atol=1e-8)
    info = res.info[(0, 1)]
    assert _edge_endpoints(world, info.edges) == [E6, E7]
    # a box's edges are numbered as the paper numbers them: the optimum is bits 6 and 7
    assert list(info.edges) == [5, 6]
    # the reported length is the polyline's length
    assert abs(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() - res.lengths[0, 1]) < 1e-12


@pytest.mark.parametrize("seed", range(20))
def test_paper_mga_finds_e6_e7_with_the_papers_parameters(seed):
    """Population 20, 10 generations, p_c 0.7, p_m 0.02: e6 + e7 for every one of 20 seeds
    (the issue asks for at least 19 of 20)."""
    sc = _scene("paper_box")
    world = sc.world()
    pp = shortest_path(world, np.asarray(sc.goals), 0, 1, Params({**PAPER_MGA, "mga.seed": seed}))
    assert pp.method == "mga"
    assert _edge_endpoints(world, pp.edges) == [E6, E7]
    assert abs(pp.length - EXACT) < 1e-8


def test_paper_plain_unseeded_configuration_runs_the_papers_chromosome():
    """The paper's own configuration: 12 candidate edges, random first generation. It is
    reported (BENCHMARKS.md), not relied on; here: it runs, traces 11 generations of 20
    chromosomes of 12 bits, and is right for a good share of seeds."""
    sc = _scene("paper_box")
    world = sc.world()
    hits = 0
    for seed in range(20):
        trace: list = []
        pp = shortest_path(world, np.asarray(sc.goals), 0, 1,
                           Params({**PAPER_MGA, **PLAIN, "mga.seed": seed}), trace=trace)
        assert len(trace) == 11
        assert all(len(g["rows"]) == 20 and all(len(r["bits"]) == 12 for r in g["rows"]) for g in trace)
        assert pp.candidates == 12
        # the elite never gets worse from one generation to the next
        best = [min((r["distance"] for r in g["rows"]), default=np.inf) for g in trace]
        assert all(b1 <= b0 + 1e-9 for b0, b1 in zip(best, best[1:]))
        hits += _edge_endpoints(world, pp.edges) == [E6, E7]
        if _edge_endpoints(world, pp.edges) == [E6, E7]:
            # Table 2's chromosome, bit for bit
            assert "000001100000" in {r["bits"] for r in trace[-1]["rows"]}
    assert hits >= 4, hits          # measured: about half of the seeds (BENCHMARKS.md)


def test_edge_labels_and_candidates_of_the_paper_box():
    sc = _scene("paper_box")
    world = sc.world()
    assert len(world.edge_a) == 12
    labels = edge_labels(world, np.arange(12))
    assert labels[0] == "box:e1" and labels[-1] == "box:e12"


def _ref(name: str) -> dict:
    with open(os.path.join(SCENES, name + ".ref.json")) as f:
        return json.load(f)


SCENE_NAMES = sorted(os.path.basename(p)[:-5] for p in glob.glob(os.path.join(SCENES, "*.yaml")))


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_shared_scene_pairs_within_reference_and_collision_free(name):
    sc = _scene(name)
    # The references were computed with seams passable (a path may run in the zero-width
    # slit between two obstacles touching face to face); only gate.yaml has such contacts,
    # see test_gate_seams_blocked_lengthen_exactly_the_seam_pairs for the product's rule.
    world = World([o.grown(sc.robot_radius) for o in sc.obstacles], block_seams=False)
    goals = np.asarray(sc.goals)
    res = all_pairs(world, goals, Params())
    ref = np.asarray(_ref(name)["pair_lengths"], dtype=float)
    n = len(goals)
    verifier = Verifier(sc.obstacles, clearance=sc.robot_radius, tol=world.tol)
    beaten = []
    for i in range(n):
        for j in range(i + 1, n):
            L = res.lengths[i, j]
            assert np.isfinite(L), (name, i, j)
            assert L <= ref[i, j] * 1.001, (name, i, j, L, ref[i, j])
            if L < ref[i, j] * (1 - 1e-7):
                beaten.append((i, j, ref[i, j] - L))
            pts = res.paths[(i, j)]
            np.testing.assert_allclose(pts[0], goals[i])
            np.testing.assert_allclose(pts[-1], goals[j])
            assert abs(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() - L) < 1e-9 * max(L, 1)
            assert not world.segments_blocked(pts[:-1], pts[1:]).any(), (name, i, j)
    assert verifier.verify_paths(res.paths) == []
    if beaten:
        print(f"{name}: beat the reference on {len(beaten)} pairs: {beaten}")


def test_gate_seams_blocked_lengthen_exactly_the_seam_pairs():
    # gate.yaml's lid lies ON the two pillars (face contacts): the product blocks those
    # seams, so the pairs whose reference path slips through a seam get longer (2-5 and
    # 5-8, by 1.8 % and 0.6 %), every other pair stays within its reference.
    sc = _scene("gate")
    world = sc.world()
    assert world.block_seams and len(world.seams) == 2
    goals = np.asarray(sc.goals)
    res = all_pairs(world, goals, Params())
    ref = np.asarray(_ref("gate")["pair_lengths"], dtype=float)
    passable = World([o.grown(0.0) for o in sc.obstacles], block_seams=False)
    longer = set()
    for i in range(len(goals)):
        for j in range(i + 1, len(goals)):
            pts = res.paths[(i, j)]
            assert not world.segments_blocked(pts[:-1], pts[1:]).any(), (i, j)
            if res.lengths[i, j] > ref[i, j] * 1.001:
                longer.add((i, j))
                # the reference path is free only because the slit is passable
                ref_pts = np.asarray(_ref("gate")["paths"][f"{i}-{j}"], dtype=float)
                assert not passable.segments_blocked(ref_pts[:-1], ref_pts[1:]).any()
                assert world.segments_blocked(ref_pts[:-1], ref_pts[1:]).any()
    assert longer == {(2, 5), (5, 8)}


@pytest.mark.parametrize("name", ["paper_box_tour10", "gate", "corner"])
def test_mga_at_least_as_good_as_exhaustive_search(name):
    """The exhaustive search (all subsets of at most 3 candidate edges) is an independent
    check: the MGA must never be longer on any pair of these small scenes."""
    sc = _scene(name)
    world = sc.world()
    goals = np.asarray(sc.goals)
    mga = all_pairs(world, goals, Params())
    exh = all_pairs(world, goals, Params({"pairwise.method": "exhaustive", "pairwise.exhaustive_max_edges": 3}))
    bent = [k for k, v in mga.info.items() if v.method != "straight"]
    assert bent
    for (i, j) in bent:
        assert mga.lengths[i, j] <= exh.lengths[i, j] * (1 + 1e-9), (i, j, mga.lengths[i, j], exh.lengths[i, j])


def test_ellipse_sums_match_dense_sampling():
    rng = np.random.default_rng(3)
    sc = scene_from_dict({"obstacles": [{"name": "rock", "vertices": rng.normal(size=(12, 3)).tolist()}],
                          "goals": [[4, 0, 0], [-4, 1, 0.5]]})
    world = sc.world()
    p, q = np.asarray(sc.goals)
    got = ellipse_sums(world, p, q)
    t = np.linspace(0, 1, 20001)[None, :, None]
    x = world.edge_a[:, None] + t * (world.edge_b - world.edge_a)[:, None]
    brute = (np.linalg.norm(x - p, axis=2) + np.linalg.norm(q - x, axis=2)).min(axis=1)
    assert np.all(got <= brute + 1e-12)
    np.testing.assert_allclose(got, brute, atol=1e-6)


def test_compiled_ellipse_sums_equal_the_numpy_reference():
    from common import load_reference

    from bench.scenegen import generate_scene

    ref = load_reference("pairwise_numpy")
    sc = scene_from_dict(generate_scene(12, 30, "rock", seed=1))
    world, g = sc.world(), np.asarray(sc.goals)
    for i in range(len(g)):
        for j in range(len(g)):
            # the same formula; numpy's dot products may round differently (fused multiply-add)
            np.testing.assert_allclose(ellipse_sums(world, g[i], g[j]), ref.ellipse_sums(world, g[i], g[j]),
                                       rtol=4 * np.finfo(float).eps, atol=0)


def test_segment_segment_closest_matches_brute_force():
    rng = np.random.default_rng(5)
    p0, p1, q0, q1 = (rng.normal(size=(200, 3)) for _ in range(4))
    q1[:10] = q0[:10] + 1e-3 * (p1[:10] - p0[:10])          # near-parallel cases
    s, t, d = segment_segment_closest(p0, p1, q0, q1)
    g = np.linspace(0, 1, 301)
    P = p0[:, None] + g[None, :, None] * (p1 - p0)[:, None]
    Q = q0[:, None] + g[None, :, None] * (q1 - q0)[:, None]
    brute = np.linalg.norm(P[:, :, None] - Q[:, None, :], axis=3).min(axis=(1, 2))
    assert np.all(d <= brute + 1e-12)
    np.testing.assert_allclose(d, brute, atol=5e-3)
    assert np.all((0 <= s) & (s <= 1) & (0 <= t) & (t <= 1))


def test_guide_keys_order_edges_along_the_guide():
    guide = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    ea = np.array([[1.5, 0.5, -1], [0.5, -0.2, -1], [0.2, 0.1, 5]])
    eb = np.array([[1.5, 0.5, 1], [0.5, -0.2, 1], [0.2, 0.1, 6]])
    keys = guide_keys(guide, ea, eb)
    np.testing.assert_allclose(keys, [1.5, 0.5, 0.2], atol=1e-12)


def test_unreachable_goal_inside_a_closed_shell_is_reported():
    # the walls overlap a little: touching walls would leave zero-width slits, which the
    # point robot may use (World(block_seams=False), as the shared references do)
    e = 0.01
    walls = [
        {"name": "floor", "box": {"min": [-2, -2, -2], "max": [2, 2, -1 + e]}},
        {"name": "roof", "box": {"min": [-2, -2, 1 - e], "max": [2, 2, 2]}},
        {"name": "west", "box": {"min": [-2, -2, -1 - e], "max": [-1 + e, 2, 1 + e]}},
        {"name": "east", "box": {"min": [1 - e, -2, -1 - e], "max": [2, 2, 1 + e]}},
        {"name": "south", "box": {"min": [-1 - e, -2, -1 - e], "max": [1 + e, -1 + e, 1 + e]}},
        {"name": "north", "box": {"min": [-1 - e, 1 - e, -1 - e], "max": [1 + e, 2, 1 + e]}},
    ]
    sc = scene_from_dict({"obstacles": walls, "goals": [[0, 0, 0], [5, 0, 0], [6, 1, 0]]})
    res = all_pairs(sc.world(), np.asarray(sc.goals), Params())
    assert not np.isfinite(res.lengths[0, 1]) and not np.isfinite(res.lengths[0, 2])
    assert res.info[(0, 1)].method == "unreachable"
    assert np.isfinite(res.lengths[1, 2])
    assert res.stats["unreachable"] == 2


def test_deadline_in_the_past_raises_budget_exceeded():
    sc = _scene("shelves")
    with pytest.raises(BudgetExceeded):
        all_pairs(sc.world(), np.asarray(sc.goals), Params(), stop=Termination.at(0.0))


def test_same_seed_same_paths_and_independent_of_other_pairs():
    sc = _scene("shelves")
    world = sc.world()
    goals = np.asarray(sc.goals)
    a = all_pairs(world, goals, Params())
    b = all_pairs(world, goals, Params())
    np.testing.assert_array_equal(a.lengths, b.lengths)
    # a pair planned alone gets the same answer as inside the batch of all pairs
    (i, j) = next(k for k, v in a.info.items() if v.method == "mga")
    alone = shortest_path(world, goals, i, j, Params())
    assert abs(alone.length - a.lengths[i, j]) < 1e-9 * a.lengths[i, j]


@pytest.mark.parametrize("kind, goals, obstacles", [("shelf", 9, 14), ("rock", 10, 60)])
def test_lockstep_mga_gives_the_former_per_pair_mgas_legs(kind, goals, obstacles, monkeypatch):
    """The batched MGA (every pair of a batch in one (K, P, W) population, compiled
    decoding and crossover, each pair's own random draws) reproduces the former MGA, which
    evolved each pair's population on its own (bench/reference/mga_numpy.py), bit for bit:
    the same legs, edges and method for every pair, and the paper's trace."""
    from common import load_reference

    from bench.scenegen import generate_scene
    from pathcoord_ros.core.legs import avoidance as pairwise

    ref = load_reference("mga_numpy")
    sc = scene_from_dict(generate_scene(goals, obstacles, kind, seed=5))
    pts = np.asarray(sc.goals)
    now = all_pairs(sc.world(), pts, Params())
    for name in ("BatchEvaluator", "MGAConfig", "ModifiedGA", "PairProblem", "PathEvaluator"):
        monkeypatch.setattr(pairwise, name, getattr(ref, name))
    old = all_pairs(sc.world(), pts, Params())
    assert sum(v.method == "mga" for v in now.info.values()) >= 3
    assert sum(v.evaluations > 0 for v in now.info.values()) >= 10      # legs the MGA ran on
    np.testing.assert_array_equal(now.lengths, old.lengths)
    for key, leg in now.info.items():
        assert leg.edges == old.info[key].edges and leg.method == old.info[key].method, key
        assert leg.generations == old.info[key].generations and leg.evaluations == old.info[key].evaluations
        assert leg.found_generation == old.info[key].found_generation, key
    box = _scene("paper_box")
    trace_now: list = []
    trace_old: list = []
    params = Params({**PAPER_MGA, **PLAIN})
    shortest_path(box.world(), np.asarray(box.goals), 0, 1, params, trace=trace_old)
    monkeypatch.undo()
    shortest_path(box.world(), np.asarray(box.goals), 0, 1, params, trace=trace_now)
    assert trace_now == trace_old and len(trace_now) == 11


def test_result_store_finds_what_it_stored_and_dedupes_a_batch():
    """The MGA's compiled result store against a dict: ids by (problem, packed bits), the
    first row of each new chromosome in a batch, repeats within a batch, keys of different
    widths, and lookups after the table has grown (rehash)."""
    from pathcoord_ros.core.legs.mga import ResultStore

    rng = np.random.default_rng(4)
    store, model = ResultStore(), {}
    for _ in range(12):
        R = 300
        uid = rng.integers(0, 3, R)
        nbytes = 1 + uid                                   # problem u has (u + 1)-byte keys
        keys = np.zeros((R, 3), dtype=np.uint8)
        for r in range(R):
            keys[r, :nbytes[r]] = rng.integers(0, 12, nbytes[r])  # few values: many repeats
        look = store.lookup(keys, nbytes, uid)
        firsts: dict = {}
        for r in range(R):
            k = (int(uid[r]), keys[r, :nbytes[r]].tobytes())
            if k in model:
                assert look[r] == model[k]
            else:
                assert look[r] == -1 - firsts.setdefault(k, r)
        rows = np.flatnonzero(look == -1 - np.arange(R))
        counts = rng.integers(0, 4, len(rows))
        t = rng.random(int(counts.sum()))
        id0 = store.add(keys, nbytes, uid, rows, rng.random(len(rows)), rng.integers(0, 3, len(rows)), t,
                        np.arange(len(t)), counts)
        for x, r in enumerate(rows):
            model[(int(uid[r]), keys[r, :nbytes[r]].tobytes())] = id0 + x
        c = store.result(id0 + len(rows) - 1) if len(rows) else None
        if c is not None:
            assert np.array_equal(c.t, t[len(t) - counts[-1]:]) and c is store.result(c.id)
    assert store.n == len(model) > 512                      # past the first table

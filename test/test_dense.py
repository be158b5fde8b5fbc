"""Exact legs in dense clutter, with a certificate (issue 21).

The ten scenes of data/scenes/dense/ (bench/dense_refs.py: five of shelves, five of rocks,
13 goals, best-known lengths from two much denser planner runs and OMPL): every leg within
0.1 % of the best known with the default parameters. The certificate's lower bound never
exceeds a known path (the best known, the paper's exact optimum), holds what it reports
(``length <= lower_bound + gap_bound``), and cannot certify a leg that is too long.
The parts the legs are built from: the per-leg graph against the scene-wide one, the pair
memo, the repair of colliding seeds, the MGA's insertion decoding."""

from __future__ import annotations

import json

import numpy as np
import pytest
from common import SCENES

from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.verify import Verifier
from pathcoord_ros.core.datastructures.pairmemo import PairMemo, look_up, store
from pathcoord_ros.core.legs import vgraph
from pathcoord_ros.core.legs.avoidance import BatchEvaluator, ellipse_sums, repair_orders
from pathcoord_ros.core.legs.certificate import certify
from pathcoord_ros.core.legs.leg import all_pairs, plan_legs, prepare_scene
from pathcoord_ros.core.legs.mga import PairProblem, one_bend_points
from pathcoord_ros.core.legs.vgraph import LegGraph, ObstacleGraph, SceneNodes
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.scene import load_scene
from pathcoord_ros.core.world.world import World

DENSE = sorted((SCENES / "dense").glob("*.yaml"))
PAPER_EXACT = 5.519453539987164


def _setup(path):
    sc = load_scene(path)
    world = World([o.grown(sc.robot_radius) for o in sc.obstacles], block_seams=False)
    ref = json.loads(path.with_suffix(".ref.json").read_text())
    R = np.array([[np.inf if v is None else v for v in row] for row in ref["pair_lengths"]])
    return sc, world, np.asarray(sc.goals, float), R


def _blocked(world, g):
    return [(i, j) for i in range(len(g)) for j in range(i + 1, len(g))
            if world.segments_blocked(g[i][None], g[j][None])[0]]


def test_the_dense_scenes_are_ten_of_two_kinds():
    names = [p.stem for p in DENSE]
    assert len(names) == 10
    assert sum(n.startswith("dense_shelves_") for n in names) == 5
    assert sum(n.startswith("dense_rocks_") for n in names) == 5


@pytest.mark.parametrize("path", DENSE, ids=[p.stem for p in DENSE])
def test_dense_scene_legs_within_best_known(path):
    sc, world, g, R = _setup(path)
    res = all_pairs(world, g, Params())
    n = len(g)
    for i in range(n):
        for j in range(i + 1, n):
            L = res.lengths[i, j]
            assert L <= R[i, j] * 1.001, (path.stem, i, j, L, R[i, j])
            pts = res.paths[(i, j)]
            assert abs(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() - L) < 1e-9 * max(L, 1)
            assert not world.segments_blocked(pts[:-1], pts[1:]).any(), (path.stem, i, j)
    # the independent check as a plan runs it (its own tolerance, 1e-6 of the scene: these
    # paths graze rock faces by a few 1e-8 m, within the exact test's tolerance too)
    assert Verifier(sc.obstacles, clearance=sc.robot_radius).verify_paths(res.paths) == []


def test_certificate_holds_on_dense_legs():
    """No leg's length exceeds its lower bound by more than its reported gap_bound, and no
    lower bound exceeds the best known path (a shelves scene: among rocks the relaxed graph
    has millions of links and a certificate takes minutes a leg)."""
    path = DENSE[5]
    _, world, g, R = _setup(path)
    pairs = _blocked(world, g)[:4]
    legs = plan_legs(prepare_scene(world), g, pairs, Params({"pairwise.certify": True}))
    for k in pairs:
        leg = legs[k]
        assert leg.lower_bound is not None and leg.gap_bound is not None
        assert leg.length <= leg.lower_bound + leg.gap_bound + 1e-12
        assert leg.lower_bound <= R[k] * (1 + 1e-9), (path.stem, k, leg.lower_bound, R[k])
        assert leg.gap_bound <= 1e-3 * leg.length * (1 + 1e-9), (path.stem, k, leg.gap_bound / leg.length)
        assert leg.record()["gap_bound"] == leg.gap_bound


def test_certificate_of_the_papers_example_brackets_the_exact_length():
    sc = load_scene(SCENES / "paper_box.yaml")
    world = sc.world()
    p, q = np.asarray(sc.goals, float)
    c = certify(world, p, q, PAPER_EXACT, ellipse_sums(world, p, q), gap=1e-6, rounds=12)
    assert c.lower_bound <= PAPER_EXACT
    # the bound stops at its target, the length times (1 - gap), up to the last bit
    assert PAPER_EXACT - c.lower_bound <= 1e-6 * PAPER_EXACT * (1 + 1e-9)


def test_certificate_cannot_certify_a_leg_that_is_too_long():
    """Handed a length 3 % above the shortest path's (the paper's example, whose optimum is
    known exactly), the bound stays below the shortest path, so the gap it reports is at
    least those 3 %. (On a dense scene the same check takes minutes: a 3 % longer length
    widens the leg's ellipsoid and the relaxed graph has millions of links.)"""
    sc = load_scene(SCENES / "paper_box.yaml")
    world = sc.world()
    p, q = np.asarray(sc.goals, float)
    c = certify(world, p, q, 1.03 * PAPER_EXACT, ellipse_sums(world, p, q), gap=1e-4, rounds=6)
    assert c.lower_bound <= PAPER_EXACT * (1 + 1e-9)
    assert c.gap_bound >= 1.03 * PAPER_EXACT - PAPER_EXACT * (1 + 1e-9)


def _graph_arrays(lg):
    return [lg._indptr, lg._indices, lg._weights, lg.link_point, lg.link_node, lg.link_length]


def test_leg_graph_is_the_focused_obstacle_graph_of_its_nodes():
    """A leg's own graph (scene nodes, link tests through the memo) has the links of a
    focused ObstacleGraph over the same edges, connected to the two points; asked again
    from the memo, and once more from the scene's link table, the same graph to the bit
    (links, their order, their lengths)."""
    sc = load_scene(SCENES / "dense_rocks.yaml")
    world = sc.world()
    g = np.asarray(sc.goals, float)
    sn = SceneNodes(world, 3)
    legs = _blocked(world, g)[:4]
    first = {}
    for rnd in range(3):
        if rnd == 2:
            assert sn.table is None
            assert sn.build_table() is not None
        for i, j in legs:
            p, q = g[i], g[j]
            sums = ellipse_sums(world, p, q)
            bound = 1.2 * float(np.linalg.norm(q - p))
            edges = np.flatnonzero(sums <= bound)
            og = ObstacleGraph(world, 3, edges=edges, focus=(p, q, bound)).connect(np.vstack([p, q]))
            lg = LegGraph(sn, p, q, sn.local(edges), bound)
            assert lg.n_links == og.n_links
            assert lg.distance(0, 1) == pytest.approx(og.distance(0, 1), rel=1e-12)
            # its nodes: the focused graph's, but those no path within the bound can reach
            assert set(map(tuple, np.round(lg.nodes, 12))) <= set(map(tuple, np.round(og.nodes, 12)))
            got = _graph_arrays(lg)
            ref = first.setdefault((i, j), got)
            assert all(np.array_equal(x, y) for x, y in zip(got, ref))
    assert len(sn.memo) > 0


def test_the_link_table_is_built_when_it_pays_and_never_past_its_bound(monkeypatch):
    """Graphs that cost far more than the untested pairs get the table; a scene with more
    pairs than ``TABLE_MAX_PAIRS`` never does, however much the legs would pay (its
    memory is bounded by the pairs)."""
    sc = load_scene(SCENES / "dense_rocks.yaml")
    for limit, built in ((10**9, True), (10, False)):
        monkeypatch.setattr(vgraph, "TABLE_MAX_PAIRS", limit)
        sn = SceneNodes(sc.world(), 3)
        assert sn.link_table(1000) is None            # no pace measured yet
        for _ in range(4):
            sn.note_graph(10.0, 1)                     # 10 s a graph, 10 s a test
        assert sn.link_table(1) is None                # one graph: not worth the table
        sn._test_seconds = 1e-12
        assert (sn.link_table(1000) is not None) == built


def test_a_pruned_leg_graph_gives_the_same_seeds():
    """The full leg graph's searches stop at its focus bound: the same distance and the
    same via paths (nodes, lengths) as the searches over the whole graph."""
    sc = load_scene(SCENES / "dense_shelves.yaml")
    world = sc.world()
    g = np.asarray(sc.goals, float)
    sn = SceneNodes(world, 7, min_spacing=0.005 * 30)
    pruned_nodes = 0
    for i, j in _blocked(world, g)[:6]:
        p, q = g[i], g[j]
        bound = 1.3 * float(np.linalg.norm(q - p))
        ids = sn.local(np.flatnonzero(ellipse_sums(world, p, q) <= bound))
        full, pruned = (LegGraph(sn, p, q, ids, bound, prune=x) for x in (False, True))
        assert pruned.distance(0, 1) == full.distance(0, 1)
        vf, vp = full.via_paths(0, 1, 0.1, 48), pruned.via_paths(0, 1, 0.1, 48)
        assert len(vf) == len(vp) > 0
        for a, b in zip(vf, vp):
            assert a.length == b.length and np.array_equal(a.nodes, b.nodes)
        pruned_nodes += int(np.isinf(pruned._dist[0]).sum() - np.isinf(full._dist[0]).sum())
    assert pruned_nodes > 0                # the searches did stop early somewhere


@pytest.mark.parametrize("dense_bytes", [1 << 20, 0], ids=["dense", "hashed"])
def test_pair_memo_gives_back_every_answer_it_stored(dense_bytes):
    """Every pair of 37 ids, in both layouts: an answer stored under (a, b) is read back
    under (a, b) and (b, a), and no other pair's answer leaks into it."""
    n = 37
    memo = PairMemo(n, dense_bytes=dense_bytes)
    assert memo.dense == (dense_bytes > 0)
    memo.reserve(n * n)
    rng = np.random.default_rng(5)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    answers = rng.random(len(pairs)) < 0.5
    for (a, b), ans in zip(pairs[::2], answers[::2]):       # half of them first
        known, handle = look_up(memo.bits, memo.table, b, a, n)
        assert known == -1
        store(memo.bits, memo.table, handle, b, a, n, bool(ans))
    for k, ((a, b), ans) in enumerate(zip(pairs, answers)):
        known, _ = look_up(memo.bits, memo.table, a, b, n)
        assert known == (int(ans) if k % 2 == 0 else -1), (a, b)
        assert look_up(memo.bits, memo.table, b, a, n)[0] == known


def test_pair_memo_hashed_restarts_when_full():
    memo = PairMemo(1000, max_entries=64, dense_bytes=0)
    memo.reserve(50)
    for a, b in [(3, 7), (0, 999), (500, 2)]:
        store(memo.bits, memo.table, look_up(memo.bits, memo.table, a, b, 1000)[1], a, b, 1000, True)
        memo.count[0] += 1
    assert len(memo) == 3
    memo.reserve(62)                       # 3 + 62 past max_entries: starts again
    assert len(memo) == 0 and memo.restarts == 1
    assert look_up(memo.bits, memo.table, 3, 7, 1000)[0] == -1


def test_pair_memo_is_dense_for_a_scene_of_thousands_of_nodes():
    """4 000 ids take 2 MiB as bits (a hash set of their 8 M pairs would take 256 MiB and
    restart); a million ids are hashed."""
    assert PairMemo(4000).dense and PairMemo(4000).nbytes() < 2.1 * 2**20
    assert not PairMemo(1_000_000).dense


def test_repair_inserts_the_edge_a_colliding_seed_misses():
    """The paper's box: the sequence of e6 alone cuts the box; repaired, it goes over e6
    and e7, the paper's optimum."""
    sc = load_scene(SCENES / "paper_box.yaml")
    world = sc.world()
    p, q = np.asarray(sc.goals, float)
    ev = BatchEvaluator(world, 1e-12, 10000)
    seq = np.array([5])
    _, coll, ts = ev.evaluate_orders([(PairProblem(world, p, q, seq, np.zeros(1)), np.arange(1))])
    assert coll[0] > 0
    got = repair_orders(world, ev, p[None], q[None], [seq], ts)[0]
    assert got is not None
    assert sorted(got[1].tolist()) == [5, 6]
    assert got[0] == pytest.approx(PAPER_EXACT, abs=1e-9)


def _insertion_reference(pr: PairProblem, bits: np.ndarray) -> list[int]:
    """Cheapest insertion in plain Python (the compiled decoding's reference)."""
    chain: list[int] = []
    pts = pr.anchors
    for c in pr.ins:
        if not bits[c]:
            continue
        ends = [pr.p] + [pts[x] for x in chain] + [pr.q]
        cost = [np.linalg.norm(ends[k] - pts[c]) + np.linalg.norm(pts[c] - ends[k + 1])
                - np.linalg.norm(ends[k] - ends[k + 1]) for k in range(len(ends) - 1)]
        chain.insert(int(np.argmin(cost)), int(c))
    return chain


def test_insertion_decoding_ignores_the_guide_and_matches_its_reference():
    sc = load_scene(SCENES / "dense_shelves.yaml")
    world = sc.world()
    g = np.asarray(sc.goals, float)
    rng = np.random.default_rng(3)
    for i, j in _blocked(world, g)[:5]:
        cand = np.flatnonzero(ellipse_sums(world, g[i], g[j]) <= 1.1 * np.linalg.norm(g[j] - g[i]))
        a = PairProblem(world, g[i], g[j], cand, rng.random(len(cand)))           # two unrelated guides
        b = PairProblem(world, g[i], g[j], cand, -np.arange(len(cand), dtype=float))
        for _ in range(5):
            bits = rng.random(len(cand)) < 0.2
            assert a.decode_insertion(bits).tolist() == b.decode_insertion(bits).tolist()
            assert a.decode_insertion(bits).tolist() == _insertion_reference(a, bits)


def test_one_bend_points_minimise_the_detour():
    box = ConvexPolyhedron.box([0, 0, 0], [1, 2, 3], "b")
    world = World([box])
    p, q = np.array([-1.0, 0.5, 1.0]), np.array([2.0, 1.5, 2.5])
    x = one_bend_points(world.edge_a, world.edge_b, p[None], q[None])
    for e in range(len(world.edge_a)):
        s = np.linspace(0, 1, 2001)[:, None]
        line = world.edge_a[e] + s * (world.edge_b[e] - world.edge_a[e])
        brute = np.min(np.linalg.norm(line - p, axis=1) + np.linalg.norm(line - q, axis=1))
        got = np.linalg.norm(x[e] - p) + np.linalg.norm(x[e] - q)
        assert got <= brute + 1e-12

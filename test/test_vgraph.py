"""Tests of the visibility graph's compiled link test (pathcoord_ros.core.legs.vgraph)."""

from __future__ import annotations

import time

import numpy as np
from common import SCENES, load_reference

from pathcoord_ros.core.base.termination import Termination
from pathcoord_ros.core.legs.vgraph import VisibilityGraph
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict


def test_compiled_links_equal_the_numpy_reference() -> None:
    """Same obstacle nodes, same links, same weights and same goal-to-goal distances as the
    former numpy graph (no grazing links on box shelves), on a shared dense scene and on a
    generated one. (Layouts differ: the reference puts the goals first, twice; the graph
    puts the obstacle nodes first, then the points.)"""
    ref = load_reference("vgraph_numpy")
    generate_scene = load_reference("scenegen", package="bench").generate_scene
    for sc in (load_scene(SCENES / "dense_shelves.yaml"), scene_from_dict(generate_scene(6, 30, "shelf", seed=4))):
        w = sc.world()
        m = len(sc.goals)
        g1 = VisibilityGraph(w, sc.goals, 1, chunk=5000)          # small chunks: many kernel calls
        g0 = ref.VisibilityGraph(w, sc.goals, 1)
        assert g1.complete and g1.n_links == g0.n_links > 0
        N = g1.n_obstacle_nodes
        assert np.array_equal(g1.nodes[:N], g0.nodes[2 * m:])
        assert np.array_equal(g1.nodes[N:], g0.nodes[:m])
        # reference index -> graph index (sources and sinks both map to the point)
        to1 = np.r_[N + np.arange(m), N + np.arange(m), np.arange(N)]
        c0 = g0.graph.tocoo()
        c1 = g1.graph.tocoo()
        links0 = {(min(a, b), max(a, b)): x for a, b, x in zip(to1[c0.row], to1[c0.col], c0.data)}
        links1 = {(min(a, b), max(a, b)): x for a, b, x in zip(c1.row, c1.col, c1.data)}
        assert links0 == links1
        for i in range(m):
            for j in range(m):
                if i != j:
                    assert g1.distance(i, j) == g0.distance(i, j)


def test_links_are_free_and_symmetric_to_the_segment_test() -> None:
    """Every link passes the World's own segment test, in both directions."""
    sc = load_scene(SCENES / "dense_rocks.yaml")
    w = sc.world()
    g = VisibilityGraph(w, sc.goals, 1)
    coo = g.graph.tocoo()
    P, Q = g.nodes[coo.row], g.nodes[coo.col]
    assert len(P) > 1000
    assert not w.segments_blocked(P, Q).any()
    assert not w.segments_blocked(Q, P).any()


def test_deadline_stops_the_link_test() -> None:
    sc = load_scene(SCENES / "dense_rocks.yaml")
    w = sc.world()
    g = VisibilityGraph(w, sc.goals, 3, stop=Termination.at(time.monotonic() - 1.0))
    assert not g.complete and g.n_links == 0
    full = VisibilityGraph(w, sc.goals, 3)
    assert full.complete and full.n_links > 0


def _tree_path(g: VisibilityGraph, src: int, node: int) -> list[int]:
    """Plain walk of point ``src``'s shortest-path tree from its root down to ``node``."""
    seq, cur = [node], node
    while cur != g.n_obstacle_nodes + src:
        cur = int(g._pred[src][cur])
        if cur < 0:
            return []
        seq.append(cur)
    return seq[::-1]


def test_via_paths_are_the_distinct_tree_paths_through_the_best_nodes() -> None:
    """The compiled walk and deduplication give what the definition says: for the nodes v
    within the slack of the best, in order of d_i(v) + d_j(v), the path i -> v (i's tree)
    -> j (j's tree), repeats dropped, at most ``max_paths``."""
    generate_scene = load_reference("scenegen", package="bench").generate_scene
    sc = scene_from_dict(generate_scene(8, 20, "shelf", seed=2))
    g = VisibilityGraph(sc.world(), sc.goals, 2)
    N = g.n_obstacle_nodes
    checked = 0
    for i in range(len(sc.goals)):
        for j in range(i + 1, len(sc.goals)):
            for slack, most in ((0.1, 48), (0.3, 5)):
                got = g.via_paths(i, j, slack=slack, max_paths=most)
                total = g._dist[i][:N] + g._dist[j][:N]
                best = total.min()
                if not np.isfinite(best):
                    assert got == []
                    continue
                cand = np.flatnonzero(total <= best * (1 + slack))
                want: list[tuple[list[int], float]] = []
                for v in cand[np.argsort(total[cand], kind="stable")]:
                    a, b = _tree_path(g, i, int(v)), _tree_path(g, j, int(v))
                    if a and b and (a + b[::-1][1:]) not in [w for w, _ in want]:
                        want.append((a + b[::-1][1:], float(total[v])))
                want = want[:most]
                assert [gp.nodes.tolist() for gp in got] == [w for w, _ in want]
                assert [gp.length for gp in got] == [x for _, x in want]
                assert all(np.array_equal(gp.points, g.nodes[gp.nodes]) for gp in got)
                checked += len(got)
    assert checked > 100


def test_a_focused_graph_keeps_every_path_within_its_bound():
    """ObstacleGraph(focus=(p, q, B)) leaves out the links no path from p to q no longer
    than B can use: the shortest path and every via path within B are those of the full graph."""
    from pathcoord_ros.core.legs.vgraph import ObstacleGraph

    sc = load_scene(SCENES / "dense_rocks.yaml")
    world = sc.world()
    G = np.asarray(sc.goals, float)
    checked = 0
    for i, j in ((6, 12), (0, 12), (2, 11)):
        full = ObstacleGraph(world, 3).connect(G[[i, j]])
        best = full.distance(0, 1)
        B = best * 1.1 * (1 + 1e-9)
        og = ObstacleGraph(world, 3, focus=(G[i], G[j], B))
        focused = og.connect(G[[i, j]])
        assert og.n_links < full.obstacle_graph.n_links            # it did leave links out
        assert focused.distance(0, 1) == best
        a = [(tuple(p.nodes), p.length) for p in full.via_paths(0, 1, slack=0.1)]
        b = [(tuple(p.nodes), p.length) for p in focused.via_paths(0, 1, slack=0.1)]
        assert a == b and len(a) > 1
        checked += 1
    assert checked == 3

"""Tests of the visibility graph's compiled link test (pathcoord_ros.core.vgraph)."""

from __future__ import annotations

import time

import numpy as np
from common import SCENES, load_reference

from pathcoord_ros.core.scene import load_scene, scene_from_dict
from pathcoord_ros.core.vgraph import VisibilityGraph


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
    g = VisibilityGraph(w, sc.goals, 3, deadline=time.monotonic() - 1.0)
    assert not g.complete and g.n_links == 0
    full = VisibilityGraph(w, sc.goals, 3)
    assert full.complete and full.n_links > 0

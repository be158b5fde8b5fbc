"""Tests of the visibility graph's compiled link test (pathcoord_ros.core.vgraph)."""

from __future__ import annotations

import time

import numpy as np
from common import SCENES, load_reference

from pathcoord_ros.core.scene import load_scene, scene_from_dict
from pathcoord_ros.core.vgraph import VisibilityGraph


def test_compiled_links_equal_the_numpy_reference() -> None:
    """Same nodes, same links, same weights as the former numpy graph (no grazing links
    on box shelves), on a shared dense scene and on a generated one."""
    ref = load_reference("vgraph_numpy")
    generate_scene = load_reference("scenegen", package="bench").generate_scene
    for sc in (load_scene(SCENES / "dense_shelves.yaml"), scene_from_dict(generate_scene(6, 30, "shelf", seed=4))):
        w = sc.world()
        g1 = VisibilityGraph(w, sc.goals, 1, chunk=5000)          # small chunks: many kernel calls
        g0 = ref.VisibilityGraph(w, sc.goals, 1)
        assert g1.complete and g1.n_links == g0.n_links > 0
        assert np.array_equal(g1.nodes, g0.nodes)
        assert (g1.graph != g0.graph).nnz == 0
        for i in range(sc.goals.shape[0]):
            for j in range(sc.goals.shape[0]):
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

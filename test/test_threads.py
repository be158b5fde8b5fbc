"""The kernels' batches split over threads (pathcoord_ros.core.threads), and the lockstep
MGA's batches: neither the number of threads nor the batching changes an answer."""

from __future__ import annotations

import numpy as np
import pytest

from bench.scenegen import generate_scene
from pathcoord_ros.core import threads
from pathcoord_ros.core.legs import plan_legs, prepare_scene
from pathcoord_ros.core.params import Params
from pathcoord_ros.core.rca import rca_ragged
from pathcoord_ros.core.scene import scene_from_dict
from pathcoord_ros.core.vgraph import ObstacleGraph


@pytest.fixture(autouse=True)
def _default_threads():
    yield
    threads.set_threads(None)


def _scene(goals: int, obstacles: int):
    sc = scene_from_dict(generate_scene(goals, obstacles, "shelf", seed=3))
    return sc.world(), np.asarray(sc.goals, dtype=float)


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_parts_cover_the_rows_in_order(n):
    threads.set_threads(n)
    rng = np.random.default_rng(n)
    for B in (0, 1, 2, 7, 100, 1000):
        w = rng.integers(0, 20, B)
        got = threads.parts(w, min_rows=8)
        if B < 8 or n == 1:
            assert got == [(0, B)]
            continue
        assert got[0][0] == 0 and got[-1][1] == B and len(got) <= n
        assert all(a < b for a, b in got) and all(x[1] == y[0] for x, y in zip(got, got[1:]))
    assert threads.run(lambda a, b: (a, b), [(0, 3), (3, 5), (5, 9)]) == [(0, 3), (3, 5), (5, 9)]
    with pytest.raises(ValueError):
        threads.set_threads(0)


def test_kernels_answer_the_same_for_any_number_of_threads():
    world, goals = _scene(6, 12)
    rng = np.random.default_rng(0)
    ea, eb = np.asarray(world.edge_a, float), np.asarray(world.edge_b, float)
    counts = rng.integers(0, 9, 700)
    ids = rng.integers(0, len(ea), int(counts.sum()))
    off = np.r_[0, np.cumsum(counts)]
    S, G = goals[rng.integers(0, len(goals), 700)], goals[rng.integers(0, len(goals), 700)]
    P0 = rng.uniform(-2, 12, (5000, 3))
    P1 = rng.uniform(-2, 12, (5000, 3))
    out = {}
    for n in (1, 3):
        threads.set_threads(n)
        r = rca_ragged(S, G, ea[ids], eb[ids], off, tol=1e-9)
        g = ObstacleGraph(world, 2)
        out[n] = (r.t, r.lengths, r.iterations, r.nodes, world.segments_blocked(P0, P1), g.adjacency.toarray())
    assert threads.parts(counts, 128) != [(0, 700)]            # the batch was split
    for a, b in zip(out[1], out[3]):
        assert np.array_equal(a, b)


def test_legs_are_the_same_for_any_threads_and_batching():
    """The lockstep MGA evolves the pairs of a batch together, each from its own random
    generator: a leg's answer does not depend on which legs share its batch, nor on the
    threads."""
    world, goals = _scene(12, 10)
    prepared = prepare_scene(world)
    pairs = [(i, j) for i in range(len(goals)) for j in range(i + 1, len(goals))]
    threads.set_threads(1)
    one = plan_legs(prepared, goals, pairs, Params())
    threads.set_threads(2)
    two = plan_legs(prepared, goals, pairs, Params(), chunk=5)
    rev = plan_legs(prepared, goals, pairs[::-1], Params(), chunk=17)
    assert sum(v.method in ("mga", "seed", "descent") for v in one.values()) >= 10
    for key, leg in one.items():
        assert two[key].length == leg.length and rev[key].length == leg.length, key
        assert np.array_equal(two[key].points, leg.points) and two[key].method == leg.method

"""The tour: order per INTERFACE.md, the expanded closed path, start handling, unreachable pairs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from common import SCENES

from pathcoord_ros.core.base.errors import InputError, PlanningError
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.tour.tour import build_tour
from pathcoord_ros.core.tour.tsp import held_karp, held_karp_open


def _straight(points: np.ndarray, detour: float = 0.0, seed: int = 0):
    """Pair paths through one intermediate point (lifted by ``detour`` in z) and their lengths."""
    m = len(points)
    rng = np.random.default_rng(seed)
    L = np.zeros((m, m))
    paths = {}
    for i in range(m):
        for j in range(i + 1, m):
            mid = 0.5 * (points[i] + points[j]) + np.array([0, 0, detour * rng.random()])
            P = np.array([points[i], mid, points[j]])
            paths[(i, j)] = P
            L[i, j] = L[j, i] = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    return L, paths


def _check_path(tour, points, L, paths):
    P = tour.path
    assert P.ndim == 2 and P.shape[1] == 3
    np.testing.assert_array_equal(P[0], P[-1])  # closed
    np.testing.assert_array_equal(P[0], points[tour.node_cycle[0]])
    # the path is exactly the concatenation of the pair paths, in visiting order
    cyc = tour.node_cycle + tour.node_cycle[:1]
    expect = [points[cyc[0]]]
    for a, b in zip(cyc, cyc[1:]):
        seg = paths[(a, b)] if a < b else paths[(b, a)][::-1]
        expect.extend(seg[1:])
    np.testing.assert_allclose(P, np.array(expect), atol=1e-12)
    poly = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    assert tour.length == pytest.approx(poly)
    assert tour.length == pytest.approx(sum(L[a, b] for a, b in zip(cyc, cyc[1:])))


def test_order_begins_with_goal_0_and_path_is_closed():
    pts = np.random.default_rng(1).random((9, 3)) * 10
    L, paths = _straight(pts, detour=2.0)
    tour = build_tour(pts, L, paths, Params())
    assert sorted(tour.order) == list(range(9)) and tour.order[0] == 0
    assert tour.node_cycle == tour.order
    _check_path(tour, pts, L, paths)
    assert tour.length == pytest.approx(held_karp(L)[1], rel=5e-3)
    assert tour.unreachable == []
    assert "polished_length" in tour.stages and "pair_length_sum" in tour.stages


def test_backward_edges_walk_the_pair_path_reversed():
    """A square whose optimal tour must walk at least one stored path from j to i."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    L, paths = _straight(pts, detour=0.0)
    L[0, 2] = L[2, 0] = L[1, 3] = L[3, 1] = 100.0  # diagonals long: tour is the square
    paths[(0, 2)] = np.array([pts[0], [0.5, 0.5, 50], pts[2]])
    paths[(1, 3)] = np.array([pts[1], [0.5, 0.5, 50], pts[3]])
    tour = build_tour(pts, L, paths, Params())
    assert tour.length == pytest.approx(4.0)
    _check_path(tour, pts, L, paths)
    cyc = tour.node_cycle + tour.node_cycle[:1]
    assert any(a > b for a, b in zip(cyc, cyc[1:]))


def test_with_a_start_the_tour_begins_and_ends_there():
    rng = np.random.default_rng(2)
    goals = rng.random((7, 3)) * 10
    start = np.array([[-3.0, -3.0, 0.0]])
    pts = np.vstack([goals, start])
    L, paths = _straight(pts, detour=1.0)
    tour = build_tour(pts, L, paths, Params(), start_index=7)
    assert sorted(tour.order) == list(range(7))
    assert tour.node_cycle[0] == 7 and tour.node_cycle[1:] == tour.order
    np.testing.assert_array_equal(tour.path[0], start[0])
    np.testing.assert_array_equal(tour.path[-1], start[0])
    _check_path(tour, pts, L, paths)
    assert tour.length == pytest.approx(held_karp(L)[1], rel=5e-3)
    with pytest.raises(InputError):
        build_tour(pts, L, paths, Params(), start_index=3)


def test_single_goal_and_two_goals():
    p = np.array([[1.0, 2.0, 3.0]])
    t1 = build_tour(p, np.zeros((1, 1)), {}, Params())
    assert t1.order == [0] and t1.length == 0.0
    np.testing.assert_array_equal(t1.path, [p[0], p[0]])
    pts = np.array([[0, 0, 0], [3, 4, 0]], float)
    L, paths = _straight(pts, detour=0.0)
    t2 = build_tour(pts, L, paths, Params())
    assert t2.order == [0, 1] and t2.length == pytest.approx(10.0)
    _check_path(t2, pts, L, paths)
    # one goal and a start
    t3 = build_tour(pts, L, paths, Params(), start_index=1)
    assert t3.order == [0] and t3.node_cycle == [1, 0]
    np.testing.assert_array_equal(t3.path[0], pts[1])


def test_two_groups_name_the_cut_off_goals():
    pts = np.random.default_rng(3).random((6, 3))
    L, paths = _straight(pts)
    for i in (2, 5):
        for j in range(6):
            if j not in (2, 5):
                L[i, j] = L[j, i] = np.inf
                paths.pop((min(i, j), max(i, j)))
    with pytest.raises(PlanningError, match=r"goals 2, 5 cannot be reached from goals 0, 1, 3, 4"):
        build_tour(pts, L, paths, Params())


def test_cut_off_start_is_named():
    pts = np.random.default_rng(4).random((4, 3))
    L, paths = _straight(pts)
    L[3, :3] = L[:3, 3] = np.inf
    with pytest.raises(PlanningError, match="the start"):
        build_tour(pts, L, paths, Params(), start_index=3)


def test_tour_that_must_use_an_unreachable_pair_is_refused_with_names():
    """Goal 3 reaches only goal 0: any tour needs a second edge at 3, which has no path."""
    pts = np.random.default_rng(5).random((6, 3))
    L, paths = _straight(pts)
    for j in (1, 2, 4, 5):
        L[3, j] = L[j, 3] = np.inf
    with pytest.raises(PlanningError, match=r"goal 3 cannot reach goals 1, 2, 4, 5"):
        build_tour(pts, L, paths, Params())


def test_unreachable_pairs_are_reported_and_avoided():
    pts = np.random.default_rng(6).random((8, 3)) * 5
    L, paths = _straight(pts)
    L[0, 4] = L[4, 0] = L[2, 6] = L[6, 2] = np.inf
    del paths[(0, 4)], paths[(2, 6)]
    tour = build_tour(pts, L, paths, Params())
    assert tour.unreachable == [(0, 4), (2, 6)]
    assert np.isfinite(tour.length)
    _check_path(tour, pts, L, paths)


def test_missing_path_for_a_finite_pair_is_an_error_unless_straight():
    pts = np.random.default_rng(7).random((5, 3))
    L, paths = _straight(pts, detour=0.0)  # straight: mid point on the segment
    for k in list(paths):
        paths[k] = paths[k][[0, 2]]
    del paths[(0, 1)]
    tour = build_tour(pts, L, paths, Params())  # straight pairs may be left out
    assert np.isfinite(tour.length)
    L2 = L + 1.0  # nothing is straight now
    np.fill_diagonal(L2, 0)
    with pytest.raises(PlanningError, match="no path stored"):
        build_tour(pts, L2, {}, Params())


def test_path_that_does_not_join_its_goals_is_an_error():
    pts = np.random.default_rng(8).random((4, 3))
    L, paths = _straight(pts)
    for k in paths:
        paths[k] = paths[k] + 1.0
    with pytest.raises(PlanningError, match="does not run"):
        build_tour(pts, L, paths, Params())


def _scene(name: str):
    ref = json.loads((SCENES / f"{name}.ref.json").read_text())
    goals = np.array(yaml.safe_load((SCENES / ref["scene"]).read_text())["goals"], dtype=float)
    L = np.array(ref["pair_lengths"], dtype=float)
    paths = {tuple(int(v) for v in k.split("-")): np.array(p, dtype=float)
             for k, p in ref["paths"].items()}
    return goals, L, paths, ref


@pytest.mark.parametrize("name", ["paper_box_tour10", "shelves", "gate", "paper_box"])
def test_reference_scenes(name):
    goals, L, paths, ref = _scene(name)
    tour = build_tour(goals, L, paths, Params())
    assert sorted(tour.order) == list(range(len(goals))) and tour.order[0] == 0
    cyc = tour.order + tour.order[:1]
    pair_sum = sum(L[a, b] for a, b in zip(cyc, cyc[1:]))
    assert pair_sum <= 1.005 * ref["opt_tour_length"]
    assert tour.stages["pair_length_sum"] == pytest.approx(pair_sum)
    np.testing.assert_array_equal(tour.path[0], tour.path[-1])
    # the expanded path is as long as the pair lengths say (the reference paths are exact)
    assert tour.length == pytest.approx(pair_sum, rel=1e-6)
    # every goal lies on the path, in visiting order
    where = [int(np.argmin(np.linalg.norm(tour.path[:-1] - goals[g], axis=1))) for g in tour.order]
    assert where == sorted(where)
    assert all(np.linalg.norm(tour.path[w] - goals[g]) < 1e-9 for w, g in zip(where, tour.order))


def test_bad_inputs():
    with pytest.raises(InputError):
        build_tour(np.zeros((3, 2)), np.zeros((3, 3)), {}, Params())
    with pytest.raises(InputError):
        build_tour(np.zeros((3, 3)), np.zeros((2, 2)), {}, Params())
    with pytest.raises(InputError):
        build_tour(np.array([[0, 0, np.nan]]), np.zeros((1, 1)), {}, Params())


def _check_open(tour, points, L, paths):
    """An open tour: the path walks the pair paths of node_cycle, no return leg."""
    P = tour.path
    assert tour.open
    cyc = tour.node_cycle
    np.testing.assert_array_equal(P[0], points[cyc[0]])
    np.testing.assert_array_equal(P[-1], points[cyc[-1]])
    expect = [points[cyc[0]]]
    for a, b in zip(cyc, cyc[1:]):
        seg = paths[(a, b)] if a < b else paths[(b, a)][::-1]
        expect.extend(seg[1:])
    np.testing.assert_allclose(P, np.array(expect), atol=1e-12)
    assert tour.leg_lengths == pytest.approx([L[a, b] for a, b in zip(cyc, cyc[1:])])
    assert tour.length == pytest.approx(sum(tour.leg_lengths))


@pytest.mark.parametrize("name", ["paper_box_tour10", "shelves", "gate"])
def test_open_tour_on_reference_scenes(name):
    goals, L, paths, ref = _scene(name)
    n = len(goals)
    closed = build_tour(goals, L, paths, Params())
    assert not closed.open and len(closed.leg_lengths) == n
    tour = build_tour(goals, L, paths, Params({"tour.open": True}))
    assert sorted(tour.order) == list(range(n)) and tour.node_cycle == tour.order
    assert not np.array_equal(tour.path[0], tour.path[-1])
    assert len(tour.leg_lengths) == n - 1
    _check_open(tour, goals, L, paths)
    assert tour.length == pytest.approx(held_karp_open(L)[1], rel=1e-9)
    assert tour.length <= closed.length - L[closed.order[-1], closed.order[0]] + 1e-9


def test_open_tour_with_a_start_begins_there_and_ends_at_a_goal():
    rng = np.random.default_rng(12)
    goals = rng.random((8, 3)) * 10
    pts = np.vstack([goals, [[-2.0, -2.0, 0.0]]])
    L, paths = _straight(pts, detour=1.0)
    tour = build_tour(pts, L, paths, Params({"tour.open": True}), start_index=8)
    assert tour.node_cycle[0] == 8 and tour.node_cycle[1:] == tour.order
    assert sorted(tour.order) == list(range(8)) and len(tour.leg_lengths) == 8
    _check_open(tour, pts, L, paths)
    np.testing.assert_array_equal(tour.path[-1], goals[tour.order[-1]])
    assert tour.length == pytest.approx(held_karp_open(L, 8)[1], rel=1e-9)
    closed = build_tour(pts, L, paths, Params(), start_index=8)
    assert tour.length <= closed.length - L[closed.node_cycle[-1], 8] + 1e-9


def test_open_tour_tiny_cases():
    p = np.array([[1.0, 2.0, 3.0]])
    t1 = build_tour(p, np.zeros((1, 1)), {}, Params({"tour.open": True}))
    assert t1.open and t1.order == [0] and t1.length == 0.0 and len(t1.path) == 1
    pts = np.array([[0, 0, 0], [3, 4, 0]], float)
    L, paths = _straight(pts)
    t2 = build_tour(pts, L, paths, Params({"tour.open": True}))
    assert t2.order == [0, 1] and t2.length == pytest.approx(5.0) and t2.leg_lengths == [5.0]
    t3 = build_tour(pts, L, paths, Params({"tour.open": True}), start_index=1)
    assert t3.order == [0] and t3.length == pytest.approx(5.0)
    np.testing.assert_array_equal(t3.path[0], pts[1])


def test_symmetric_lengths_blockwise_equals_the_dense_formula():
    from pathcoord_ros.core.tour.tour import _symmetric_lengths

    rng = np.random.default_rng(3)
    L = rng.random((300, 300)) * 10
    L[rng.random((300, 300)) < 0.01] = np.inf  # some pairs missing in one direction
    S, unreachable = _symmetric_lengths(L, block=64)
    M = L.copy()
    np.fill_diagonal(M, 0.0)
    fin = np.isfinite(M) & np.isfinite(M.T)
    np.testing.assert_array_equal(S, np.where(fin, np.maximum(M, M.T), np.inf))
    assert unreachable == [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(~fin, 1)))]


def test_build_tour_at_size_holds_one_copy_of_the_lengths():
    """1000 goals with straight legs: the tour is built with one extra m x m array (the
    symmetric copy of the lengths) and nothing else of that size (numpy allocations traced)."""
    import tracemalloc

    pts = np.random.default_rng(5).random((1000, 3)) * 100
    L = np.sqrt(((pts[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2))
    p = Params({"tsp.polish": "oropt", "tour.open": True})
    build_tour(pts[:20], L[:20, :20], {}, p)  # compile outside the measurement
    tracemalloc.start()
    tour = build_tour(pts, L, {}, p)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert sorted(tour.order) == list(range(1000)) and tour.open
    assert peak < 1.3 * L.nbytes, peak

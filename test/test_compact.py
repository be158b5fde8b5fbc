"""Compact at thousands of goals (issue 21 item 3): pairs and distances a block at a time,
the same numbers as the all-at-once forms; the JSON written from the arrays is the
result's object; straight legs carry no path."""

from __future__ import annotations

import io
import json
import sys

import numpy as np
from common import REPO, SCENES

from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.lazy import (
    candidate_pairs,
    count_pairs,
    distance_matrix,
    lower_bounds,
    nearest,
    upper_pairs,
    visibility,
)
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict


def test_upper_pairs_are_every_pair_once_in_row_order():
    for m in (1, 2, 7, 300):
        got = [np.concatenate(x) for x in zip(*upper_pairs(m, chunk=50))] if m > 1 else []
        iu, ju = np.triu_indices(m, 1)
        if m > 1:
            assert np.array_equal(got[0], iu) and np.array_equal(got[1], ju)
        assert m > 1 or not list(upper_pairs(m))


def test_distance_matrix_is_the_broadcast_bit_for_bit():
    P = np.random.default_rng(1).normal(size=(700, 3)) * 10
    assert np.array_equal(distance_matrix(P, rows=64), np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2))


def test_nearest_and_candidates_match_a_full_sort():
    rng = np.random.default_rng(2)
    P = rng.random((60, 3))
    D = distance_matrix(P)
    nb = nearest(D, 5, rows=7)
    Dm = D.copy()
    np.fill_diagonal(Dm, np.inf)
    for i in range(60):
        assert set(nb[i].tolist()) == set(np.argsort(Dm[i])[:5].tolist())
    pairs = candidate_pairs(D, 5)
    assert pairs == sorted({(min(i, int(j)), max(i, int(j))) for i in range(60) for j in nb[i]})


def test_lower_bounds_of_many_pairs_are_bounds_of_the_nearest_and_straight_elsewhere():
    sc = scene_from_dict(_scene(40, 12))
    world = sc.world()
    P = np.asarray(sc.goals, float)
    vis = visibility(world, P)
    full = lower_bounds(world, P, vis)
    few = lower_bounds(world, P, vis, max_pairs=20)       # only every point's nearest get the one-bend bound
    D = distance_matrix(P)
    assert np.all(few <= full + 1e-12) and np.all(few >= D - 1e-12) and np.array_equal(few, few.T)
    k = max(10, 20 // len(P))
    nb = nearest(D, k)
    near = np.zeros(D.shape, dtype=bool)
    near[np.repeat(np.arange(len(P)), k), nb.ravel()] = True
    near |= near.T
    assert np.array_equal(few[near], full[near])
    assert np.array_equal(few[~near & ~np.eye(len(P), dtype=bool)], D[~near & ~np.eye(len(P), dtype=bool)])
    assert count_pairs(vis) == int(np.count_nonzero(np.triu(vis, 1)))


def _scene(goals: int, obstacles: int) -> dict:
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from bench.scenegen import generate_scene

    return generate_scene(goals, obstacles, "shelf", seed=5)


def test_written_json_is_the_results_object_without_straight_paths():
    sc = load_scene(SCENES / "shelves.yaml")
    res = plan(sc, Params())
    buf = io.StringIO()
    res.write_json(buf, extra={"scene_file": "x.yaml"}, timing={"kernels": 0.25})
    got = json.loads(buf.getvalue())
    want = json.loads(json.dumps(res.to_json()))
    want["timing"]["kernels"] = 0.25
    want["scene_file"] = "x.yaml"
    assert got == want
    g = np.asarray(got["goals"])
    world = sc.world()
    comp = np.asarray(got["pair_computed"])
    for i in range(len(g)):
        for j in range(i + 1, len(g)):
            key = f"{i}-{j}"
            if not comp[i, j]:
                assert got["pair_lengths"][i][j] is None and key not in got["pair_paths"]
            elif key in got["pair_paths"]:
                assert len(got["pair_paths"][key]) > 2 and key in got["legs"]
            else:            # a computed pair without a path: the straight segment
                assert not world.segments_blocked(g[i][None], g[j][None])[0]
                assert abs(got["pair_lengths"][i][j] - np.linalg.norm(g[j] - g[i])) <= 1e-12 * got["pair_lengths"][i][j]
    assert json.dumps(got, allow_nan=False)

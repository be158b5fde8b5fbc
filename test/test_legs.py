"""The one-leg function and the progress hook of a plan."""

from __future__ import annotations

import numpy as np
import pytest
from common import SCENES

from pathcoord_ros.core.base.errors import PlanCanceled
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.base.progress import Progress
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.legs.avoidance import PairPath
from pathcoord_ros.core.legs.leg import all_pairs, close_legs, leg_params_key, plan_leg, plan_legs, prepare_scene
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict


def test_plan_leg_is_the_papers_example():
    sc = load_scene(SCENES / "paper_box.yaml")
    leg = plan_leg(prepare_scene(sc.obstacles, sc.robot_radius), sc.goals[0], sc.goals[1], Params())
    assert abs(leg.length - 5.519453539987164) < 1e-9


def test_plan_legs_equals_all_pairs_and_keys_as_given():
    sc = load_scene(SCENES / "gate.yaml")
    world = sc.world()
    ref = all_pairs(world, sc.goals, Params()).lengths
    pairs = [(j, i) for i in range(len(sc.goals)) for j in range(i + 1, len(sc.goals))][::3]
    legs = plan_legs(prepare_scene(world), sc.goals, pairs, Params())
    assert set(legs) == set(pairs)
    for (i, j), leg in legs.items():
        assert leg.length == pytest.approx(ref[i, j], rel=1e-6)


def test_prepared_key_follows_obstacles_and_params_key_follows_leg_parameters():
    sc = load_scene(SCENES / "gate.yaml")
    assert prepare_scene(sc.obstacles, 0.0).key == prepare_scene(sc.obstacles, 0.0).key
    assert prepare_scene(sc.obstacles, 0.0).key != prepare_scene(sc.obstacles, 0.1).key
    assert prepare_scene(sc.obstacles[1:], 0.0).key != prepare_scene(sc.obstacles, 0.0).key
    p = Params()
    assert leg_params_key(p) == leg_params_key(p.with_values({"tsp.polish": "2opt"}))
    assert leg_params_key(p) != leg_params_key(p.with_values({"mga.population": 33}))


def test_progress_stages_in_order_and_legs_grow():
    sc = load_scene(SCENES / "paper_box_tour10.yaml")
    events: list[Progress] = []
    res = plan(sc, Params(), progress=events.append)
    stages = [e.stage for e in events]
    order = ["configuration_space", "legs", "tsp", "verify", "done"]
    assert [s for s in order if s in stages] == order
    assert stages.index("tsp") > max(i for i, s in enumerate(stages) if s == "legs")
    done = [e.legs_done for e in events if e.stage == "legs"]
    assert done == sorted(done) and done[-1] == events[-1].legs_total == res.pairwise.stats["pairs"]
    assert events[-1].best_length == pytest.approx(res.tour_length)
    assert all(b.elapsed >= a.elapsed for a, b in zip(events, events[1:]))


def test_cancel_from_the_callback_stops_the_plan():
    sc = load_scene(SCENES / "paper_box_tour10.yaml")
    seen: list[str] = []

    def cancel(ev: Progress) -> None:
        seen.append(ev.stage)
        if ev.stage == "legs":
            raise PlanCanceled("canceled by the test")

    with pytest.raises(PlanCanceled):
        plan(sc, Params(), progress=cancel)
    assert "tsp" not in seen
    assert np.isfinite(plan(sc, Params()).tour_length)  # nothing left behind


def test_close_legs_replaces_a_leg_longer_than_the_path_through_another_point():
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 5, 0]])
    legs = {}
    for i in range(4):
        for j in range(i + 1, 4):
            legs[(i, j)] = PairPath(i, j, float(np.linalg.norm(pts[j] - pts[i])), np.vstack([pts[i], pts[j]]))
    detour = np.vstack([pts[0], [1, 3, 0], pts[2]])        # a (valid) leg longer than 0 -> 1 -> 2
    legs[(0, 2)] = PairPath(0, 2, float(np.linalg.norm(np.diff(detour, axis=0), axis=1).sum()), detour, method="mga")
    legs[(3, 0)] = legs.pop((0, 3))                         # legs are undirected: either key works
    assert close_legs(pts, legs) == 1
    leg = legs[(0, 2)]
    assert leg.method == "closure" and leg.length == pytest.approx(2.0)
    np.testing.assert_allclose(leg.points, [[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    assert close_legs(pts, legs) == 0                       # idempotent


@pytest.mark.parametrize("kind,seed", [("shelf", 1), ("rock", 2)])
def test_legs_of_generated_scenes_are_a_metric(kind, seed):
    from bench.scenegen import generate_scene

    sc = scene_from_dict(generate_scene(10, 10, kind, seed=seed))
    world = sc.world()
    res = all_pairs(world, sc.goals, Params())
    L = res.lengths
    assert np.all(np.isfinite(L))
    # no leg longer than the path through any other goal
    assert np.all(L[:, None, :] <= L[:, :, None] + L[None, :, :] + 1e-9 * L.max())
    for (i, j), pts in res.paths.items():
        np.testing.assert_allclose(pts[[0, -1]], sc.goals[[i, j]])
        assert not world.segments_blocked(pts[:-1], pts[1:]).any()


def test_a_plan_that_cannot_finish_stops_at_its_budget():
    """Functional check only (generous margin; the figure is in bench/): 300 boxes, a
    0.5 s budget the seeding stage cannot meet."""
    import time

    from bench.scenegen import generate_scene
    from pathcoord_ros.core.base.errors import BudgetExceeded

    sc = scene_from_dict(generate_scene(5, 300, "shelf", seed=1))
    t0 = time.monotonic()
    with pytest.raises(BudgetExceeded):
        plan(sc, Params({"planning.time_budget": 0.5}))
    assert time.monotonic() - t0 < 0.5 + 5.0


def test_legs_are_the_same_for_any_batching():
    """The lockstep MGA evolves the pairs of a batch together, each from its own random
    generator: a leg's answer does not depend on which legs share its batch, nor on their
    order."""
    from bench.scenegen import generate_scene

    sc = scene_from_dict(generate_scene(12, 10, "shelf", seed=3))
    goals = np.asarray(sc.goals, dtype=float)
    prepared = prepare_scene(sc.world())
    pairs = [(i, j) for i in range(len(goals)) for j in range(i + 1, len(goals))]
    one = plan_legs(prepared, goals, pairs, Params())
    five = plan_legs(prepared, goals, pairs, Params(), chunk=5)
    rev = plan_legs(prepared, goals, pairs[::-1], Params(), chunk=17)
    assert sum(v.evaluations > 0 for v in one.values()) >= 10
    for key, leg in one.items():
        assert five[key].length == leg.length and rev[key].length == leg.length, key
        assert np.array_equal(five[key].points, leg.points) and five[key].method == leg.method

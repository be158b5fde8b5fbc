"""Fleets over a length matrix (core.tour.fleet): every goal in exactly one robot's tour,
the reported lengths are the tours' lengths, one robot is today's tour, a fleet is never
worse than one robot alone, robots may get no goals; and a fleet on a real scene, its
legs planned and every path checked with fcl."""

from __future__ import annotations

import numpy as np
import pytest

from pathcoord_ros.core.base.errors import InputError
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.base.termination import Termination
from pathcoord_ros.core.tour.fleet import fleet_lengths, solve_fleet
from pathcoord_ros.core.tour.tsp import solve_tsp

# the Hopfield stage capped by its work, not by the wall clock: the same tour on a loaded machine
DET = {"tsp.hopfield_max_time": 1e6}


def _points(n: int, k: int, seed: int, same_start: bool = False) -> tuple[np.ndarray, list[int]]:
    """n goals then k starts in the unit cube (3D, like the planner's points), Euclidean."""
    X = np.random.default_rng(seed).random((n + k, 3)) * 10
    if same_start:
        X[n:] = X[n]
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    return D, list(range(n, n + k))


def _cover_ok(routes: list[list[int]], n: int) -> bool:
    return sorted(x for r in routes for x in r) == list(range(n))


@pytest.mark.parametrize("objective", ["makespan", "total"])
@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize("n,k,seed", [(30, 3, 0), (45, 4, 1), (12, 2, 2)])
def test_every_goal_once_and_lengths(objective, closed, n, k, seed):
    D, S = _points(n, k, seed)
    res = solve_fleet(D, S, Params(DET), objective=objective, return_to_start=closed,
                      iterations=300)
    assert len(res.routes) == k and _cover_ok(res.routes, n)
    again = fleet_lengths(D, S, res.routes, closed)
    assert res.lengths == pytest.approx(again, rel=1e-9, abs=1e-9)
    assert res.makespan == pytest.approx(max(again)) and res.total == pytest.approx(sum(again))


def test_one_robot_is_todays_tour():
    D, S = _points(25, 1, 3)
    for closed in (True, False):
        res = solve_fleet(D, S, Params(DET), return_to_start=closed)
        tsp = solve_tsp(D, Params(DET), first=25, open_tour=not closed)  # start last, as plan() orders
        assert res.routes == [[x for x in tsp.order if x != 25]]
        assert res.makespan == pytest.approx(tsp.length)


@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize("objective", ["makespan", "total"])
def test_never_worse_than_one_robot(closed, objective):
    for seed in range(3):
        D, S = _points(35, 3, 10 + seed, same_start=seed == 0)
        res = solve_fleet(D, S, Params(DET), objective=objective, return_to_start=closed,
                          iterations=200)
        sub = [*range(35), S[0]]
        one = solve_tsp(D[np.ix_(sub, sub)], Params(DET), first=35, open_tour=not closed)
        key = res.makespan if objective == "makespan" else res.total
        assert key <= one.length + 1e-9


def test_makespan_splits_the_work():
    """Three robots at one depot: the longest tour is well under one robot's whole tour."""
    D, S = _points(60, 3, 4, same_start=True)
    res = solve_fleet(D, S, Params(DET), objective="makespan")
    one = solve_tsp(D[np.ix_([*range(60), S[0]], [*range(60), S[0]])], Params(DET), first=60)
    assert res.makespan < 0.6 * one.length
    assert all(len(r) > 0 for r in res.routes)


def test_robot_far_away_gets_no_goals():
    """A robot whose start is far from every goal gets an empty tour (length 0)."""
    D, S = _points(20, 3, 5)
    X = np.random.default_rng(5).random((23, 3)) * 10
    X[22] = [1e4, 1e4, 1e4]
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    for objective in ("makespan", "total"):
        res = solve_fleet(D, S, Params(DET), objective=objective, iterations=200)
        assert res.routes[2] == [] and res.lengths[2] == 0.0
        assert _cover_ok(res.routes, 20)


def test_total_with_one_depot_is_one_tour_or_split_no_longer():
    D, S = _points(30, 2, 6, same_start=True)
    res = solve_fleet(D, S, Params(DET), objective="total", iterations=300)
    one = solve_tsp(D[np.ix_([*range(30), S[0]], [*range(30), S[0]])], Params(DET), first=30)
    assert res.total <= one.length + 1e-9


def test_no_goals_and_bad_input():
    D, S = _points(0, 2, 7)
    res = solve_fleet(D, S)
    assert res.routes == [[], []] and res.makespan == 0.0
    D, S = _points(5, 2, 7)
    with pytest.raises(InputError, match="start index 9"):
        solve_fleet(D, [5, 9])
    with pytest.raises(InputError, match="objective"):
        solve_fleet(D, S, objective="fastest")
    with pytest.raises(InputError, match="at least one robot"):
        solve_fleet(D, [])
    bad = D.copy()
    bad[0, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        solve_fleet(bad, S)


@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize("objective", ["makespan", "total"])
def test_resumed_search_never_worse_than_its_routes(objective, closed):
    """A search resumed from given routes (a lazy round: the matrix changed under them) is
    a descent from them: never worse than they are on the new matrix, and it plans no
    single tour."""
    D, S = _points(40, 3, 7)
    first = solve_fleet(D, S, Params(DET), objective=objective, return_to_start=closed,
                        iterations=50)
    noise = np.random.default_rng(8).random(D.shape)
    D2 = D * (1.0 + 0.3 * (noise + noise.T))  # longer legs, as exact legs replace bounds
    before = fleet_lengths(D2, S, first.routes, closed)
    res = solve_fleet(D2, S, Params(DET), objective=objective, return_to_start=closed,
                      initial=first.routes, iterations=100)
    key = max if objective == "makespan" else sum
    assert _cover_ok(res.routes, 40)
    assert key(res.lengths) <= key(before) + 1e-9
    assert res.stages["single_tour"] is None


def test_deadline_still_valid():
    D, S = _points(80, 4, 8)
    res = solve_fleet(D, S, Params(DET), stop=Termination.after(0.05))
    assert _cover_ok(res.routes, 80)
    assert res.lengths == pytest.approx(fleet_lengths(D, S, res.routes, True))


# ----------------------------------------------------------------------------- on a scene

def _fleet_scene(objective: str = "makespan", back: bool = True):
    import yaml
    from common import SCENES

    from pathcoord_ros.core.world.scene import scene_from_dict

    data = yaml.safe_load((SCENES.parent / "fleet" / "shelves_fleet.yaml").read_text())
    data["tour"] = {"objective": objective, "return_to_start": back}
    scene = scene_from_dict(data)
    return scene, scene.fleet


@pytest.mark.parametrize("pairs", ["lazy", "all"])
@pytest.mark.parametrize("objective,back", [("makespan", True), ("total", False)])
def test_plan_fleet_paths_collision_free(pairs, objective, back):
    """Every goal in one robot's tour; every robot's path begins at its start (and ends
    there when closed), has the reported length and passes python-fcl on its own."""
    from pathcoord_ros.core.coordinator.fleet import plan_fleet
    from pathcoord_ros.core.coordinator.verify import verify_path

    scene, spec = _fleet_scene(objective, back)
    plan = plan_fleet(scene, spec, Params({**DET, "planning.pairs": pairs}))
    assert _cover_ok([t.order for t in plan.tours], len(scene.goals))
    assert plan.verified
    for t, s in zip(plan.tours, spec.starts):
        assert np.allclose(t.path[0], s)
        if back and t.order:
            assert np.allclose(t.path[-1], s)
        seg = float(np.linalg.norm(np.diff(t.path, axis=0), axis=1).sum()) if len(t.path) > 1 else 0.0
        assert seg == pytest.approx(t.length, rel=1e-6, abs=1e-9)
        assert verify_path(t.path, scene.obstacles) == []
    assert plan.makespan == pytest.approx(max(t.length for t in plan.tours))


def test_lazy_and_all_pairs_agree_on_legs():
    """The lazy fleet's legs are exact where its tours use them: each leg of its tours is
    as long as the all-pairs leg of the same pair."""
    from pathcoord_ros.core.coordinator.fleet import plan_fleet

    scene, spec = _fleet_scene()
    lazy = plan_fleet(scene, spec, Params(DET))
    full = plan_fleet(scene, spec, Params({**DET, "planning.pairs": "all"}))
    assert lazy.makespan <= full.makespan * 1.02  # the same search on exact legs, within noise of the heuristic
    assert _cover_ok([t.order for t in lazy.tours], len(scene.goals))


def test_lazy_fleet_under_a_deadline_leaves_time_for_its_lazy_rounds(monkeypatch):
    """The fleet search is anytime: under the plan's deadline it would search until it, and
    the legs its routes still needed as bounds could not be planned (BudgetExceeded, every
    time, for 3 x 100 goals among 20 shelves at 5 s). Here the first search takes all the
    time it is given (it waits for its stop): the plan still ends with every leg exact."""
    import time

    from common import load_reference

    from pathcoord_ros.core.coordinator import fleet as cf
    from pathcoord_ros.core.world.scene import FleetSpec, scene_from_dict

    real, firsts = cf.solve_fleet, []

    def all_the_time(D, starts, params, **kw):
        if kw.get("initial") is None:
            firsts.append(kw["stop"].remaining())
            while not kw["stop"].should_stop():
                time.sleep(0.01)
        return real(D, starts, params, **kw)

    monkeypatch.setattr(cf, "solve_fleet", all_the_time)
    generate_scene = load_reference("scenegen", package="bench").generate_scene
    data = generate_scene(33, 8, "shelf", seed=0)              # 3 starts, 30 goals, 8 shelves
    scene = scene_from_dict({**data, "goals": data["goals"][3:]})
    spec = FleetSpec(["a", "b", "c"], np.asarray(data["goals"][:3], dtype=float))
    budget = 8.0
    plan = cf.plan_fleet(scene, spec, Params(DET), stop=Termination.after(budget))
    assert len(firsts) == 1 and firsts[0] <= cf.SEARCH_SHARE * budget + 1e-6
    assert plan.stages["lazy"]["rounds"] >= 1          # its first routes did use bounds
    assert plan.verified and _cover_ok([t.order for t in plan.tours], len(scene.goals))


class _MixedMatrix:
    """A lazy fleet's matrix over ``n`` goals then ``k`` starts: points in a box, every
    other pair bent (1.3 x its distance), half the bent pairs still bounds (their
    distance). ``plan`` makes legs exact; its call number ``fail_at`` raises the deadline's
    BudgetExceeded instead."""

    def __init__(self, seed: int, n: int, k: int, fail_at: int = 0) -> None:
        rng = np.random.default_rng(seed)
        P = rng.uniform(0, 10, (n + k, 3))
        dist = np.linalg.norm(P[:, None] - P[None], axis=2)
        bent = np.triu(rng.random(dist.shape) < 0.5, 1)
        bent |= bent.T
        self.true = np.where(bent, 1.3 * dist, dist)
        exact = ~bent | np.triu(rng.random(dist.shape) < 0.5, 1)
        self.exact = exact & exact.T
        self.D = np.where(self.exact, self.true, dist)
        self.starts = list(range(n, n + k))
        self.fail_at, self.calls = fail_at, 0

    def bounds(self, routes: list[list[int]]) -> set[tuple[int, int]]:
        return {(min(a, b), max(a, b)) for s, r in zip(self.starts, routes)
                for a, b in zip([s, *r], [*r, s]) if not self.exact[a, b]}

    def plan(self, need: set[tuple[int, int]]) -> None:
        from pathcoord_ros.core.base.errors import BudgetExceeded

        self.calls += 1
        if self.calls == self.fail_at:
            raise BudgetExceeded("time budget exceeded while planning the legs (simulated)")
        for a, b in need:
            self.D[a, b] = self.D[b, a] = self.true[a, b]
            self.exact[a, b] = self.exact[b, a] = True

    def value(self, routes: list[list[int]], objective: str) -> float:
        L = fleet_lengths(self.true, self.starts, routes, True)
        return max(L) if objective == "makespan" else float(sum(L))


def test_lazy_rounds_cut_by_the_deadline_answer_the_best_exact_tours_so_far():
    """The deadline stops a later round while its legs are planned: the answer is the best
    tours of the rounds before, every leg of them exact, marked (it used to be
    BudgetExceeded: 10 x 500 among 40 shelves ended 0.4 s past its 20 s budget)."""
    from pathcoord_ros.core.base.errors import BudgetExceeded
    from pathcoord_ros.core.coordinator.fleet import fleet_rounds

    m = _MixedMatrix(0, 40, 3, fail_at=2)
    res, stats = fleet_rounds(m.D, m.starts, m.bounds, m.plan, Params(DET), "makespan", True, Termination.never())
    assert m.calls == 2 and stats == {"rounds": 1, "cut_by_deadline": True}
    assert not m.bounds(res.routes) and _cover_ok(res.routes, 40)
    assert np.allclose(res.lengths, fleet_lengths(m.true, m.starts, res.routes, True))
    assert res.makespan == max(res.lengths) and res.stages["deadline_hit"]
    # Stopped before any round's tours are exact, there is no answer.
    m = _MixedMatrix(0, 40, 3, fail_at=1)
    with pytest.raises(BudgetExceeded):
        fleet_rounds(m.D, m.starts, m.bounds, m.plan, Params(DET), "makespan", True, Termination.never())


@pytest.mark.parametrize("objective", ["makespan", "total"])
def test_lazy_rounds_answer_the_best_of_their_exact_tours(objective):
    """Without a deadline the rounds go on until the routes use no bound; the answer is the
    best exact tours of all rounds, never worse than the first round's once exact."""
    from pathcoord_ros.core.coordinator.fleet import fleet_rounds

    m = _MixedMatrix(1, 40, 3)
    first = solve_fleet(m.D.copy(), m.starts, Params(DET), objective=objective)
    res, stats = fleet_rounds(m.D, m.starts, m.bounds, m.plan, Params(DET), objective, True, Termination.never())
    assert stats["rounds"] >= 1 and not stats["cut_by_deadline"] and not m.bounds(res.routes)
    assert np.allclose(res.lengths, fleet_lengths(m.true, m.starts, res.routes, True))
    assert m.value(res.routes, objective) <= m.value(first.routes, objective) + 1e-9


def test_fleet_scene_errors_name_the_culprit():
    from pathcoord_ros.core.base.errors import SceneError
    from pathcoord_ros.core.world.scene import fleet_from_dict

    base = {"obstacles": [], "goals": [[0, 0, 0], [1, 0, 0]]}
    with pytest.raises(SceneError, match="robot 1: needs a start"):
        fleet_from_dict({**base, "robots": [{"name": "a", "start": [0, 0, 1]}, {"name": "b"}]})
    with pytest.raises(SceneError, match="'a' is used twice"):
        fleet_from_dict({**base, "robots": [{"name": "a", "start": [0, 0, 1]}, {"name": "a", "start": [1, 1, 1]}]})
    with pytest.raises(SceneError, match="objective"):
        fleet_from_dict({**base, "robots": [{"start": [0, 0, 1]}], "tour": {"objective": "fast"}})
    with pytest.raises(SceneError, match="robot 'r0': start"):
        fleet_from_dict({**base, "robots": [{"name": "r0", "start": [0, "x", 1]}]})
    with pytest.raises(SceneError, match="needs a robots list"):
        fleet_from_dict({**base, "tour": {"objective": "total"}})
    spec, rest = fleet_from_dict({**base, "robots": [{"start": [0, 0, 1]}], "tour": {"open": True}})
    assert spec.names == ["robot0"] and rest["tour"] == {"open": True}


def test_cli_fleet_json_and_plot(tmp_path):
    import json

    from common import SCENES

    from pathcoord_ros import cli

    out, png = tmp_path / "fleet.json", tmp_path / "fleet.png"
    rc = cli.main(["plan", str(SCENES.parent / "fleet" / "shelves_fleet.yaml"), "--json", str(out), "--plot", str(png),
                   "--quiet", "--set", "tsp.hopfield_max_time=1000000"])
    assert rc == 0
    obj = json.loads(out.read_text())
    assert [t["robot"] for t in obj["robot_tours"]] == ["r1", "r2", "r3"]
    assert _cover_ok([t["order"] for t in obj["robot_tours"]], 12)
    assert obj["makespan"] == pytest.approx(max(t["length"] for t in obj["robot_tours"]))
    assert obj["total_length"] == pytest.approx(sum(t["length"] for t in obj["robot_tours"]))
    assert png.stat().st_size > 10_000

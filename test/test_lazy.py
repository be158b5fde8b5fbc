"""The lazy tour search and the leg executors (issue 10): bounds, quality, workers, Ray."""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time

import numpy as np
import pytest
from common import REPO, SCENES

from pathcoord_ros.core.base.errors import BudgetExceeded, ParameterError, PlanCanceled
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.base.progress import Progress
from pathcoord_ros.core.coordinator.lazy import candidate_pairs, lower_bounds, visibility
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.legs.executor import LegExecutor, batches
from pathcoord_ros.core.legs.leg import all_pairs, prepare_scene
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict

if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
from bench.scenegen import generate_scene  # noqa: E402

SHARED = sorted(p.name[:-5] for p in SCENES.glob("*.yaml"))


def _plan(scene, **values):
    return plan(scene, Params({"planning.time_budget": 0, **values}))


@pytest.mark.parametrize("name", ["gate", "shelves", "columns"])
def test_lower_bounds_never_exceed_the_planned_legs(name):
    sc = load_scene(SCENES / f"{name}.yaml")
    world = sc.world()
    vis = visibility(world, sc.goals)
    D = lower_bounds(world, sc.goals, vis)
    L = all_pairs(world, sc.goals, Params()).lengths
    straight = np.linalg.norm(sc.goals[:, None] - sc.goals[None], axis=2)
    assert np.all(D <= L + 1e-12)
    assert np.all(D >= straight - 1e-12)
    assert np.allclose(D[vis], L[vis])
    # the one-bend bound is a real improvement over the straight line on blocked pairs
    b = ~vis
    assert np.mean(D[b] > straight[b] * (1 + 1e-9)) > 0.9
    assert (D[b] - straight[b]).sum() > 0.1 * (L[b] - straight[b]).sum()


def test_candidate_pairs_are_the_k_nearest():
    rng = np.random.default_rng(3)
    P = rng.uniform(size=(30, 3))
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    cand = set(candidate_pairs(D, 4))
    for i in range(30):
        for j in np.argsort(D[i])[1:5]:
            assert (min(i, j), max(i, j)) in cand
    assert all(i < j for i, j in cand)
    assert len(cand) <= 30 * 4


@pytest.mark.parametrize("name", SHARED)
def test_lazy_tour_equals_all_pairs_on_every_shared_scene(name):
    sc = load_scene(SCENES / f"{name}.yaml")
    lazy = _plan(sc)
    full = _plan(sc, **{"planning.pairs": "all"})
    assert lazy.verified and full.verified
    assert lazy.tour_length <= full.tour_length * (1 + 1e-3)
    n = len(sc.goals)
    if n > 3:
        assert lazy.pairwise.stats["pairs"] <= full.pairwise.stats["pairs"]
    assert full.computed.all()


@pytest.mark.parametrize("goals,obstacles,kind,seed", [(14, 6, "shelf", 2), (18, 8, "rock", 4),
                                                       (24, 10, "shelf", 7)])
def test_lazy_tour_within_a_tenth_percent_of_all_pairs_on_generated_scenes(goals, obstacles, kind, seed):
    sc = scene_from_dict(generate_scene(goals, obstacles, kind, seed=seed))
    lazy = _plan(sc)
    full = _plan(sc, **{"planning.pairs": "all"})
    assert lazy.tour_length <= full.tour_length * (1 + 1e-3)
    lz = lazy.pairwise.stats["lazy"]
    assert lz["bent_planned"] < full.pairwise.stats["bent"]  # it is lazy
    # the tour's every leg is exact (planned)
    cyc = lazy.tour.node_cycle
    assert all(lazy.computed[a, b] for a, b in zip(cyc, cyc[1:] + cyc[:1]))


def test_json_reports_computed_pairs_and_nulls_elsewhere(tmp_path):
    from pathcoord_ros.cli import main

    sc = SCENES / "shelves.yaml"
    out = tmp_path / "lazy.json"
    assert main(["plan", str(sc), "--json", str(out), "-q"]) == 0
    obj = json.loads(out.read_text())
    comp = np.array(obj["pair_computed"], dtype=bool)
    n = len(obj["goals"])
    assert comp.shape == (n, n) and (comp == comp.T).all() and not comp.all()
    for i in range(n):
        for j in range(n):
            if i != j and not comp[i, j]:
                assert obj["pair_lengths"][i][j] is None
                assert f"{min(i, j)}-{max(i, j)}" not in obj["pair_paths"]
    for key in obj["pair_paths"]:
        i, j = map(int, key.split("-"))
        assert comp[i, j] and obj["pair_lengths"][i][j] is not None
    assert obj["pairwise"]["mode"] == "lazy" and obj["pairwise"]["pairs_total"] == n * (n - 1) // 2
    out2 = tmp_path / "all.json"
    assert main(["plan", str(sc), "--all-pairs", "--json", str(out2), "-q"]) == 0
    obj2 = json.loads(out2.read_text())
    assert np.array(obj2["pair_computed"]).all()
    # every pair has a path but the straight ones, which are the segment between their goals
    g = np.array(obj2["goals"])
    world = load_scene(sc).world()
    for i in range(n):
        for j in range(i + 1, n):
            p = obj2["pair_paths"].get(f"{i}-{j}")
            if p is None:
                assert not world.segments_blocked(g[i][None], g[j][None])[0]
                assert obj2["pair_lengths"][i][j] == pytest.approx(np.linalg.norm(g[j] - g[i]), rel=1e-12)
            else:
                assert len(p) > 2 and world.segments_blocked(g[i][None], g[j][None])[0]
    assert obj2["legs"] and all(r["bends"] >= 1 for r in obj2["legs"].values())
    assert obj2["tour_length"] == pytest.approx(obj["tour_length"], rel=1e-3)


def test_batches_depend_on_the_request_only():
    pairs = [(5, 1), (1, 5), (2, 3), (0, 9), (3, 2)] + [(i, i + 1) for i in range(10, 80)]
    b = batches(pairs)
    flat = [p for x in b for p in x]
    assert flat == sorted({(min(i, j), max(i, j)) for i, j in pairs})
    assert b == batches(list(reversed(pairs)))


@pytest.fixture
def pool_always(monkeypatch):
    """Workers start for any request (by default only for large ones)."""
    import pathcoord_ros.core.legs.executor as executor

    monkeypatch.setattr(executor, "POOL_MIN_PAIRS", 0)


def test_workers_do_not_change_the_answer(pool_always):
    sc = load_scene(SCENES / "gate.yaml")
    one = _plan(sc, **{"planning.pairs": "all", "planning.workers": 1})
    two = _plan(sc, **{"planning.pairs": "all", "planning.workers": 2})
    assert one.pairwise.stats["executor"] == "in-process"
    assert two.pairwise.stats["executor"] == "processes x 2"
    assert np.array_equal(one.pair_lengths, two.pair_lengths)
    assert one.pair_paths.keys() == two.pair_paths.keys()
    for k, p in one.pair_paths.items():
        assert np.array_equal(p, two.pair_paths[k])
    assert one.order == two.order and one.tour_length == two.tour_length
    lazy1 = _plan(sc, **{"planning.workers": 1})
    lazy2 = _plan(sc, **{"planning.workers": 2})
    assert lazy1.order == lazy2.order and lazy1.tour_length == lazy2.tour_length
    assert np.array_equal(lazy1.computed, lazy2.computed)


def _blocked_pairs(sc):
    vis = visibility(sc.world(), sc.goals)
    return [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(~vis, 1)))]


def test_cancel_stops_the_pool_at_once(pool_always):
    sc = load_scene(SCENES / "dense_shelves.yaml")
    seen: list[Progress] = []

    def cancel(ev: Progress) -> None:
        seen.append(ev)
        if ev.stage == "legs" and ev.legs_done > 22:  # after the first batch came back
            raise PlanCanceled("canceled by the test")

    t0 = time.monotonic()
    with pytest.raises(PlanCanceled):
        plan(sc, Params({"planning.pairs": "all", "planning.workers": 2, "planning.time_budget": 0}),
             progress=cancel)
    assert time.monotonic() - t0 < 60
    assert "tsp" not in [e.stage for e in seen]
    assert any(e.legs_done > 22 for e in seen)
    assert mp.active_children() == []  # the pool's workers are gone


_ORPHAN_CHILD = r"""
import json, os, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
from multiprocessing import forkserver
import pathcoord_ros.core.legs.executor as executor
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.legs.leg import prepare_scene
from pathcoord_ros.core.world.scene import load_scene
executor.POOL_MIN_PAIRS = 0
sc = load_scene(sys.argv[2])
ex = executor.LegExecutor(prepare_scene(sc.world()), np.asarray(sc.goals), Params({"planning.workers": 2}))
n = len(sc.goals)
ex.plan([(i, j) for i in range(n) for j in range(i + 1, n)][:40])
# The state a forced stop can leave: a worker killed while it held the task queue's lock
# (the pool starts others, which wait for that lock forever, deaf to the pipe's end) ...
pool = ex._backend.pool
for p in list(pool._pool):
    os.kill(p.pid, 9)
import time
time.sleep(1.0)
pids = [p.pid for p in pool._pool] + [forkserver._forkserver._forkserver_pid]
with open(sys.argv[3], "w") as f:
    json.dump(pids, f)
os._exit(0)  # ... and the planner gone without closing its pool
"""


def test_pool_workers_and_forkserver_end_when_their_planner_is_gone(tmp_path):
    import json
    import os
    import subprocess

    out, err = tmp_path / "pids.json", tmp_path / "stderr.txt"
    with open(err, "w") as ef:  # files, not pipes: processes left behind would hold a pipe open
        rc = subprocess.run([sys.executable, "-c", _ORPHAN_CHILD, str(REPO), str(SCENES / "gate.yaml"), str(out)],
                            stdout=subprocess.DEVNULL, stderr=ef, timeout=300).returncode
    assert rc == 0, err.read_text()
    pids = json.loads(out.read_text())
    assert len(pids) == 3

    def alive(pid: int) -> bool:
        try:
            with open(f"/proc/{pid}/stat", "rb") as f:
                return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
        except OSError:
            return False

    end = time.monotonic() + 15.0
    while any(alive(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.1)
    left = [p for p in pids if alive(p)]
    for p in left:  # never leave them behind, whatever the outcome
        os.kill(p, 9)
    assert left == [], f"processes {left} outlived the planner that started them"


def test_budget_holds_with_workers(pool_always):
    # a scene whose all-pairs plan takes many seconds on any machine (40 goals among 60
    # rocks: 780 legs, most blocked), so a 1 s budget cannot be met
    sc = scene_from_dict(generate_scene(40, 60, "rock", seed=11))
    t0 = time.monotonic()
    with pytest.raises(BudgetExceeded):
        plan(sc, Params({"planning.pairs": "all", "planning.workers": 2, "planning.time_budget": 1.0}))
    assert time.monotonic() - t0 < 30
    assert mp.active_children() == []


def test_lazy_progress_grows_its_total_and_ends_equal():
    sc = scene_from_dict(generate_scene(30, 8, "shelf", seed=5))
    events: list[Progress] = []
    res = plan(sc, Params({"planning.time_budget": 0}), progress=events.append)
    legs = [e for e in events if e.stage == "legs"]
    assert [e.legs_done for e in legs] == sorted(e.legs_done for e in legs)
    assert [e.legs_total for e in legs] == sorted(e.legs_total for e in legs)
    assert legs[-1].legs_done == legs[-1].legs_total == res.pairwise.stats["pairs"]
    assert events[-1].stage == "done" and events[-1].legs_total == res.pairwise.stats["pairs"]
    assert res.pairwise.stats["pairs"] < res.pairwise.stats["pairs_total"]


def test_executor_ray_without_ray_says_so(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    sc = load_scene(SCENES / "gate.yaml")
    params = Params({"planning.executor": "ray", "planning.pairs": "all"})
    with pytest.raises(ParameterError, match="requirements-ray.txt"):
        with LegExecutor(prepare_scene(sc.world()), sc.goals, params) as ex:
            ex.plan(_blocked_pairs(sc))


def test_ray_answers_equal_local(pool_always):
    ray = pytest.importorskip("ray")
    sc = load_scene(SCENES / "gate.yaml")
    pairs = _blocked_pairs(sc)
    prepared = prepare_scene(sc.world())
    with LegExecutor(prepared, sc.goals, Params({"planning.workers": 1})) as ex:
        local = ex.plan(pairs)
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        with LegExecutor(prepared, sc.goals, Params({"planning.executor": "ray", "planning.workers": 2})) as ex:
            remote = ex.plan(pairs)
            assert ex.description == "ray x 2"
        res = _plan(sc, **{"planning.executor": "ray", "planning.workers": 2})
        ref = _plan(sc, **{"planning.workers": 1})
    finally:
        if started_here:
            ray.shutdown()
    assert remote.keys() == local.keys()
    for k in local:
        assert remote[k].length == local[k].length
        assert np.array_equal(remote[k].points, local[k].points)
    assert res.order == ref.order and res.tour_length == ref.tour_length

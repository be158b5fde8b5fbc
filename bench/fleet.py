"""Hand-run fleet benchmark: k robots share the goals of a shelves scene, exact legs.

    .venv/bin/python bench/fleet.py [--cases 3x50,10x500:0] [--limit 30] [--json out.json]

For every case (robots x goals of a seeded shelves scene, bench/scenegen.py; the robots'
starts are the scene's first free points) the exact leg of every pair of points is
planned once (``legs.leg.all_pairs``: MGA + RCA, closed to a metric; cached under
bench/results/cache/ by the case's key and the core sources' fingerprint, so that a re-run
of the same core compares on the same matrix and another core plans its own),
then, on that SAME length matrix, side by side:

* ``ours``: ``core.tour.fleet.solve_fleet`` under its deadline (2 s for 3 x 50, 20 s for
  10 x 500), makespan and total objectives, closed tours (``return_to_start``) and open;
* ``OR-Tools`` (routing, guided local search, ``--limit`` s): the makespan with a global
  span cost (100 x the longest route, plus the arc costs), and the total;
* ``PyVRP`` (``--limit`` s): the total (it has no makespan objective).

The ratios: our makespan / OR-Tools' (target <= 1.01) and our total / PyVRP's (target
<= 1.005). The stages of our search (insertion, fleet local search, ruin and recreate,
route polish) and what the Hopfield seeding of each route adds are printed beside them.
CPU and wall time; the load (``os.getloadavg``) is recorded with the results.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import core_fingerprint, machine_stamp, md_table, stamp_line  # noqa: E402
from bench.scenegen import generate_scene  # noqa: E402

CACHE = ROOT / "bench" / "results" / "cache"
DEADLINES = {50: 2.0, 500: 20.0}
BEFORE = "3e189a5"
"""The commit whose fleet search this one's is measured against (``--before``)."""
INT_SCALE = 1000.0  # lengths -> integer costs for OR-Tools and PyVRP (millimetres on metres)


def case_matrix(robots: int, goals: int, obstacles: int, seed: int) -> tuple[np.ndarray, list[int]]:
    """The exact leg lengths over the goals and the robots' starts (starts last)."""
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.legs.leg import all_pairs
    from pathcoord_ros.core.world.scene import scene_from_dict

    key = f"fleet_{robots}x{goals}_o{obstacles}_s{seed}_core{core_fingerprint()}.npy"
    CACHE.mkdir(parents=True, exist_ok=True)
    scene_d = generate_scene(goals + robots, obstacles, "shelf", seed=seed)
    pts = scene_d["goals"]
    scene_d["goals"] = pts[robots:] + pts[:robots]  # starts last
    if (CACHE / key).exists():
        D = np.load(CACHE / key)
    else:
        scene = scene_from_dict(scene_d)
        t0 = time.perf_counter()
        res = all_pairs(scene.world(), scene.goals, Params())
        D = np.asarray(res.lengths, dtype=float)
        print(f"  legs of {len(pts)} points: {time.perf_counter() - t0:.1f} s", flush=True)
        np.save(CACHE / key, D)
    return D, list(range(goals, goals + robots))


class LazyCase:
    """A fleet case on a shelves scene with the legs the product plans (``planning.pairs:
    lazy``, as ``coordinator.fleet``): lower bounds for every pair, exact legs (MGA + RCA,
    in this process) for every point's nearest blocked pairs, then for every leg a
    solver's routes use that is still a bound (``exact``). ``D`` is the mixed matrix
    (exact where ``computed``), cached under bench/results/cache/ by the case's key and
    the core sources' fingerprint."""

    def __init__(self, robots: int, goals: int, obstacles: int, seed: int) -> None:
        from pathcoord_ros.core.base.params import Params
        from pathcoord_ros.core.coordinator.lazy import LazyConfig, candidate_pairs, lower_bounds, visibility
        from pathcoord_ros.core.legs.executor import LegExecutor
        from pathcoord_ros.core.legs.leg import prepare_scene
        from pathcoord_ros.core.world.scene import scene_from_dict

        self.key = CACHE / f"fleet_lazy_{robots}x{goals}_o{obstacles}_s{seed}_core{core_fingerprint()}.npz"
        scene_d = generate_scene(goals + robots, obstacles, "shelf", seed=seed)
        pts = scene_d["goals"]
        scene_d["goals"] = pts[robots:] + pts[:robots]  # starts last
        scene = scene_from_dict(scene_d)
        self.points = np.asarray(scene.goals, dtype=float)
        self.starts = list(range(goals, goals + robots))
        params = Params({"planning.workers": 1})
        world = scene.world()
        self.legs_s = 0.0
        t0 = time.perf_counter()
        if self.key.exists():
            got = np.load(self.key)
            self.D, self.computed = got["D"], got["computed"]
            self.legs_s = float(got["legs_s"])
        else:
            vis = visibility(world, self.points)
            self.D = lower_bounds(world, self.points, vis)
            self.computed = vis.copy()
        self.ex = LegExecutor(prepare_scene(world), self.points, params)
        if not self.key.exists():
            self.exact(candidate_pairs(self.D, params.config(LazyConfig).lazy_candidates))
        print(f"  lazy legs of {len(self.points)} points: {time.perf_counter() - t0:.1f} s", flush=True)

    def exact(self, pairs) -> int:
        """Plan the pairs still bounds; how many (the matrix cached after)."""
        need = sorted({(min(i, j), max(i, j)) for i, j in pairs if i != j and not self.computed[i, j]})
        if need:
            t0 = time.perf_counter()
            for (i, j), pp in self.ex.plan(need).items():
                self.D[i, j] = self.D[j, i] = pp.length
                self.computed[i, j] = self.computed[j, i] = True
            self.legs_s += time.perf_counter() - t0
            np.savez(self.key, D=self.D, computed=self.computed, legs_s=self.legs_s)
        return len(need)

    def bounds_used(self, routes: list[list[int]], closed: bool) -> list[tuple[int, int]]:
        """The legs of the routes that are still lower bounds."""
        out = []
        for s, r in zip(self.starts, routes):
            nodes = [s, *r] + ([s] if closed and r else [])
            out += [(a, b) for a, b in zip(nodes, nodes[1:]) if not self.computed[a, b]]
        return out

    def exact_lengths(self, routes: list[list[int]], closed: bool) -> tuple[float, float, int]:
        """(makespan, total, legs that were bounds) of the routes once their legs are exact."""
        n = self.exact(self.bounds_used(routes, closed))
        L = _lengths(self.D, self.starts, routes, closed)
        return max(L), float(sum(L)), n


def run_ours_lazy(case: LazyCase, objective: str, closed: bool, budget: float) -> dict[str, Any]:
    """Ours as the product's lazy fleet search runs it (``coordinator.fleet.fleet_rounds``,
    with the case's legs): the first search under its share of the budget, the bound legs
    its routes use planned, the search resumed from its routes until every leg it uses is
    exact; past the deadline, the best exact routes of the rounds before
    (``cut_by_deadline``). ``within_budget``: it ended by the deadline."""
    from pathcoord_ros.core.base.termination import Termination
    from pathcoord_ros.core.coordinator.fleet import fleet_rounds

    w0, c0 = time.perf_counter(), time.process_time()
    stop = Termination.after(budget) if budget > 0 else Termination.never()
    legs = [0]

    def plan(need: set[tuple[int, int]]) -> None:
        legs[0] += case.exact(sorted(need))

    res, stats = fleet_rounds(case.D, case.starts, lambda routes: set(case.bounds_used(routes, closed)), plan,
                              None, objective, closed, stop)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    _check_cover(res.routes, len(case.D), case.starts)
    st = {k: v for k, v in res.stages.items() if k != "time_s"}
    return {"makespan": res.makespan, "total": res.total, "wall": wall, "cpu": cpu,
            "within_budget": wall <= budget if budget > 0 else True, "rounds": stats["rounds"],
            "cut_by_deadline": stats["cut_by_deadline"], "legs_planned": legs[0],
            "stages": st, "times": res.stages.get("time_s", {})}


def _lib_lazy(fn, case: LazyCase, *args: Any) -> dict[str, Any]:
    """A library's answer on the case's mixed matrix (its routes' lengths there: a bound
    where a leg was not planned, so optimistic), then exactly (those legs planned)."""
    out = _try(fn, case.D.copy(), case.starts, *args)
    if "error" in out:
        return out
    closed = args[1] if fn is run_ortools else args[0]
    seen = (out["makespan"], out["total"])
    out["makespan"], out["total"], out["legs_planned"] = case.exact_lengths(out.pop("routes"), closed)
    out["on_bounds"] = {"makespan": seen[0], "total": seen[1]}
    return out


def run_ours(D: np.ndarray, starts: list[int], objective: str, closed: bool, budget: float,
             hopfield: bool = False, seed: int = 0, solver: Any = None) -> dict[str, Any]:
    """``solve_fleet`` (this tree's, or ``solver``'s: an earlier revision's fleet module)
    under ``budget`` seconds (0: its step budget), search seed ``seed``."""
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.base.termination import Termination
    from pathcoord_ros.core.tour import fleet

    solve = (solver or fleet).solve_fleet
    w0, c0 = time.perf_counter(), time.process_time()
    res = solve(D, starts, Params({"hopfield.seed": seed}), objective=objective,
                return_to_start=closed,
                stop=Termination.after(budget) if budget > 0 else Termination.never(),
                hopfield_seed=hopfield)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    _check_cover(res.routes, D.shape[0], starts)
    st = {k: v for k, v in res.stages.items() if k not in ("time_s", "tsp")}
    return {"makespan": res.makespan, "total": res.total, "wall": wall, "cpu": cpu,
            "stages": st, "times": res.stages.get("time_s", {}), "seed": seed}


def run_seeds(D: np.ndarray, starts: list[int], objective: str, closed: bool, budget: float,
              seeds: int, before: Any) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """This tree's search and the earlier revision's (``before``), alternated, for the
    search seeds 0..seeds-1: (ours per seed, before per seed)."""
    ours, prev = [], []
    for seed in range(seeds):
        if before is not None:
            prev.append(run_ours(D, starts, objective, closed, budget, seed=seed, solver=before))
        ours.append(run_ours(D, starts, objective, closed, budget, seed=seed))
    return ours, prev


def warm(before: Any) -> None:
    """Compile (or load) both searches' kernels before anything is timed (the node warms
    its kernels at start-up, ``coordinator.warmup``)."""
    rng = np.random.default_rng(0)
    X = rng.random((14, 3))
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    for closed in (True, False):
        for objective in ("makespan", "total"):
            run_ours(D, [12, 13], objective, closed, 0.3)
            if before is not None:
                run_ours(D, [12, 13], objective, closed, 0.3, solver=before)


def _check_cover(routes: list[list[int]], M: int, starts: list[int]) -> None:
    seen = sorted(x for r in routes for x in r)
    if seen != [x for x in range(M) if x not in set(starts)]:
        raise AssertionError("a solver's routes do not visit every goal exactly once")


def _lengths(D: np.ndarray, starts: list[int], routes: list[list[int]], closed: bool) -> list[float]:
    from pathcoord_ros.core.tour.fleet import fleet_lengths

    return fleet_lengths(D, starts, routes, closed)


def run_ortools(D: np.ndarray, starts: list[int], objective: str, closed: bool,
                limit: float) -> dict[str, Any]:
    """OR-Tools routing: one vehicle per robot from its start to its start (closed) or to a
    free dummy end (open); guided local search for ``limit`` seconds."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    M = D.shape[0]
    C = np.rint(D * INT_SCALE).astype(np.int64)
    if not closed:  # a dummy end node at cost 0 from everywhere
        C = np.pad(C, ((0, 1), (0, 1)))
    k = len(starts)
    ends = starts if closed else [M] * k
    mgr = pywrapcp.RoutingIndexManager(C.shape[0], k, starts, ends)
    model = pywrapcp.RoutingModel(mgr)
    rows = C.tolist()
    cb = model.RegisterTransitCallback(lambda i, j: rows[mgr.IndexToNode(i)][mgr.IndexToNode(j)])
    model.SetArcCostEvaluatorOfAllVehicles(cb)
    if objective == "makespan":
        model.AddDimension(cb, 0, int(C.sum()), True, "length")
        model.GetDimensionOrDie("length").SetGlobalSpanCostCoefficient(100)
    sp = pywrapcp.DefaultRoutingSearchParameters()
    sp.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    sp.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    sp.time_limit.FromMilliseconds(int(limit * 1000))
    w0, c0 = time.perf_counter(), time.process_time()
    sol = model.SolveWithParameters(sp)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    routes = []
    for v in range(k):
        idx = model.Start(v)
        r = []
        while not model.IsEnd(idx):
            node = mgr.IndexToNode(idx)
            if node != starts[v]:
                r.append(node)
            idx = sol.Value(model.NextVar(idx))
        routes.append(r)
    _check_cover(routes, M, starts)
    L = _lengths(D, starts, routes, closed)
    return {"makespan": max(L), "total": sum(L), "wall": wall, "cpu": cpu, "routes": routes}


def run_pyvrp(D: np.ndarray, starts: list[int], closed: bool, limit: float) -> dict[str, Any]:
    """PyVRP (minimum total): one vehicle type per robot (its start as depot; open tours end
    at a dummy depot at cost 0 from everywhere)."""
    from pyvrp import Model
    from pyvrp.stop import MaxRuntime

    M = D.shape[0]
    C = np.rint(D * INT_SCALE).astype(np.int64)
    m = Model()
    sset = sorted(set(starts))
    goals = [x for x in range(M) if x not in set(starts)]
    nodes = sset + ([-1] if not closed else []) + goals  # location order; -1: the open tours' end
    locs = [m.add_location(x=0.0, y=0.0) for _ in nodes]
    depots = {s: m.add_depot(locs[i]) for i, s in enumerate(nodes) if s in set(sset)}
    end = None if closed else m.add_depot(locs[len(sset)])
    for s in starts:
        m.add_vehicle_type(num_available=1, start_depot=depots[s], end_depot=depots[s] if closed else end)
    for i, g in enumerate(nodes):
        if g in set(goals):
            m.add_client(locs[i])
    big = int(C.max()) * 10 + 1
    for i, a in enumerate(nodes):
        for j, b in enumerate(nodes):
            if i != j:
                d = 0 if b == -1 else (big if a == -1 else int(C[a, b]))
                m.add_edge(locs[i], locs[j], distance=d)
    w0, c0 = time.perf_counter(), time.process_time()
    res = m.solve(stop=MaxRuntime(limit), display=False)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    routes: list[list[int]] = [[] for _ in starts]
    for route in res.best.routes():
        routes[route.vehicle_type()] = [goals[act.idx] for act in route if act.is_client()]
    _check_cover(routes, M, starts)
    L = _lengths(D, starts, routes, closed)
    return {"makespan": max(L), "total": sum(L), "wall": wall, "cpu": cpu, "routes": routes}


def _try(fn, *a, **kw) -> dict[str, Any]:
    try:
        return fn(*a, **kw)
    except ImportError as exc:
        return {"error": f"not installed ({exc}); requirements-bench.txt"}
    except Exception as exc:  # a comparison tool failing must not lose the other rows
        return {"error": f"{type(exc).__name__}: {exc}"}


def _row_all_pairs(row: dict[str, Any], D: np.ndarray, starts: list[int], closed: bool,
                   budget: float, limit: float, seeds: int, before: Any) -> None:
    """Ours and the earlier revision's for every seed, alternated, then the libraries, on
    the matrix of every pair's leg."""
    goals = D.shape[0] - len(starts)
    for obj in ("makespan", "total"):
        row[f"ours_{obj}_seeds"], row[f"before_{obj}_seeds"] = run_seeds(D, starts, obj, closed, budget,
                                                                          seeds, before)
    if goals <= 100:
        row["ours_makespan_hopfield"] = run_ours(D, starts, "makespan", closed, budget, True)
    row["ortools_makespan"] = _try(run_ortools, D, starts, "makespan", closed, limit)
    row["ortools_total"] = _try(run_ortools, D, starts, "total", closed, limit)
    row["pyvrp_total"] = _try(run_pyvrp, D, starts, closed, limit)
    for key in ("ortools_makespan", "ortools_total", "pyvrp_total"):
        row[key].pop("routes", None)


def _row_lazy(row: dict[str, Any], lc: LazyCase, closed: bool, budget: float, limit: float) -> None:
    """Ours through the lazy rounds, then the libraries on the matrix it left, their
    routes' bound legs planned after (exact lengths for everyone)."""
    row["ours_makespan_seeds"] = [run_ours_lazy(lc, "makespan", closed, budget)]
    row["ours_total_seeds"] = [run_ours_lazy(lc, "total", closed, budget)]
    row["ortools_makespan"] = _lib_lazy(run_ortools, lc, "makespan", closed, limit)
    row["ortools_total"] = _lib_lazy(run_ortools, lc, "total", closed, limit)
    row["pyvrp_total"] = _lib_lazy(run_pyvrp, lc, closed, limit)
    row["pairs_exact"] = int(np.count_nonzero(np.triu(lc.computed, 1)))
    row["pairs"] = len(lc.D) * (len(lc.D) - 1) // 2
    row["legs_s"] = lc.legs_s


def run(cases: list[tuple[int, ...]], limit: float, opens: bool = True,
        no_deadline: bool = False, seeds: int = 3, before_rev: str | None = BEFORE) -> dict[str, Any]:
    """Measure every case (robots, goals[, obstacles]); returns the JSON kept in
    bench/results/fleet.json. Cases above 100 goals among shelves use the lazy legs."""
    stamp = machine_stamp()
    before = None
    if before_rev:
        from bench import prev_tour

        before = prev_tour.load(before_rev, "fleet")
    warm(before)
    rows = []
    for case in cases:
        robots, goals = case[0], case[1]
        obstacles = case[2] if len(case) > 2 else (20 if goals <= 100 else 40)
        seed = robots * 1000 + goals
        lc = LazyCase(robots, goals, obstacles, seed) if goals > 100 and obstacles > 0 else None
        budget = 0.0 if no_deadline else DEADLINES.get(goals, 2.0 + goals / 25.0)
        for closed in ((True, False) if opens else (True,)):
            row: dict[str, Any] = {"robots": robots, "goals": goals, "obstacles": obstacles,
                                   "closed": closed, "budget": budget, "load": os.getloadavg()[0],
                                   "legs": "lazy" if lc else "all pairs"}
            if lc is not None:
                _row_lazy(row, lc, closed, budget, limit)
            else:
                D, starts = case_matrix(robots, goals, obstacles, seed)
                _row_all_pairs(row, D, starts, closed, budget, limit, seeds, before)
            print(json.dumps(_brief(row)), flush=True)
            rows.append(row)
    return {"stamp": stamp, "limit": limit, "rows": rows, "no_deadline": no_deadline,
            "before": before_rev, "seeds": seeds}


def _worst(runs: list[dict[str, Any]] | None, key: str) -> float | None:
    return max(r[key] for r in runs) if runs else None


def _median(runs: list[dict[str, Any]] | None, key: str) -> float | None:
    return float(np.median([r[key] for r in runs])) if runs else None


def _ratio(a: float | None, b: dict[str, Any], key: str) -> float | None:
    if a is None or "error" in b:
        return None
    return a / b[key]


def _brief(row: dict[str, Any]) -> dict[str, Any]:
    om, ot = row["ours_makespan_seeds"], row["ours_total_seeds"]
    return {"case": f"{row['robots']}x{row['goals']}", "closed": row["closed"],
            "makespan_vs_ortools_worst": _ratio(_worst(om, "makespan"), row["ortools_makespan"], "makespan"),
            "before_vs_ortools_worst": _ratio(_worst(row.get("before_makespan_seeds"), "makespan"),
                                              row["ortools_makespan"], "makespan"),
            "total_vs_pyvrp_worst": _ratio(_worst(ot, "total"), row["pyvrp_total"], "total"),
            "before_total_vs_pyvrp_worst": _ratio(_worst(row.get("before_total_seeds"), "total"),
                                                  row["pyvrp_total"], "total"),
            "ours_cpu_max": [_worst(om, "cpu"), _worst(ot, "cpu")]}


def _f(x: Any, d: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{d}f}"


def _wm(runs: list[dict[str, Any]] | None, key: str) -> str:
    """'worst / median' over the seeds (one value for one seed)."""
    if not runs:
        return "n/a"
    if len(runs) == 1:
        return _f(runs[0][key], 2)
    return f"{_worst(runs, key):.2f} / {_median(runs, key):.2f}"


def _case_name(r: dict[str, Any]) -> str:
    legs = f", lazy legs: {r['pairs_exact']} of {r['pairs']} pairs exact" if r.get("legs") == "lazy" else ""
    n = len(r["ours_makespan_seeds"])
    return f"{r['robots']} x {r['goals']} ({r['obstacles']} shelves{legs})" + (f", {n} seeds" if n > 1 else "")


def _seeded(data: dict[str, Any]) -> None:
    """Rows of the earlier JSON (one run of ours per objective) in the per-seed form."""
    for r in data["rows"]:
        for obj in ("makespan", "total"):
            if f"ours_{obj}_seeds" not in r:
                r[f"ours_{obj}_seeds"] = [r[f"ours_{obj}"]]


def _late(runs: list[dict[str, Any]]) -> str:
    """' (past its deadline)' when a lazy run ended after its budget, ' (cut by its deadline)'
    when the deadline stopped its rounds (the answer: an earlier round's exact tours)."""
    late = " (past its deadline)" if any(r.get("within_budget") is False for r in runs) else ""
    return late + (" (cut by its deadline)" if any(r.get("cut_by_deadline") for r in runs) else "")


def render(data: dict[str, Any]) -> str:
    """The BENCHMARKS.md section."""
    _seeded(data)
    seeds = data.get("seeds", 1)
    out = ["## Fleets: k robots share the goals (issue 22)", "", stamp_line(data["stamp"]), "",
           "Shelves scenes (bench/scenegen.py), the SAME length matrix for every solver. Up to 100 goals (and "
           "without shelves) the exact leg of every pair of points (MGA + RCA); 500 goals among shelves with the "
           "legs the product plans (lazy: lower bounds, exact legs for every point's nearest blocked pairs and "
           "for every leg our tours use, round by round); the libraries get the matrix our search left, and "
           "the legs of their routes that were still bounds are planned after, so every length below is exact. "
           "*ours* = `solve_fleet` "
           + ("with its default step budget and no deadline (CPU s shown);" if data.get("no_deadline")
              else "under its deadline (2 s for 50 goals, 20 s for 500; lazy rows: the product's rounds, "
                   "`coordinator.fleet.fleet_rounds`: the first search takes `SEARCH_SHARE` of it and its rounds "
                   "the rest; a round the deadline stops leaves the best exact tours of the rounds before, marked "
                   "*cut by its deadline*; a row ending past its deadline is marked);")
           + f" *before* = the same at commit {data.get('before')} (bench/prev_tour.py), alternated with ours, "
           f"search seeds 0-{seeds - 1} (worst / median; the seeds a row has; lazy rows: seed 0). "
           f"OR-Tools = routing with guided local search, PyVRP = its genetic search, both {data['limit']:.0f} s. "
           "Ratios: our worst seed over "
           "the library's (below 1: shorter). Targets: makespan <= 1.01 x OR-Tools', total <= 1.005 x PyVRP's."
           + (f" {data['note']}" if data.get("note") else ""), ""]
    rows = []
    for r in data["rows"]:
        om, ot = r["ours_makespan_seeds"], r["ours_total_seeds"]
        orm, ort, pv = r["ortools_makespan"], r["ortools_total"], r["pyvrp_total"]
        rows.append([_case_name(r), "closed" if r["closed"] else "open",
                     _wm(om, "makespan"), _wm(r.get("before_makespan_seeds"), "makespan"),
                     _f(orm.get("makespan"), 2), _f(_ratio(_worst(om, "makespan"), orm, "makespan")),
                     f"{_worst(om, 'cpu'):.2f} / {_worst(om, 'wall'):.2f}{_late(om)}",
                     _wm(ot, "total"), _wm(r.get("before_total_seeds"), "total"),
                     _f(pv.get("total"), 2), _f(ort.get("total"), 2),
                     _f(_ratio(_worst(ot, "total"), pv, "total")),
                     f"{_worst(ot, 'cpu'):.2f} / {_worst(ot, 'wall'):.2f}{_late(ot)}", f"{r['load']:.1f}"])
    out.append(md_table(["robots x goals", "tours", "makespan ours", "before", "OR-Tools", "ratio",
                         "CPU / wall s", "total ours", "before", "PyVRP", "OR-Tools", "ratio vs PyVRP",
                         "CPU / wall s", "load"], rows))
    out += ["", "What each stage of our search gives (makespan objective, seed 0; the objective after it; lazy "
            "rows: the last round):", ""]
    rows = []
    for r in data["rows"]:
        st = r["ours_makespan_seeds"][0]["stages"]
        hop = r.get("ours_makespan_hopfield", {}).get("stages", {})
        rows.append([f"{r['robots']} x {r['goals']}", "closed" if r["closed"] else "open",
                     _f(st.get("single_tour"), 2), _f(st.get("initial"), 2), _f(st.get("local_search"), 2),
                     _f(st.get("ruin_recreate"), 2), str(st.get("ruin_recreate_steps")),
                     _f(st.get("route_polish"), 2), _f(hop.get("hopfield_seed_gain"), 3)])
    out.append(md_table(["case", "tours", "one robot", "insertion", "+ fleet local search", "+ ruin & recreate",
                         "steps", "+ route polish", "Hopfield seed gain"], rows))
    out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="3x50,10x500",
                    help="robots x goals[:obstacles], comma separated (default obstacles: 20, 40 above 100 goals)")
    ap.add_argument("--limit", type=float, default=30.0, help="OR-Tools / PyVRP time limit [s]")
    ap.add_argument("--closed-only", action="store_true", help="skip the open-tour rows")
    ap.add_argument("--no-deadline", action="store_true",
                    help="our search without its wall-clock deadline (its default step budget; CPU time "
                         "reported): on a loaded machine the deadline leaves it almost no CPU")
    ap.add_argument("--seeds", type=int, default=3, help="search seeds of ours and before (default 3)")
    ap.add_argument("--before", default=BEFORE, help="the earlier revision measured beside ours ('' = none)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    cases = [tuple(int(v) for v in c.replace(":", "x").split("x")) for c in args.cases.split(",") if c]
    data = run(cases, args.limit, not args.closed_only, args.no_deadline,  # type: ignore[arg-type]
               args.seeds, args.before or None)
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=1, default=float))
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Hand-run fleet benchmark: k robots share the goals of a shelves scene, exact legs.

    .venv/bin/python bench/fleet.py [--cases 3x50,10x500:0] [--limit 30] [--json out.json]

For every case (robots x goals of a seeded shelves scene, bench/scenegen.py; the robots'
starts are the scene's first free points) the exact leg of every pair of points is
planned once (``legs.leg.all_pairs``: MGA + RCA, closed to a metric; cached under
bench/results/cache/ by the case's key, so that a re-run compares on the same matrix),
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

from bench.common import machine_stamp, md_table, stamp_line  # noqa: E402
from bench.scenegen import generate_scene  # noqa: E402

CACHE = ROOT / "bench" / "results" / "cache"
DEADLINES = {50: 2.0, 500: 20.0}
INT_SCALE = 1000.0  # lengths -> integer costs for OR-Tools and PyVRP (millimetres on metres)


def case_matrix(robots: int, goals: int, obstacles: int, seed: int) -> tuple[np.ndarray, list[int]]:
    """The exact leg lengths over the goals and the robots' starts (starts last)."""
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.legs.leg import all_pairs
    from pathcoord_ros.core.world.scene import scene_from_dict

    key = f"fleet_{robots}x{goals}_o{obstacles}_s{seed}.npy"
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


def run_ours(D: np.ndarray, starts: list[int], objective: str, closed: bool, budget: float,
             hopfield: bool = False) -> dict[str, Any]:
    from pathcoord_ros.core.base.termination import Termination
    from pathcoord_ros.core.tour.fleet import solve_fleet

    w0, c0 = time.perf_counter(), time.process_time()
    res = solve_fleet(D, starts, objective=objective, return_to_start=closed,
                      stop=Termination.after(budget) if budget > 0 else Termination.never(),
                      hopfield_seed=hopfield)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    _check_cover(res.routes, D.shape[0], starts)
    st = {k: v for k, v in res.stages.items() if k != "time_s"}
    return {"makespan": res.makespan, "total": res.total, "wall": wall, "cpu": cpu,
            "stages": st, "times": res.stages.get("time_s", {})}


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
    return {"makespan": max(L), "total": sum(L), "wall": wall, "cpu": cpu}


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
    return {"makespan": max(L), "total": sum(L), "wall": wall, "cpu": cpu}


def _try(fn, *a, **kw) -> dict[str, Any]:
    try:
        return fn(*a, **kw)
    except ImportError as exc:
        return {"error": f"not installed ({exc}); requirements-bench.txt"}
    except Exception as exc:  # a comparison tool failing must not lose the other rows
        return {"error": f"{type(exc).__name__}: {exc}"}


def run(cases: list[tuple[int, ...]], limit: float, opens: bool = True,
        no_deadline: bool = False) -> dict[str, Any]:
    """Measure every case (robots, goals[, obstacles]); returns the JSON kept in
    bench/results/fleet.json."""
    stamp = machine_stamp()
    rows = []
    for case in cases:
        robots, goals = case[0], case[1]
        obstacles = case[2] if len(case) > 2 else (20 if goals <= 100 else 40)
        D, starts = case_matrix(robots, goals, obstacles, seed=robots * 1000 + goals)
        budget = 0.0 if no_deadline else DEADLINES.get(goals, 2.0 + goals / 25.0)
        for closed in ((True, False) if opens else (True,)):
            row: dict[str, Any] = {"robots": robots, "goals": goals, "obstacles": obstacles,
                                   "closed": closed, "budget": budget, "load": os.getloadavg()[0]}
            row["ours_makespan"] = run_ours(D, starts, "makespan", closed, budget)
            row["ours_total"] = run_ours(D, starts, "total", closed, budget)
            if goals <= 100:
                row["ours_makespan_hopfield"] = run_ours(D, starts, "makespan", closed, budget, True)
            row["ortools_makespan"] = _try(run_ortools, D, starts, "makespan", closed, limit)
            row["ortools_total"] = _try(run_ortools, D, starts, "total", closed, limit)
            row["pyvrp_total"] = _try(run_pyvrp, D, starts, closed, limit)
            print(json.dumps(_brief(row)), flush=True)
            rows.append(row)
    return {"stamp": stamp, "limit": limit, "rows": rows, "no_deadline": no_deadline}


def _ratio(a: dict[str, Any], b: dict[str, Any], key: str) -> float | None:
    if "error" in a or "error" in b:
        return None
    return a[key] / b[key]


def _brief(row: dict[str, Any]) -> dict[str, Any]:
    return {"case": f"{row['robots']}x{row['goals']}", "closed": row["closed"],
            "makespan_vs_ortools": _ratio(row["ours_makespan"], row["ortools_makespan"], "makespan"),
            "total_vs_pyvrp": _ratio(row["ours_total"], row["pyvrp_total"], "total"),
            "ours_cpu": [row["ours_makespan"]["cpu"], row["ours_total"]["cpu"]]}


def _f(x: Any, d: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{d}f}"


def render(data: dict[str, Any]) -> str:
    """The BENCHMARKS.md section."""
    out = ["## Fleets: k robots share the goals (issue 22)", "", stamp_line(data["stamp"]), "",
           "Shelves scenes (bench/scenegen.py), the exact leg of every pair of points (MGA + RCA), "
           "the SAME length matrix for every solver. *ours* = `solve_fleet` "
           + ("with its default step budget and no deadline (CPU s shown);" if data.get("no_deadline")
              else "under its deadline (2 s for 50 goals, 20 s for 500);")
           + " OR-Tools = routing with guided local search, PyVRP = "
           f"its genetic search, both {data['limit']:.0f} s. Ratios below 1 are shorter than the "
           "library's. Targets: makespan <= 1.01 x OR-Tools', total <= 1.005 x PyVRP's. The 500-goal case "
           "runs without shelves (every leg straight): the exact legs of all 130 000 pairs among shelves "
           "take hours on this 2-core machine.", ""]
    rows = []
    for r in data["rows"]:
        om, ot = r["ours_makespan"], r["ours_total"]
        orm, ort, pv = r["ortools_makespan"], r["ortools_total"], r["pyvrp_total"]
        rows.append([f"{r['robots']} x {r['goals']} ({r['obstacles']} shelves)", "closed" if r["closed"] else "open",
                     _f(om["makespan"], 2), _f(orm.get("makespan"), 2),
                     _f(_ratio(om, orm, "makespan")), f"{om['cpu']:.2f} / {om['wall']:.2f}",
                     _f(ot["total"], 2), _f(pv.get("total"), 2), _f(ort.get("total"), 2),
                     _f(_ratio(ot, pv, "total")), f"{ot['cpu']:.2f} / {ot['wall']:.2f}",
                     f"{r['load']:.1f}"])
    out.append(md_table(["robots x goals", "tours", "makespan ours", "OR-Tools", "ratio",
                         "CPU / wall s", "total ours", "PyVRP", "OR-Tools", "ratio vs PyVRP",
                         "CPU / wall s", "load"], rows))
    out += ["", "What each stage of our search gives (makespan objective; the objective after it):", ""]
    rows = []
    for r in data["rows"]:
        st = r["ours_makespan"]["stages"]
        hop = r.get("ours_makespan_hopfield", {}).get("stages", {})
        rows.append([f"{r['robots']} x {r['goals']}", "closed" if r["closed"] else "open",
                     _f(st.get("initial"), 2), _f(st.get("local_search"), 2),
                     _f(st.get("ruin_recreate"), 2), str(st.get("ruin_recreate_steps")),
                     _f(st.get("route_polish"), 2), _f(hop.get("hopfield_seed_gain"), 3)])
    out.append(md_table(["case", "tours", "insertion", "+ fleet local search", "+ ruin & recreate",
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
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    cases = [tuple(int(v) for v in c.replace(":", "x").split("x")) for c in args.cases.split(",") if c]
    data = run(cases, args.limit, not args.closed_only, args.no_deadline)  # type: ignore[arg-type]
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=1, default=float))
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

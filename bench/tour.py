"""Hand-run TSP benchmark: the tour solver on TSPLIB, side by side with LKH-3 and OR-Tools.

    .venv/bin/python bench/tour.py [--data data/tsplib] [--seeds 3]
                                   [--only a280,eil51] [--max-n 300] [--json out.json]

For every instance (TSPLIB's own distance rounding, so the optima of bestSolutions.txt
apply) it prints the ratio to the known optimum and the wall time of:

* ``textbook``: the Hopfield-Tank network alone with the paper's parameters (distances
  scaled to max 1, the same work cap as the product): the fraction of restarts that end
  in a strict permutation, the best such raw tour, and the tour the assignment repair
  makes of the best restart (no polish);
* ``+2opt`` / ``+oropt``: that repaired tour after 2-opt, after 2-opt + Or-opt;
* ``product``: ``solve_tsp`` with the defaults (Hopfield + repair + 'or3' iterated local
  search), worst ratio and median/max wall time over ``--seeds`` seeds;
* ``nearest``: nearest neighbour + the same 'or3' polish (``tsp.solver=nearest``);
* ``LKH-3`` (elkai, 10 runs) and ``OR-Tools`` (guided local search, 1 s limit), when they
  import (bench-only dependencies, requirements-bench.txt); otherwise the column says
  'n/a' and the reason is printed.

The size rows (``--size 200,500,1000,2000``, plus TSPLIB a280; ``--size ''`` skips them,
``--size-only`` runs nothing else) measure the tour search at size: random uniform
instances (n points in a 10000 x 10000 square, TSPLIB EUC_2D rounding) and a280, LKH-3 as
the yardstick (elkai, ``--lkh-runs`` runs), and side by side from the SAME greedy-edge
first tour: the compiled polish of the product (``tsp.polish`` 'lk', neighbour lists), the
previous compiled polish ('or3': the same without the Lin-Kernighan move)
and the previous pure-Python polish (bench/old_polish.py, full neighbour lists; cut at
``--old-cap`` seconds, marked), with the product's whole ``solve_tsp`` beside them.

Wall times on a shared machine are noisy; CPU time of the product is printed as well.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import old_polish  # noqa: E402
from tsplib import read_best_solutions, read_tsp  # noqa: E402

from pathcoord_ros.core.base.params import Params  # noqa: E402
from pathcoord_ros.core.tour.hopfield import hopfield_run  # noqa: E402
from pathcoord_ros.core.tour.tsp import (  # noqa: E402
    greedy_tour,
    hopfield_budget,
    polish,
    repair_assignment,
    solve_tsp,
    tour_length,
)


def _check(order: list[int], m: int) -> None:
    if sorted(order) != list(range(m)):
        raise AssertionError("a solver returned an invalid tour")


def run_textbook(D: np.ndarray, params: Params) -> dict:
    """The network alone (paper's parameters), then repair, then the simple polishes."""
    m = len(D)
    hp = params.group("hopfield")
    steps, restarts = hopfield_budget(m, hp["steps"], hp["restarts"])
    t0 = time.perf_counter()
    res = hopfield_run(D / D.max(), A=hp["A"], B=hp["B"], C=hp["C"], Dw=hp["D"], u0=hp["u0"],
                       n=hp["n"], tau=hp["tau"], dt=hp["dt"], steps=steps, restarts=restarts,
                       seed=hp["seed"])
    t_net = time.perf_counter() - t0
    raw = [tour_length(D, list(np.argmax(res.V[r], axis=0))) for r in np.flatnonzero(res.valid)]
    reps = [repair_assignment(res.V[r]) for r in range(restarts)]
    rep = min(reps, key=lambda o: tour_length(D, o))
    out = {"valid_fraction": float(res.valid.mean()), "raw": min(raw) if raw else None,
           "repaired": tour_length(D, rep), "steps": steps, "restarts": restarts,
           "time_net": t_net}
    for method in ("2opt", "oropt"):
        t0 = time.perf_counter()
        o = polish(D, rep, method)
        _check(o, m)
        out[method] = tour_length(D, o)
        out[f"time_{method}"] = time.perf_counter() - t0
    return out


def run_product(D: np.ndarray, seeds: int, solver: str = "hopfield") -> dict:
    lengths, walls, cpus = [], [], []
    stages = None
    for seed in range(seeds):
        p = Params({"hopfield.seed": seed, "tsp.solver": solver})
        w0, c0 = time.perf_counter(), time.process_time()
        res = solve_tsp(D, p)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        _check(res.order, len(D))
        lengths.append(tour_length(D, res.order))
        stages = stages or res.stages
    return {"worst": max(lengths), "best": min(lengths), "wall_median": statistics.median(walls),
            "wall_max": max(walls), "cpu_median": statistics.median(cpus), "stages": stages}


def run_elkai(D: np.ndarray) -> dict:
    import elkai

    t0 = time.perf_counter()
    tour = elkai.DistanceMatrix(D.astype(int).tolist()).solve_tsp(runs=10)
    wall = time.perf_counter() - t0
    order = tour[:-1] if len(tour) > len(D) else tour
    _check(order, len(D))
    return {"length": tour_length(D, order), "wall": wall}


def run_ortools(D: np.ndarray, limit_s: float = 1.0) -> dict:
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    m = len(D)
    Di = D.astype(int)
    manager = pywrapcp.RoutingIndexManager(m, 1, 0)
    routing = pywrapcp.RoutingModel(manager)

    def cost(i, j):
        return int(Di[manager.IndexToNode(i), manager.IndexToNode(j)])

    cb = routing.RegisterTransitCallback(cost)
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    prm = pywrapcp.DefaultRoutingSearchParameters()
    prm.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    prm.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    prm.time_limit.FromMilliseconds(int(limit_s * 1000))
    t0 = time.perf_counter()
    sol = routing.SolveWithParameters(prm)
    wall = time.perf_counter() - t0
    idx = routing.Start(0)
    order = []
    while not routing.IsEnd(idx):
        order.append(manager.IndexToNode(idx))
        idx = sol.Value(routing.NextVar(idx))
    _check(order, m)
    return {"length": tour_length(D, order), "wall": wall}


def _optional(name: str, module: str) -> str | None:
    try:
        __import__(module)
    except Exception as exc:  # noqa: BLE001 - any import failure means "skip it"
        return f"{name} skipped: {type(exc).__name__}: {exc}"
    return None


SIZE_NS = (200, 500, 1000, 2000)


def random_instance(n: int, seed: int = 0) -> np.ndarray:
    """n uniform points in a 10000 x 10000 square, TSPLIB EUC_2D distances (nint)."""
    X = np.random.default_rng(1000 + n + seed).random((n, 2)) * 10000.0
    D = np.empty((n, n))
    for r0 in range(0, n, 256):  # row blocks: no n x n x 2 temporary
        diff = X[r0:r0 + 256, None, :] - X[None, :, :]
        D[r0:r0 + 256] = np.floor(np.sqrt((diff ** 2).sum(axis=2)) + 0.5)
    return D


def size_row(name: str, D: np.ndarray, opt: float | None, lkh_runs: int, old_cap: float,
             skip_lkh: str | None) -> dict:
    """One size row: LKH-3, then the new and the old polish from the same greedy tour, then
    the product's solve_tsp (defaults)."""
    m = len(D)
    t0 = time.perf_counter()
    start = greedy_tour(D)
    t_greedy = time.perf_counter() - t0
    row: dict = {"kind": "size", "name": name, "n": m, "opt": opt, "greedy": tour_length(D, start),
                 "greedy_wall": t_greedy}
    if skip_lkh is None:
        import elkai

        t0 = time.perf_counter()
        tour = elkai.DistanceMatrix(D.astype(int).tolist()).solve_tsp(runs=lkh_runs)
        order = tour[:-1] if len(tour) > m else tour
        _check(order, m)
        row["lkh"] = {"length": tour_length(D, order), "wall": time.perf_counter() - t0, "runs": lkh_runs}
    for key, method in (("new", "lk"), ("or3", "or3")):  # the product's polish, the previous one
        w0, c0 = time.perf_counter(), time.process_time()
        new = polish(D, start, method)
        row[key] = {"length": tour_length(D, new), "wall": time.perf_counter() - w0,
                    "cpu": time.process_time() - c0, "method": method}
        _check(new, m)
    w0, c0 = time.perf_counter(), time.process_time()
    old = old_polish.polish(D, start, "or3", deadline=time.monotonic() + old_cap)
    wall = time.perf_counter() - w0
    _check(old, m)
    row["old"] = {"length": tour_length(D, old), "wall": wall, "cpu": time.process_time() - c0,
                  "cut": wall >= old_cap}
    w0 = time.perf_counter()
    res = solve_tsp(D, Params())
    row["product"] = {"length": res.length, "wall": time.perf_counter() - w0,
                      "initial": res.stages.get("initial"), "hopfield": res.stages.get("hopfield"),
                      "kicks": res.stages.get("polish_kicks")}
    return row


def size_table(ns: list[int], folder: Path, best: dict[str, float], lkh_runs: int, old_cap: float,
               skip_lkh: str | None) -> list[dict]:
    """The size rows (see the module doc), printed as one table."""
    cases: list[tuple[str, np.ndarray, float | None]] = [(f"uniform{n}", random_instance(n), None) for n in ns]
    a280 = folder / "a280.tsp"
    if a280.exists():
        cases.insert(0, ("a280", read_tsp(a280).D, best.get("a280")))
    print("\n| instance | n | greedy/LKH | LKH-3 s | lk polish / LKH | lk CPU s | or3 polish / LKH | or3 CPU s "
          "| old polish / LKH | old s | product / LKH | product s | product first stage |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for name, D, opt in cases:
        row = size_row(name, D, opt, lkh_runs, old_cap, skip_lkh)
        rows.append(row)
        ref = row["lkh"]["length"] if "lkh" in row else (opt or row["new"]["length"])
        lk = f"{row['lkh']['wall']:.1f}" if "lkh" in row else "n/a"
        cut = " (cut)" if row["old"]["cut"] else ""
        print(f"| {name} | {row['n']} | {row['greedy'] / ref:.4f} | {lk} | {row['new']['length'] / ref:.4f} "
              f"| {row['new']['cpu']:.2f} | {row['or3']['length'] / ref:.4f} | {row['or3']['cpu']:.2f} "
              f"| {row['old']['length'] / ref:.4f}{cut} | {row['old']['wall']:.2f} "
              f"| {row['product']['length'] / ref:.4f} | {row['product']['wall']:.2f} "
              f"| {row['product']['initial']} |", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(ROOT / "data" / "tsplib"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--only", default="")
    ap.add_argument("--max-n", type=int, default=300)
    ap.add_argument("--json", default="")
    ap.add_argument("--scenes", default=str(ROOT / "data" / "scenes"),
                    help="folder of *.ref.json (pair_lengths, opt_tour_length); '' to skip")
    ap.add_argument("--size", default=",".join(map(str, SIZE_NS)),
                    help="sizes of the random instances of the size rows (plus a280); '' to skip")
    ap.add_argument("--size-only", action="store_true", help="only the size rows")
    ap.add_argument("--lkh-runs", type=int, default=1, help="elkai runs in the size rows")
    ap.add_argument("--old-cap", type=float, default=300.0,
                    help="seconds after which the old polish is cut in the size rows")
    args = ap.parse_args(argv)
    folder = Path(args.data)
    best = read_best_solutions(folder / "bestSolutions.txt")
    skip_lkh = _optional("LKH-3 (elkai)", "elkai")
    skip_ort = _optional("OR-Tools", "ortools.constraint_solver.pywrapcp")
    for msg in (skip_lkh, skip_ort):
        if msg:
            print(msg)
    instances = [read_tsp(p) for p in sorted(folder.glob("*.tsp"))]
    instances = [i for i in instances if i.dimension <= args.max_n and i.name in best]
    if args.only:
        keep = set(args.only.split(","))
        instances = [i for i in instances if i.name in keep]
    instances.sort(key=lambda i: i.dimension)
    if args.size_only:
        instances = []

    def r(x):
        return "-" if x is None else f"{x:.3f}"

    def ratio(res, opt):
        return "n/a" if res is None else r(res["length"] / opt)

    def secs(res):
        return "-" if res is None else f"{res['wall']:.2f}"

    head = ("| instance | n | textbook valid | raw | repaired | +2opt | +oropt | product worst "
            "| wall med/max s | cpu s | nearest+or3 | s | LKH-3 | s | OR-Tools | s |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    rows = []
    for inst in instances:
        D, opt = inst.D, best[inst.name]
        tb = run_textbook(D, Params())
        pr = run_product(D, args.seeds)
        nn = run_product(D, 1, solver="nearest")
        lk = None if skip_lkh else run_elkai(D)
        ot = None if skip_ort else run_ortools(D)
        row = {"name": inst.name, "n": inst.dimension, "opt": opt, "textbook": tb, "product": pr,
               "nearest": nn, "lkh": lk, "ortools": ot}
        rows.append(row)
        print(f"| {inst.name} | {inst.dimension} | {100 * tb['valid_fraction']:.0f} % "
              f"| {r(tb['raw'] / opt if tb['raw'] else None)} | {r(tb['repaired'] / opt)} "
              f"| {r(tb['2opt'] / opt)} | {r(tb['oropt'] / opt)} | {r(pr['worst'] / opt)} "
              f"| {pr['wall_median']:.2f}/{pr['wall_max']:.2f} | {pr['cpu_median']:.2f} "
              f"| {r(nn['worst'] / opt)} | {nn['wall_median']:.2f} "
              f"| {ratio(lk, opt)} | {secs(lk)} | {ratio(ot, opt)} | {secs(ot)} |",
              flush=True)
    small = [x for x in rows if x["n"] <= 100]
    if small:
        print(f"\nproduct, n <= 100: worst ratio {max(x['product']['worst'] / x['opt'] for x in small):.4f}, "
              f"max wall {max(x['product']['wall_max'] for x in small):.2f} s")
    big = [x for x in rows if x["n"] > 100]
    if big:
        print(f"product, n > 100: worst ratio {max(x['product']['worst'] / x['opt'] for x in big):.4f}, "
              f"max wall {max(x['product']['wall_max'] for x in big):.2f} s")
    if args.scenes and not args.size_only:
        rows += scene_table(Path(args.scenes), args.seeds)
    if args.size:
        ns = [int(x) for x in args.size.split(",") if x.strip()]
        rows += size_table(ns, folder, best, args.lkh_runs, args.old_cap, skip_lkh)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
    return 0


def scene_table(folder: Path, seeds: int) -> list[dict]:
    """The same comparison on the reference pair lengths of the example scenes."""
    refs = sorted(folder.glob("*.ref.json"))
    if not refs:
        return []
    print("\n| scene | goals | textbook valid | raw | repaired | product worst | wall s |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for ref in refs:
        data = json.loads(ref.read_text())
        D = np.array(data["pair_lengths"], dtype=float)
        opt = float(data["opt_tour_length"])
        if len(D) < 4:
            continue
        tb = run_textbook(D, Params())
        pr = run_product(D, seeds)
        raw = "-" if tb["raw"] is None else f"{tb['raw'] / opt:.3f}"
        print(f"| {ref.name.split('.')[0]} | {len(D)} | {100 * tb['valid_fraction']:.0f} % | {raw} "
              f"| {tb['repaired'] / opt:.3f} | {pr['worst'] / opt:.4f} | {pr['wall_max']:.2f} |",
              flush=True)
        rows.append({"name": ref.name, "n": len(D), "opt": opt, "textbook": tb, "product": pr})
    return rows


if __name__ == "__main__":
    raise SystemExit(main())

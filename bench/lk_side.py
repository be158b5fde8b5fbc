"""Hand-run side-by-side benchmark of the Lin-Kernighan move: main's polish (the commit
``prev_tour.BASE``, imported beside today's by ``bench/prev_tour.py``) against this tree's,
from the SAME greedy-edge tour, alternated in one process, with LKH-3 (elkai) as yardstick.

    .venv/bin/python bench/lk_side.py [--size 1000] [--seeds 3] [--tsplib ch130,a280]
                                      [--lkh-runs 1] [--json out.json]

Columns: ratio to LKH-3's tour (uniform points) or to the optimum (TSPLIB), CPU seconds
(process time: the machine is shared, wall time is distorted). Methods: main 'or3', main
'lk' (which main runs as 'or3' above its LK_MAX_NODES = 500), this tree's 'lk' (the move
at every size) and this tree's 'or3'; all with their defaults (kicks, stall).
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import prev_tour  # noqa: E402
from tour import random_instance, random_points  # noqa: E402
from tsplib import read_best_solutions, read_tsp  # noqa: E402

from bench.common import machine_stamp, md_table, stamp_line  # noqa: E402
from pathcoord_ros.core.tour import tsp  # noqa: E402

RESULTS = ROOT / "bench" / "results"


def _lkh(name: str, D: np.ndarray, runs: int, X: np.ndarray | None = None) -> tuple[float, float]:
    """LKH-3's tour length and wall time, on the points ``X`` (EUC_2D: the same nint
    distances as D, and LKH-3 much faster than on the explicit matrix) or on D; tours of
    2000+ points are cached in bench/results/lkh_<name>.json and reused."""
    cache = RESULTS / f"lkh_{name}_runs{runs}.json"
    if cache.exists():
        got = json.loads(cache.read_text())
        return tsp.tour_length(D, got["tour"]), got["wall"]
    import elkai

    c0 = time.perf_counter()
    if X is None:
        tour = elkai.DistanceMatrix(D.astype(int).tolist()).solve_tsp(runs=runs)
    else:
        got = elkai.Coordinates2D({i: (float(x), float(y)) for i, (x, y) in enumerate(X)})
        tour = got.solve_tsp(runs=runs)
    wall = time.perf_counter() - c0
    order = [int(x) for x in (tour[:-1] if len(tour) > len(D) else tour)]
    if len(D) >= 2000:
        cache.write_text(json.dumps({"tour": order, "wall": wall, "runs": runs}))
    return tsp.tour_length(D, order), wall


def _timed(fn, D: np.ndarray, start: list[int], method: str, seed: int) -> tuple[float, float]:
    c0 = time.process_time()
    order = fn(D, start, method, seed=seed)
    cpu = time.process_time() - c0
    if sorted(order) != list(range(len(D))):
        raise AssertionError("invalid tour")
    return tsp.tour_length(D, order), cpu


def row(name: str, D: np.ndarray, ref: float, seeds: int, old) -> dict:
    """One instance: every method for every seed, alternated (main, new, main, new ...)."""
    start = tsp.greedy_tour(D)
    methods = {"main or3": (old.polish, "or3"), "main lk": (old.polish, "lk"),
               "new lk": (tsp.polish, "lk"), "new or3": (tsp.polish, "or3")}
    res: dict = {k: [] for k in methods}
    for seed in range(seeds):
        for key, (fn, method) in methods.items():
            length, cpu = _timed(fn, D, start, method, seed)
            res[key].append((length / ref, cpu))
    out = {"name": name, "n": len(D), "ref": ref}
    for key, vals in res.items():
        out[key] = vals
        rs = [v[0] for v in vals]
        cs = [v[1] for v in vals]
        print(f"| {name} | {key} | {min(rs):.4f}-{max(rs):.4f} | {min(cs):.2f}-{max(cs):.2f} |",
              flush=True)
    return out


SIZES = (1000, 3000)
TSPLIB = ("ch130", "ch150", "kroA200", "a280", "lin105", "rat99")


def run(quick: bool = False, sizes: tuple[int, ...] = SIZES, tsplib: tuple[str, ...] = TSPLIB,
        seeds: int = 3, lkh_runs: int = 1, base: str = prev_tour.BASE) -> dict[str, Any]:
    """Every instance, every method, every seed (see the module doc); JSON-able."""
    stamp = machine_stamp()
    if quick:
        sizes, tsplib, seeds = (1000,), ("ch130",), 1
    old = prev_tour.load(base)
    W = random_instance(60)  # compile (or load) every kernel of both before timing
    for fn in (old.polish, tsp.polish):
        for method in ("or3", "lk"):
            fn(W, tsp.greedy_tour(W), method)
    print(f"load {os.getloadavg()[0]:.1f}; main = {base}")
    print("| instance | method | ratio (seeds) | CPU s (seeds) |\n|---|---|---|---|")
    rows = []
    for n in sizes:
        D = random_instance(n)
        ref, wall = _lkh(f"uniform{n}", D, lkh_runs, random_points(n))
        print(f"| uniform{n} | LKH-3 ({lkh_runs} run) | 1.0000 | {wall:.2f} wall |", flush=True)
        rows.append({**row(f"uniform{n}", D, ref, seeds, old), "lkh_wall": wall})
    best = read_best_solutions(ROOT / "data" / "tsplib" / "bestSolutions.txt")
    for name in tsplib:
        D = read_tsp(ROOT / "data" / "tsplib" / f"{name}.tsp").D
        rows.append(row(name, D, best[name], seeds, old))
    return {"stamp": stamp, "quick": quick, "seeds": seeds, "lkh_runs": lkh_runs,
            "base": base, "rows": rows}


def render(data: dict[str, Any]) -> str:
    """The BENCHMARKS.md section."""
    out = ["## The Lin-Kernighan move against main's (issue 22, item 4)", "", stamp_line(data["stamp"]), "",
           f"`bench/lk_side.py`: from the SAME greedy-edge tour, alternated in one process, seeds "
           f"0-{data['seeds'] - 1}: main's polish (commit {data['base']}, imported beside today's by "
           "`bench/prev_tour.py`) and this tree's, each with its defaults. Ratios: to LKH-3's tour (elkai, "
           f"{data['lkh_runs']} run; uniform points in a 10000 square, TSPLIB rounding) or to the TSPLIB "
           "optimum; CPU seconds (process time), each the range over the seeds. Main's 'lk' runs as 'or3' "
           "above 500 nodes.", ""]
    keys = ("main or3", "main lk", "new or3", "new lk")
    rows = []
    for r in data["rows"]:
        cells = [r["name"], r["n"]]
        for k in keys:
            rs = [v[0] for v in r[k]]
            cs = [v[1] for v in r[k]]
            cells.append(f"x{min(rs):.4f}-{max(rs):.4f} in {min(cs):.2f}-{max(cs):.2f} s")
        rows.append(cells)
    out += [md_table(["instance", "n", *keys], rows, "lr" + "r" * len(keys)), ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default=",".join(map(str, SIZES)))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--tsplib", default=",".join(TSPLIB))
    ap.add_argument("--lkh-runs", type=int, default=1)
    ap.add_argument("--base", default=prev_tour.BASE, help="the earlier revision in the 'main' columns")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    data = run(False, tuple(int(x) for x in a.size.split(",") if x),
               tuple(x for x in a.tsplib.split(",") if x), a.seeds, a.lkh_runs, a.base)
    if a.json:
        Path(a.json).write_text(json.dumps(data, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

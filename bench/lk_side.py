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

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import prev_tour  # noqa: E402
from tour import random_instance  # noqa: E402
from tsplib import read_best_solutions, read_tsp  # noqa: E402

from pathcoord_ros.core.tour import tsp  # noqa: E402


def _lkh(D: np.ndarray, runs: int) -> tuple[float, float]:
    import elkai

    c0 = time.perf_counter()
    tour = elkai.DistanceMatrix(D.astype(int).tolist()).solve_tsp(runs=runs)
    order = tour[:-1] if len(tour) > len(D) else tour
    return tsp.tour_length(D, order), time.perf_counter() - c0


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="1000")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--tsplib", default="")
    ap.add_argument("--lkh-runs", type=int, default=1)
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    old = prev_tour.load()
    print(f"load {os.getloadavg()[0]:.1f}; main = {prev_tour.BASE}")
    print("| instance | method | ratio (seeds) | CPU s (seeds) |\n|---|---|---|---|")
    rows = []
    for n in [int(x) for x in a.size.split(",") if x]:
        D = random_instance(n)
        ref, wall = _lkh(D, a.lkh_runs)
        print(f"| uniform{n} | LKH-3 ({a.lkh_runs} run) | 1.0000 | {wall:.2f} wall |", flush=True)
        rows.append(row(f"uniform{n}", D, ref, a.seeds, old))
    best = read_best_solutions(ROOT / "data" / "tsplib" / "bestSolutions.txt")
    for name in [x for x in a.tsplib.split(",") if x]:
        D = read_tsp(ROOT / "data" / "tsplib" / f"{name}.tsp").D
        rows.append(row(name, D, best[name], a.seeds, old))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

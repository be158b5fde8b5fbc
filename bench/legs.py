"""Hand-run benchmark of the one-leg architecture (issue 9): whole scenes and budgets.

    .venv/bin/python bench/legs.py [--quick] [--no-before]

Side by side in one run, the current tree (**after**) and the version before issue 9's
architecture (**before**: the commit ``BEFORE``, extracted with ``git archive`` into a
temporary directory and imported from there), each in a fresh process per measurement:

* all pairs of ``generate_scene(50, 50, "shelf", seed=1)`` and
  ``generate_scene(20, 100, "rock", seed=1)`` (``leg.all_pairs``, wall and CPU), and
  how many legs are longer than the path through a third goal (after: 0 by the
  closure pass; it reports how many legs it replaced);
* a plan that cannot finish: ``generate_scene(5, n, "shelf", seed=1)`` with n = 500 and
  2000 obstacles and ``planning.time_budget = 3`` — the time from ``plan()``'s start to
  its end (BudgetExceeded or a tour), and the overshoot past the budget. Scene parsing
  and validation (``scene_from_dict``) are timed apart.

The per-leg figures (single queries against OMPL) are in bench/vs_ompl.py.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import ROOT, log, machine_stamp, md_table, run_child_script, save_json, seconds, stamp_line  # noqa: E402

#: The last commit before issue 9's architecture (core/legs.py's contract, before the prepared graph).
BEFORE = "d72ceb1"

_CHILD = r"""
import json, sys, time
sys.path.insert(0, {root!r})
import numpy as np
import pathcoord_ros
from bench.scenegen import generate_scene
from pathcoord_ros.core.base.errors import BudgetExceeded
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.world.scene import scene_from_dict
job = json.loads(sys.argv[1])
out = {{"package": str(pathcoord_ros.__file__).startswith({root!r})}}
t0 = time.perf_counter()
sc = scene_from_dict(generate_scene(job["goals"], job["obstacles"], job["kind"], seed=1))
out["load_s"] = time.perf_counter() - t0
try:   # the compiled kernels are loaded before the plan, as the node and the CLI do
    from pathcoord_ros.core.coordinator.warmup import load_kernels
    out["kernels_s"] = load_kernels()
except ImportError:   # a version without them
    out["kernels_s"] = None
if job["what"] == "all_pairs":
    from pathcoord_ros.core.legs.leg import all_pairs
    world = sc.world()
    w0, c0 = time.perf_counter(), time.process_time()
    res = all_pairs(world, sc.goals, Params())
    out["wall_s"], out["cpu_s"] = time.perf_counter() - w0, time.process_time() - c0
    L = res.lengths
    via = np.min(L[:, :, None] + L[None, :, :] + np.where(np.eye(len(L), dtype=bool), np.inf, 0)[None], axis=1)
    iu = np.triu_indices(len(L), 1)
    rel = (L - via)[iu] / L[iu]
    out["non_metric"] = int(np.sum(rel > 1e-9))
    out["worst_excess"] = float(max(rel.max(), 0.0))
    out["closure"] = res.stats.get("closure")
    out["bent"] = res.stats["bent"]
    out["total_length"] = float(np.sum(L[iu]))
else:
    from pathcoord_ros.core.coordinator.planner import plan
    t0 = time.perf_counter()
    try:
        r = plan(sc, Params({{"planning.time_budget": job["budget"]}}))
        out["result"] = "tour"
    except BudgetExceeded as e:
        out["result"] = "BudgetExceeded: " + str(e)
    out["plan_s"] = time.perf_counter() - t0
    out["overshoot_s"] = out["plan_s"] - job["budget"]
print("RESULT" + json.dumps(out))
"""


def child(root: str, job: dict[str, Any], timeout: float) -> dict[str, Any]:
    """One measurement in a fresh interpreter importing the package from ``root``."""
    return run_child_script(_CHILD, root, job, timeout)


JOBS = [
    {"name": "50 goals x 50 shelves", "what": "all_pairs", "goals": 50, "obstacles": 50, "kind": "shelf"},
    {"name": "20 goals x 100 rocks", "what": "all_pairs", "goals": 20, "obstacles": 100, "kind": "rock"},
    {"name": "5 goals x 500 boxes, budget 3 s", "what": "budget", "goals": 5, "obstacles": 500, "kind": "shelf",
     "budget": 3.0},
    {"name": "5 goals x 2000 boxes, budget 3 s", "what": "budget", "goals": 5, "obstacles": 2000, "kind": "shelf",
     "budget": 3.0},
]


def _median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run of median wall time (its other figures with it), all walls listed."""
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return runs[0]
    ok.sort(key=lambda r: r["wall_s"])
    mid = dict(ok[(len(ok) - 1) // 2])
    mid["walls_s"] = [r["wall_s"] for r in runs if "error" not in r]
    return mid


def run(quick: bool = False, before: bool = True, repeats: int = 3) -> dict[str, Any]:
    """Every job, after and (unless ``before`` is False) before, side by side; the all-pairs
    jobs ``repeats`` times each, alternating, reported by their median run."""
    stamp = machine_stamp()
    rows = []
    with tempfile.TemporaryDirectory(prefix="pcbench_before_") as tmp:
        if before:
            arch = subprocess.run(["git", "-C", str(ROOT), "archive", BEFORE], capture_output=True, check=True)
            subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        for job in JOBS[2:] if quick else JOBS:
            row: dict[str, Any] = {"job": job}
            n = repeats if job["what"] == "all_pairs" else 1
            afters, befores = [], []
            for k in range(n):
                log(f"legs: {job['name']}: after ({k + 1}/{n})")
                afters.append(child(str(ROOT), job, 600))
                if before and not (job["what"] == "budget" and job["obstacles"] > 1000):
                    log(f"legs: {job['name']}: before ({k + 1}/{n})")
                    befores.append(child(tmp, job, 900))
            row["after"] = _median_of(afters) if job["what"] == "all_pairs" else afters[0]
            if befores:
                row["before"] = _median_of(befores) if job["what"] == "all_pairs" else befores[0]
            elif before:
                # the former graph builds all-pairs index arrays of its 26k nodes (~11 GB)
                row["before"] = {"error": "not run: the former seeding graph allocates all-pairs index arrays "
                                          "(~11 GB for 26k nodes) on this scene"}
            rows.append(row)
    return {"stamp": stamp, "quick": quick, "before_commit": BEFORE, "repeats": repeats, "rows": rows}


def render(data: dict[str, Any]) -> str:
    """The markdown section of BENCHMARKS.md."""
    out = ["## One leg in milliseconds: whole scenes and budgets (issue 9)", "", stamp_line(data["stamp"]), "",
           f"Before = commit `{data['before_commit']}` (the version before issue 9's architecture), after = this "
           "tree, each measurement in a fresh process, side by side in one run; all pairs: the median of "
           f"{data.get('repeats', 1)} alternated runs [fastest .. slowest]. Where the tree has compiled "
           "kernels, the process loads them first (`core.warmup.load_kernels`, as the node does before it is "
           "ready and `pathcoord plan` before it plans); that start-up time is shown beside the plan's, not in "
           "it. Per-leg figures against OMPL: see 'Against OMPL'.", ""]
    arows, brows = [], []
    for r in data["rows"]:
        job, a, b = r["job"], r["after"], r.get("before", {})
        if job["what"] == "all_pairs":
            def cell(x: dict[str, Any]) -> list[str]:
                if not x:
                    return ["not run", "-", "-"]
                if "error" in x:
                    return [x["error"], "-", "-"]
                kern = "" if x.get("kernels_s") is None else f" + {seconds(x['kernels_s'])} kernel load"
                spread = ("" if len(x.get("walls_s", [])) < 2 else
                          f" [{seconds(min(x['walls_s']))} .. {seconds(max(x['walls_s']))}]")
                return [f"{seconds(x['wall_s'])} (CPU {seconds(x['cpu_s'])}){spread}{kern}",
                        f"{x['non_metric']} (worst {100 * x['worst_excess']:.2f} %)", f"{x['total_length']:.6f}"]
            arows.append([job["name"], *cell(b), *cell(a), str(a.get("closure", "-"))])
        else:
            def bcell(x: dict[str, Any]) -> list[str]:
                if not x:
                    return ["not run", "-", "-"]
                if "error" in x:
                    return [x["error"], "-", "-"]
                return [seconds(x["load_s"]), f"{seconds(x['plan_s'])} ({x['overshoot_s']:+.2f} s)",
                        x["result"][:90]]
            brows.append([job["name"], *bcell(b), *bcell(a)])
    if arows:
        out += ["All pairs (`leg.all_pairs`): wall (CPU) time, legs longer than the path through a third "
                "goal, and the sum of all leg lengths:", "",
                md_table(["scene", "before: time", "before: non-metric legs", "before: sum of legs",
                          "after: time", "after: non-metric legs", "after: sum of legs", "after: legs closed"],
                         arows), ""]
    out += ["A plan that cannot finish (`planner.plan` with `planning.time_budget = 3`): scene load "
            "(`scene_from_dict`, outside the budget), plan time (overshoot past the budget) and outcome:", "",
            md_table(["scene", "before: load", "before: plan (overshoot)", "before: outcome", "after: load",
                      "after: plan (overshoot)", "after: outcome"], brows), ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the budget jobs")
    ap.add_argument("--no-before", action="store_true", help="measure only the current tree")
    args = ap.parse_args(argv)
    data = run(args.quick, before=not args.no_before)
    save_json("legs.json", data)
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

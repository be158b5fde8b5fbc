"""Hand-run benchmark: replanning after a small change with the leg cache (issue 13).

    .venv/bin/python bench/replan.py [--quick] [--seed 1] [--modes lazy,all] [--json OUT.json]

On ``bench.scenegen.generate_scene(50, 50, 'shelf', seed)`` (``--quick``: 15 goals x 15
shelves) the base scene is planned once from scratch, its legs kept in a
:class:`pathcoord_ros.core.legcache.LegCache`; then each edit is planned twice, side by
side in the same process: with a copy of that cache (``replan``) and from scratch
(``scratch``), both with the same parameters and ``planning.time_budget`` 0, in both
search modes: ``planning.pairs: lazy`` (the default: only the legs the tour search asks
for; each edit timed 3 times, medians) and ``all`` (every pair, once). Edits:

* ``move``: one shelf (drawn with the seed among those whose move keeps every goal
  valid) moved by 0.5 m along x;
* ``add2``: two goals added (drawn in free space);
* ``remove``: one shelf removed (drawn with the seed).

Per edit: wall time of both, their ratio, legs reused / planned, what the obstacle diff
dropped, the largest relative difference of a leg (replan vs scratch), and whether the
two tours are the same.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import log, machine_stamp, md_table, save_json, stamp_line  # noqa: E402
from bench.scenegen import generate_scene  # noqa: E402
from pathcoord_ros.core.errors import SceneError  # noqa: E402
from pathcoord_ros.core.legcache import LegCache  # noqa: E402
from pathcoord_ros.core.params import Params  # noqa: E402
from pathcoord_ros.core.planner import PlanResult, plan  # noqa: E402
from pathcoord_ros.core.scene import scene_from_dict  # noqa: E402

MOVE = 0.5


def edits(base: dict[str, Any], seed: int) -> dict[str, dict[str, Any]]:
    """The edited scenes (see the module docstring), each with a ``what`` note."""
    rng = np.random.default_rng(seed + 1000)
    out: dict[str, dict[str, Any]] = {}
    order = rng.permutation(len(base["obstacles"]))
    for k in order:                               # the first shelf whose move keeps goals valid
        d = copy.deepcopy(base)
        b = d["obstacles"][int(k)]["box"]
        b["min"][0] += MOVE
        b["max"][0] += MOVE
        try:
            scene_from_dict(d)
        except SceneError:
            continue
        d["what"] = f"{d['obstacles'][int(k)]['name']} moved by {MOVE} m along x"
        out["move"] = d
        break
    d = copy.deepcopy(base)
    boxes = [(np.array(o["box"]["min"]), np.array(o["box"]["max"])) for o in base["obstacles"]]
    g = np.array(base["goals"])
    lo, hi = g.min(axis=0), g.max(axis=0)
    added = []
    while len(added) < 2:
        x = rng.uniform(lo, hi)
        if all(np.any(x < a - 0.2) or np.any(x > b + 0.2) for a, b in boxes):
            added.append(x.round(4).tolist())
    d["goals"] = list(d["goals"]) + added
    d["what"] = "two goals added"
    out["add2"] = d
    d = copy.deepcopy(base)
    k = int(rng.integers(len(base["obstacles"])))
    d["what"] = f"{d['obstacles'][k]['name']} removed"
    del d["obstacles"][k]
    out["remove"] = d
    return out


def _timed_plan(d: dict[str, Any], params: Params, cache: LegCache | None) -> tuple[PlanResult, float]:
    scene = scene_from_dict({k: v for k, v in d.items() if k != "what"})
    t0 = time.perf_counter()
    r = plan(scene, params, cache=cache)
    return r, time.perf_counter() - t0


def run(quick: bool = False, seed: int = 1, modes: tuple[str, ...] = ("lazy", "all")) -> dict[str, Any]:
    """Measure every edit in every search mode; returns the JSON-able result."""
    stamp = machine_stamp()
    n = 15 if quick else 50
    base = generate_scene(n, n, "shelf", seed=seed)
    rows = []
    bases = {}
    for mode in modes:
        params = Params({"planning.time_budget": 0.0, "planning.pairs": mode})
        repeats = 3 if mode == "lazy" else 1
        cache = LegCache()
        log(f"replan: base scene {n} goals x {n} shelves (seed {seed}), planning.pairs {mode}, from scratch")
        r0, t_base = _timed_plan(base, params, cache)
        bases[mode] = {"time_s": t_base, "legs": len(cache), "timing": r0.timing}
        log(f"replan: base {t_base:.1f} s, {len(cache)} legs")
        for name, d in edits(base, seed).items():
            t_res, t_scs = [], []
            for _ in range(repeats):             # alternated, so that load drifts hit both alike
                r1, t_re = _timed_plan(d, params, cache.copy())
                r2, t_sc = _timed_plan(d, params, None)
                t_res.append(t_re)
                t_scs.append(t_sc)
            t_re, t_sc = float(np.median(t_res)), float(np.median(t_scs))
            log(f"replan: {mode} {name}: replan {t_re:.2f} s (reused {r1.pairwise.stats['reused']}, "
                f"planned {r1.pairwise.stats['planned']}), scratch {t_sc:.2f} s")
            rows.append(_row(mode, name, d, r1, r2, t_re, t_sc, t_res, t_scs))
    return {"stamp": stamp, "quick": quick, "seed": seed, "goals": n, "shelves": n, "bases": bases,
            "rows": rows}


def _row(mode: str, name: str, d: dict[str, Any], r1: PlanResult, r2: PlanResult, t_re: float, t_sc: float,
         t_res: list[float], t_scs: list[float]) -> dict[str, Any]:
    both = r1.computed & r2.computed
    a, b = r1.pair_lengths[both], r2.pair_lengths[both]
    fin = np.isfinite(a) & np.isfinite(b) & (b > 0)
    return {
            "mode": mode, "edit": name, "what": d["what"], "replan_s": t_re, "scratch_s": t_sc,
            "ratio": t_re / t_sc, "replan_all_s": t_res, "scratch_all_s": t_scs,
            "reused": int(r1.pairwise.stats["reused"]), "planned": int(r1.pairwise.stats["planned"]),
            "cache": r1.pairwise.stats["cache"],
            "replan_timing": r1.timing, "scratch_timing": r2.timing,
            "max_rel_longer": float(np.max((a[fin] - b[fin]) / b[fin])) if fin.any() else 0.0,
            "max_rel_diff": float(np.max(np.abs(a[fin] - b[fin]) / b[fin])) if fin.any() else 0.0,
            "same_inf": bool(np.array_equal(np.isfinite(a), np.isfinite(b))),
            "same_tour": r1.order == r2.order, "tour_replan": r1.tour_length, "tour_scratch": r2.tour_length,
            "pairwise_ratio": r1.timing.get("pairwise", 0.0) / max(r2.timing.get("pairwise", 0.0), 1e-9),
    }


def render(data: dict[str, Any]) -> str:
    """The BENCHMARKS.md section."""
    out = ["## Replanning after small changes: the leg cache (issue 13)", "", stamp_line(data["stamp"]), ""]
    if data.get("quick"):
        out += ["**Quick run** (15 goals x 15 shelves).", ""]
    bases = ", ".join(f"`{m}` {b['time_s']:.1f} s ({b['legs']} blocked legs)" for m, b in data["bases"].items())
    out += [f"`bench/replan.py`: `generate_scene({data['goals']}, {data['shelves']}, 'shelf', "
            f"seed={data['seed']})` planned from scratch once per search mode ({bases}), its legs kept in a "
            "`LegCache`; each edit then planned with a copy of that cache and from scratch, side by side "
            "in one process (same parameters, no time budget; `lazy`: medians of 3 alternated runs, `all`: "
            "one run). *reused / planned*: blocked legs answered by the cache / planned (visible pairs are "
            "straight and count as neither); *dropped*: cached legs the obstacle diff dropped because their "
            "path meets an added obstacle / a removed obstacle's freed space meets their ellipsoid. "
            "*pairwise*: the leg stage alone, replan / scratch. *max rel. diff*: the largest relative "
            "difference of a leg planned in both.", ""]
    rows = []
    for r in data["rows"]:
        c = r["cache"]
        rows.append([r["mode"], r["edit"], r["what"], f"{r['scratch_s']:.2f}", f"{r['replan_s']:.2f}",
                     f"{100 * r['ratio']:.1f} %", "yes" if r["ratio"] <= 0.10 else "**no**",
                     f"{100 * r['pairwise_ratio']:.1f} %", f"{r['reused']} / {r['planned']}",
                     f"{c.get('dropped_added', 0)} / {c.get('dropped_removed', 0)}",
                     f"{r['max_rel_diff']:.1e}", "yes" if r["same_tour"] else "no"])
    out.append(md_table(["pairs", "edit", "change", "scratch [s]", "replan [s]", "replan / scratch", "<= 10 %",
                         "pairwise", "reused / planned", "dropped (added / removed)", "max rel. diff",
                         "same tour"], rows, align="lllrrrcrrrrc"))
    out.append("")
    met = [f"{r['mode']} {r['edit']}" for r in data["rows"] if r["ratio"] <= 0.10]
    out += ["End to end, the 10 % target is met in " + (", ".join(met) if met else "no case") + ". The cache "
            "shortens only the leg stage (*pairwise*); the TSP search (under `lazy` it runs between the "
            "legs' rounds) and the verification take as long as from scratch, and under `lazy` they are most "
            "of a plan. Under `all`, a moved or removed shelf invalidates every leg whose path meets the new "
            "shape or whose ellipsoid meets the space it freed, which in this dense scene is 10-25 % of the "
            "bent legs, and those are the expensive ones. The largest amount by which a replanned leg is "
            f"longer than the one planned from scratch: {max(r['max_rel_longer'] for r in data['rows']):.1e} "
            "(relative; a larger *max rel. diff* is a replanned leg shorter than scratch's, the MGA's spread).",
            ""]
    stages = sorted({k for r in data["rows"] for k in r["replan_timing"]} - {"total"})
    trows = [[r["mode"], r["edit"], *(f"{r['replan_timing'].get(s, 0):.2f} / {r['scratch_timing'].get(s, 0):.2f}"
                                      for s in stages)] for r in data["rows"]]
    out += ["Stage times of the last run, replan / scratch [s]:", "", md_table(["pairs", "edit", *stages], trows),
            ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--modes", default="lazy,all", help="planning.pairs modes to measure (comma list)")
    ap.add_argument("--json", default=None, help="also write the raw result here (default bench/results/replan.json)")
    args = ap.parse_args(argv)
    data = run(args.quick, args.seed, tuple(m for m in args.modes.split(",") if m))
    save_json("replan.json", data)
    if args.json:
        Path(args.json).write_text(__import__("json").dumps(data, indent=1))
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

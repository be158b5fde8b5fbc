"""Hand-run benchmark: replanning after a small change with the leg cache (issue 13).

    .venv/bin/python bench/replan.py [--quick] [--seed 1] [--modes lazy,all] [--json OUT.json]

On ``bench.scenegen.generate_scene(50, 50, 'shelf', seed)`` (``--quick``: 15 goals x 15
shelves) the base scene is planned once from scratch, its legs and tour kept in a
:class:`pathcoord_ros.core.legs.cache.LegCache`; then each edit is planned three ways, side
by side in the same process: with a copy of that cache (``replan``: the default, legs and
the tour search's warm start), with it but ``tsp.warm_start: false`` (``legs only``) and
from scratch (``scratch``), all with the same parameters and ``planning.time_budget`` 0,
in both search modes: ``planning.pairs: lazy`` (the default: only the legs the tour
search asks for; each edit timed 5 times, medians) and ``all`` (every pair, once). The
process's content-keyed memory is reset before each timed plan: from scratch, to that of
a new process (no prepared scene, no fcl objects); for a replan, to what a node holds
that planned the base scene (the base obstacles' prepared scene, with the seeding graph
if it built one, and the fcl objects its check made). Edits:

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
import gc
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import log, machine_stamp, md_table, save_json, stamp_line  # noqa: E402
from bench.scenegen import generate_scene  # noqa: E402
from pathcoord_ros.core.base.errors import SceneError  # noqa: E402
from pathcoord_ros.core.base.params import Params  # noqa: E402
from pathcoord_ros.core.coordinator.planner import PlanResult, plan  # noqa: E402
from pathcoord_ros.core.coordinator.verify import Verifier, clear_fcl_cache  # noqa: E402
from pathcoord_ros.core.legs.cache import LegCache  # noqa: E402
from pathcoord_ros.core.legs.leg import PreparedScene, clear_prepared, prepare_scene  # noqa: E402
from pathcoord_ros.core.world.scene import scene_from_dict  # noqa: E402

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


def _timed_plan(d: dict[str, Any], params: Params, cache: LegCache | None,
                remembered: tuple[dict[str, Any], PlanResult, PreparedScene] | None = None
                ) -> tuple[PlanResult, float]:
    """One timed plan of scene ``d``. What the process remembers besides the leg cache is
    set as it would be: from scratch, nothing (a new process: no prepared scene, no fcl
    objects); for a replan (``remembered``: the base scene, its result and its prepared
    scene), what a node holds that planned the base scene: the base obstacles' prepared
    scene (with the seeding graph if that plan built one) and the fcl objects its check
    made (its paths are checked again to make them)."""
    clear_fcl_cache()
    keep = [] if remembered is None else [remembered[2]]
    clear_prepared(keep=keep)
    if remembered is not None:
        bd, r0, _ = remembered
        base = scene_from_dict({k: v for k, v in bd.items() if k != "what"})
        Verifier(base.obstacles, clearance=base.robot_radius).verify_paths(
            {**r0.pair_paths, "tour": r0.tour_path})
    scene = scene_from_dict({k: v for k, v in d.items() if k != "what"})
    gc.collect()            # no run pays for the garbage of the one before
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
        legs_only = params.with_values({"tsp.warm_start": False})
        repeats = 5 if mode == "lazy" else 1
        cache = LegCache()
        log(f"replan: base scene {n} goals x {n} shelves (seed {seed}), planning.pairs {mode}, from scratch")
        r0, t_base = _timed_plan(base, params, cache)
        bs = scene_from_dict(base)
        base_prepared = prepare_scene(bs.obstacles, bs.robot_radius)   # the one the base plan used
        bases[mode] = {"time_s": t_base, "legs": len(cache), "timing": r0.timing}
        log(f"replan: base {t_base:.1f} s, {len(cache)} legs")
        for name, d in edits(base, seed).items():
            t_res, t_scs, t_los = [], [], []
            for _ in range(repeats):             # alternated, so that load drifts hit all alike
                r1, t_re = _timed_plan(d, params, cache.copy(), remembered=(base, r0, base_prepared))
                r3, t_lo = _timed_plan(d, legs_only, cache.copy(), remembered=(base, r0, base_prepared))
                r2, t_sc = _timed_plan(d, params, None)
                t_res.append(t_re)
                t_los.append(t_lo)
                t_scs.append(t_sc)
            t_re, t_sc = float(np.median(t_res)), float(np.median(t_scs))
            log(f"replan: {mode} {name}: replan {t_re:.3f} s (reused {r1.pairwise.stats['reused']}, "
                f"planned {r1.pairwise.stats['planned']}), legs only {float(np.median(t_los)):.3f} s, "
                f"scratch {t_sc:.3f} s")
            row = _row(mode, name, d, r1, r2, t_re, t_sc, t_res, t_scs)
            row["changed_legs"] = _changed_legs(base, r0, d, r2)
            row.update(legs_only_s=float(np.median(t_los)), legs_only_all_s=t_los,
                       legs_only_ratio=float(np.median(t_los)) / t_sc, legs_only_timing=r3.timing,
                       tour_legs_only=r3.tour_length, same_tour_legs_only=r3.order == r2.order)
            rows.append(row)
    return {"stamp": stamp, "quick": quick, "seed": seed, "goals": n, "shelves": n, "bases": bases,
            "rows": rows}


def _changed_legs(base: dict[str, Any], r0: PlanResult, d: dict[str, Any], r2: PlanResult) -> int:
    """How many legs between goals present in both scenes, computed in both plans from
    scratch, differ in length by more than 1e-6 (relative): what the edit really changed,
    against which the legs the cache's rules planned again can be weighed."""
    where = {tuple(g): i for i, g in enumerate(np.asarray(base["goals"], float).tolist())}
    idx = [(where.get(tuple(g)), j) for j, g in enumerate(np.asarray(d["goals"], float).tolist())]
    idx = [(i, j) for i, j in idx if i is not None]
    count = 0
    for a, (i, j) in enumerate(idx):
        for (k, l2) in idx[a + 1:]:
            if not (r0.computed[i, k] and r2.computed[j, l2]):
                continue
            x, y = r0.pair_lengths[i, k], r2.pair_lengths[j, l2]
            if np.isfinite(x) != np.isfinite(y) or (np.isfinite(x) and abs(x - y) > 1e-6 * max(y, 1e-9)):
                count += 1
    return count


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
    bases = ", ".join(f"`{m}` {b['time_s']:.2f} s ({b['legs']} blocked legs)" for m, b in data["bases"].items())
    out += [f"`bench/replan.py`: `generate_scene({data['goals']}, {data['shelves']}, 'shelf', "
            f"seed={data['seed']})` planned from scratch once per search mode ({bases}), its legs (and its "
            "tour) kept in a `LegCache`; each edit then planned three ways, side by side in one process, "
            "alternated (same parameters, no time budget; `lazy`, the default: medians of 5 runs; `all`: one "
            "run): **scratch** (no cache), **legs only** (the cache's legs, a fresh tour search: "
            "`tsp.warm_start: false`) and **replan** (the default: the cache's legs and the tour search "
            "started from the previous tour). Every timed plan starts with the process's content-keyed memory "
            "reset: from scratch, to a new process's (no prepared scene, no fcl objects); for a replan, to what "
            "a node holds that planned the base scene (the base obstacles' prepared scene with its seeding "
            "graph, the fcl objects its check made), so an edit that keeps the obstacles (two goals added) "
            "finds the graph built, one that changes them builds its own. *reused / planned*: blocked legs "
            "answered by the cache / planned (visible pairs are straight and count as neither); *dropped*: "
            "cached legs the obstacle diff dropped because their path meets an added obstacle / a removed "
            "obstacle's freed space meets their ellipsoid; *legs changed*: legs between goals of both "
            "scenes, computed in both plans from scratch (base and edited), whose length differs (> 1e-6 "
            "relative): what the edit really changed. *leg longer*: the most a leg planned in both is longer "
            "in the replan than from scratch (relative; the issue allows 1e-3). *tour vs scratch*: the "
            "replan's tour length against scratch's.", ""]
    rows = []
    for r in data["rows"]:
        c = r["cache"]
        rows.append([r["mode"], r["edit"], r["what"], f"{r['scratch_s']:.3f}", f"{r['legs_only_s']:.3f}",
                     f"{r['replan_s']:.3f}", f"{100 * r['legs_only_ratio']:.1f} %", f"{100 * r['ratio']:.1f} %",
                     "yes" if r["ratio"] <= 0.10 else "**no**", f"{r['reused']} / {r['planned']}",
                     f"{c.get('dropped_added', 0)} / {c.get('dropped_removed', 0)}",
                     str(r.get("changed_legs", "-")),
                     f"{max(r['max_rel_longer'], 0.0):.1e}",
                     f"{100 * (r['tour_replan'] / r['tour_scratch'] - 1):+.3f} %",
                     "yes" if r["same_tour"] else "no"])
    out.append(md_table(["pairs", "edit", "change", "scratch [s]", "legs only [s]", "replan [s]",
                         "legs only / scratch", "replan / scratch", "<= 10 %", "reused / planned",
                         "dropped (added / removed)", "legs changed", "leg longer", "tour vs scratch", "same tour"],
                        rows, align="lllrrrrrcrrrrrc"))
    out.append("")
    met = [f"{r['mode']} {r['edit']}" for r in data["rows"] if r["ratio"] <= 0.10]
    missed = [r for r in data["rows"] if r["ratio"] > 0.10]
    out += ["The 10 % target (replan / scratch) is met in " + (", ".join(met) if met else "no case") + "."]
    if missed:
        out += ["Missed: " + "; ".join(
            f"{r['mode']} {r['edit']} ({100 * r['ratio']:.0f} %: {r['planned']} legs planned anew, of which "
            f"{r.get('changed_legs', '?')} came out changed, {r['replan_timing'].get('pairwise', 0):.2f} s of legs)"
            for r in missed) + ". Under `all` every pair is a leg, and a moved or removed shelf invalidates every "
            "leg whose path meets its new shape or whose ellipsoid meets the space it freed; in this dense scene "
            "that is a sizeable share of the bent legs, and the most expensive ones, so planning them again "
            "costs a large part of a plan from scratch whatever the rest costs. Many of them come out "
            "unchanged: the ellipsoid rule is exact but conservative (a tighter certificate, the freed space cut "
            "into cells and a one-bend bound around an obstacle that hides a cell from a leg's end, was tried: "
            "it kept 5 of 94 and 34 of 193 more legs and took 3 and 7 s, so it was not kept). The lazy search "
            "(the default) asks for the legs near the tour only, so there the change touches one or three of "
            "them."]
    out += ["", "Stage times of the last run, replan / scratch [s]:", ""]
    stages = sorted({k for r in data["rows"] for k in r["replan_timing"]} - {"total"})
    trows = [[r["mode"], r["edit"], *(f"{r['replan_timing'].get(s, 0):.3f} / {r['scratch_timing'].get(s, 0):.3f}"
                                      for s in stages)] for r in data["rows"]]
    out += [md_table(["pairs", "edit", *stages], trows), ""]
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

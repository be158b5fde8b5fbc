"""Hundreds to thousands of goals (issue 10): the lazy tour search, every core, Ray.

    .venv/bin/python bench/many_goals.py            # the full run (targets, growth, quality, executors)
    .venv/bin/python bench/many_goals.py --quick    # small smoke run

Every measurement runs ``planner.plan`` on a scene of ``bench.scenegen.generate_scene``
in a fresh interpreter (``bench.common.run_isolated``: its own peak RSS and CPU time),
with the default parameters unless a row says otherwise and no time budget, and reports
wall time (median of the repeats), legs planned against pairs, the lazy search's rounds.
Sections:

- **targets**: 100 goals x 20 shelves (<= 5 s), 200 x 50 (<= 15 s), 1000 goals x 100
  obstacles (<= 120 s, < 2 GB peak);
- **growth**: 20 -> 100 goals on the same 20 shelves (time ratio <= 4x for 25x the pairs);
- **quality**: 30 generated scenes of 10-60 goals, the lazy tour against the all-pairs
  tour (same parameters, same seeds): within 0.1 %;
- **executors**: the same plan with 1 and 2 worker processes, and Ray (a local instance,
  2 CPUs) against local, side by side; lengths must be equal.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import (  # noqa: E402
    log,
    machine_stamp,
    md_table,
    median,
    mib,
    run_isolated,
    save_json,
    seconds,
    stamp_line,
)
from pathcoord_ros.core.legs.executor import POOL_MIN_PAIRS  # noqa: E402

TARGETS = [  # (goals, obstacles, kind, seed, wall-time target s, memory target MiB)
    (100, 20, "shelf", 1, 5.0, None),
    (200, 50, "shelf", 1, 15.0, None),
    (1000, 100, "shelf", 1, 120.0, 2048.0),
]
GROWTH = (20, 100, 20, "shelf", 1)   # goals from, goals to, obstacles, kind, seed


def quality_scenes(quick: bool) -> list[tuple[int, int, str, int]]:
    """30 generated scenes of 10-60 goals (shelves and rocks, 3-10 obstacles)."""
    out = []
    for k in range(6 if quick else 30):
        goals = 10 + (k * 50) // 29 if not quick else 10 + 4 * k
        out.append((goals, 3 + (k * 5) % 8, "shelf" if k % 2 == 0 else "rock", 100 + k))
    return out


def case(goals: int, obstacles: int, kind: str, seed: int, values: dict[str, Any] | None = None,
         ray_cpus: int = 0) -> dict[str, Any]:
    """Child-process body: plan one generated scene; the figures of one row."""
    import time

    from bench.scenegen import generate_scene
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.planner import plan
    from pathcoord_ros.core.world.scene import scene_from_dict

    if ray_cpus:
        import ray

        ray.init(num_cpus=ray_cpus, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    scene = scene_from_dict(generate_scene(goals, obstacles, kind, seed=seed))
    params = Params({"planning.time_budget": 0.0, **(values or {})})
    t0 = time.perf_counter()
    res = plan(scene, params)
    wall = time.perf_counter() - t0
    st = res.pairwise.stats
    lz = st.get("lazy") or {}
    return {"goals": goals, "obstacles": obstacles, "kind": kind, "seed": seed, "values": values or {},
            "wall_s": wall, "timing": dict(res.timing), "tour_length": res.tour_length,
            "order": res.order, "pairs_total": st.get("pairs_total"), "pairs": st.get("pairs"),
            "blocked": st.get("blocked"), "bent": st.get("bent"), "executor": st.get("executor"),
            "rounds": lz.get("rounds"), "first_round_legs": lz.get("first_round_legs"),
            "tsp_stages": {k: v for k, v in res.tour.stages.items() if k in ("solver", "time_s")},
            "verified": res.verified}


def _run(goals: int, obstacles: int, kind: str, seed: int, values: dict[str, Any] | None = None,
         repeats: int = 1, timeout: float = 1800.0, ray_cpus: int = 0) -> dict[str, Any]:
    runs = []
    for _ in range(repeats):
        r = run_isolated("bench.many_goals:case", {"goals": goals, "obstacles": obstacles, "kind": kind,
                                                   "seed": seed, "values": values or {}, "ray_cpus": ray_cpus},
                         timeout=timeout)
        if not r["ok"]:
            return {"goals": goals, "obstacles": obstacles, "kind": kind, "seed": seed, "ok": False,
                    "values": values or {}, "timed_out": r["timed_out"], "error": r["stderr_tail"][-600:]}
        runs.append(r)
    res = dict(runs[-1]["result"])
    res.update(ok=True, repeats=repeats, walls=[x["result"]["wall_s"] for x in runs],
               wall_s=median([x["result"]["wall_s"] for x in runs]),
               max_rss_mib=max(x["max_rss_mib"] for x in runs), cpu_s=median([x["cpu_s"] for x in runs]))
    return res


def run(quick: bool = False) -> dict[str, Any]:
    """Measure every section; returns the JSON kept in bench/results/many_goals.json."""
    stamp = machine_stamp()
    reps = 1 if quick else 3
    data: dict[str, Any] = {"stamp": stamp, "quick": quick}
    targets = TARGETS[:1] if quick else TARGETS
    data["targets"] = []
    for g, o, kind, seed, t_max, m_max in targets:
        log(f"many_goals: target {g} x {o} {kind}")
        r = _run(g, o, kind, seed, repeats=reps if g <= 200 else 1)
        r.update(target_s=t_max, target_mib=m_max)
        data["targets"].append(r)
    g0, g1, o, kind, seed = GROWTH
    log("many_goals: growth")
    data["growth"] = [_run(g, o, kind, seed, repeats=reps) for g in ((g0, 40) if quick else (g0, g1))]
    data["quality"] = []
    for g, o, kind, seed in quality_scenes(quick):
        log(f"many_goals: quality {g} x {o} {kind} seed {seed}")
        lazy = _run(g, o, kind, seed)
        full = _run(g, o, kind, seed, {"planning.pairs": "all"})
        data["quality"].append({"goals": g, "obstacles": o, "kind": kind, "seed": seed, "lazy": lazy, "all": full})
    log("many_goals: executors")
    ex: list[dict[str, Any]] = []
    for label, (g, o, kind, seed, extra) in (("all pairs, 50 x 50 shelves", (50, 50, "shelf", 1,
                                                                              {"planning.pairs": "all"})),
                                             ("lazy, 200 x 50 shelves", (200, 50, "shelf", 1, {}))):
        if quick and g > 100:
            continue
        row = {"label": label}
        for name, vals, rc in (("workers 1", {"planning.workers": 1}, 0), ("workers 2", {"planning.workers": 2}, 0),
                               ("ray 2", {"planning.executor": "ray", "planning.workers": 2}, 2)):
            row[name] = _run(g, o, kind, seed, {**extra, **vals}, repeats=1 if quick else 2, ray_cpus=rc)
        ex.append(row)
    data["executors"] = ex
    data["pool_min_pairs"] = POOL_MIN_PAIRS
    data["stamp_end"] = machine_stamp()
    return data


def _cell_time(r: dict[str, Any]) -> str:
    if not r.get("ok"):
        return "timed out" if r.get("timed_out") else "failed"
    return seconds(r["wall_s"])


def render(data: dict[str, Any]) -> str:
    """The BENCHMARKS.md section."""
    out = ["## Hundreds to thousands of goals: lazy legs, every core, Ray (issue 10)", "",
           stamp_line(data["stamp"]), ""]
    if data.get("quick"):
        out += ["**Quick run** (smaller sections).", ""]
    out += ["`planner.plan` with the default parameters (`planning.pairs: lazy`, `planning.workers`: the "
            "machine's cores) and no time budget on `bench.scenegen.generate_scene(goals, obstacles, kind, seed)`, "
            "one fresh process per run (peak RSS = its VmHWM; worker processes not included). Wall time is the "
            "median of the repeats. 'legs planned' = pairs whose leg was computed (visible pairs are exact "
            "at once; 'bent' = blocked legs planned by MGA + RCA) against all pairs.", ""]
    rows = []
    for r in data["targets"]:
        if not r.get("ok"):
            rows.append([f"{r['goals']} x {r['obstacles']} {r['kind']}", _cell_time(r), "-", "-", "-", "-", "-",
                         "-", "no"])
            continue
        ok_t = r["wall_s"] <= r["target_s"]
        ok_m = r["target_mib"] is None or r["max_rss_mib"] < r["target_mib"]
        rows.append([f"{r['goals']} x {r['obstacles']} {r['kind']}", _cell_time(r),
                     f"<= {r['target_s']:g} s" + (f", < {r['target_mib'] / 1024:g} GB" if r["target_mib"] else ""),
                     mib(r["max_rss_mib"]), f"{r['pairs']} of {r['pairs_total']}",
                     f"{r['bent']} of {r['blocked']}", r["rounds"],
                     ", ".join(f"{k} {seconds(v)}" for k, v in r["timing"].items() if k != "total"),
                     "yes" if ok_t and ok_m else "**no**"])
    out += ["### Targets", "", md_table(["scene", "wall", "target", "peak RSS", "legs planned", "bent planned",
                                         "lazy rounds", "stages", "met"], rows), ""]
    g = data["growth"]
    if len(g) == 2 and all(x.get("ok") for x in g):
        ratio = g[1]["wall_s"] / g[0]["wall_s"]
        out += ["### Growth with the goals on the same obstacles", "",
                md_table(["goals", "obstacles", "pairs", "legs planned", "wall"],
                         [[x["goals"], x["obstacles"], x["pairs_total"], x["pairs"], seconds(x["wall_s"])] for x in g]),
                "", f"Time ratio {g[1]['goals']} / {g[0]['goals']} goals: **{ratio:.2f}x** for "
                f"{g[1]['pairs_total'] / g[0]['pairs_total']:.0f}x the pairs (target <= 4x: "
                f"{'met' if ratio <= 4 else '**not met**'}).", ""]
    q = [x for x in data["quality"] if x["lazy"].get("ok") and x["all"].get("ok")]
    if q:
        rows = []
        worst = 0.0
        for x in q:
            rel = x["lazy"]["tour_length"] / x["all"]["tour_length"] - 1
            worst = max(worst, rel)
            rows.append([f"{x['goals']} x {x['obstacles']} {x['kind']} (seed {x['seed']})",
                         f"{x['all']['tour_length']:.6f}", f"{x['lazy']['tour_length']:.6f}", f"{100 * rel:+.4f} %",
                         f"{x['lazy']['bent']} of {x['lazy']['blocked']}", x["lazy"]["rounds"],
                         seconds(x["all"]["wall_s"]), seconds(x["lazy"]["wall_s"])])
        n_bad = sum(1 for x in q if x["lazy"]["tour_length"] > x["all"]["tour_length"] * 1.001)
        out += ["### Quality: lazy against all pairs", "",
                md_table(["scene", "all-pairs tour", "lazy tour", "lazy vs all", "bent planned", "rounds",
                          "all-pairs wall", "lazy wall"], rows), "",
                f"{len(q)} scenes; worst lazy/all - 1 = {100 * worst:+.4f} %; scenes beyond +0.1 %: {n_bad}"
                + (f"; {len(data['quality']) - len(q)} scene(s) failed" if len(q) < len(data["quality"]) else "")
                + ".", ""]
    rows = []
    for row in data.get("executors", []):
        cells = [row["label"]]
        base = row.get("workers 1", {})
        for name in ("workers 1", "workers 2", "ray 2"):
            r = row.get(name, {})
            sp = (f" ({base['wall_s'] / r['wall_s']:.2f}x)" if r.get("ok") and base.get("ok") and name != "workers 1"
                  else "")
            cells.append(_cell_time(r) + sp + (f" [{r['executor']}]" if r.get("ok") else ""))
        same = all(row.get(k, {}).get("ok") and row[k]["tour_length"] == base.get("tour_length")
                   and row[k]["order"] == base.get("order") for k in ("workers 2", "ray 2"))
        cells.append("yes" if same else "**no**")
        rows.append(cells)
    if rows:
        out += ["### Workers and Ray, side by side", "",
                md_table(["plan", "workers 1 (in-process)", "workers 2 (processes)", "Ray, local, 2 actors",
                          "same tour"], rows), "",
                "In brackets: where the legs were actually planned. The pool (or Ray's actors) starts only for a "
                f"request of at least `executor.POOL_MIN_PAIRS` ({data.get('pool_min_pairs', 128)}) legs; a "
                "plan that never asks for that many runs in-process in all three columns, and their differences "
                "are the machine's noise, not parallelism. The local Ray instance is started before the timed "
                "plan; starting its actors is inside it, as is starting the pool and sending it the scene with "
                "its seeding graph (forkserver, pickled once per worker): on this 2-core machine (load average "
                f"{data['stamp'].get('load_avg', ['?'])[0]} at the start) that start is what two workers have to "
                "win back.", ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    data = run(args.quick)
    save_json("many_goals.json", data)
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

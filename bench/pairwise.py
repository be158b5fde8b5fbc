"""Hand-run benchmark of the obstacle-avoidance strategy (issue 2): all pairwise paths.

    .venv/bin/python bench/pairwise.py [--quick] [--repeats 3] [--mga-seeds 100]

Per scene of data/scenes (and generated 50-goal x 50-obstacle scenes), in a
fresh subprocess per scene so that its peak memory (VmHWM) is its own:

* ``pathcoord_ros.core.legs.leg.all_pairs`` on ``scene.world()`` with the default
  ``Params()``, ``--repeats`` times: median wall / CPU time for all pairs, per pair, and
  the stage split of ``result.stats['timing']``;
* the lengths against the scene's ``*.ref.json`` ``pair_lengths`` (upper bounds): worst
  and median ratio over the blocked pairs (straight segment enters an obstacle, by the
  project's exact test) and over all pairs; pairs that beat the reference
  (ratio < 1 - 1e-7, each re-checked collision-free exactly and with python-fcl) and
  pairs worse than it (ratio > 1 + 1e-7);
* the targets: columns.yaml's 66 pairs in <= 1 s wall; generate_scene(50, 50, 'shelf',
  seed=1) in <= 30 s and < 1 GB peak RSS (plus a 'rock' row for comparison).

Then the paper-box MGA reliability: ``shortest_path`` on paper_box.yaml for MGA seeds
0..N-1 under three configurations (default; the paper's plain, unseeded MGA over the
12 box edges; unseeded + local search): how often the final edge set is exactly
{e6, e7} (identified by end points, not index) and in which generation it was found.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import (  # noqa: E402
    SCENES,
    WarningLog,
    baseline_rss_mib,
    fmt,
    log,
    machine_stamp,
    md_table,
    median,
    mib,
    run_isolated,
    save_json,
    seconds,
    stamp_line,
    timed,
)

BEAT_TOL = 1e-7
PAPER_EXACT = 5.519453539987164          # paper_box.ref.json (the paper prints 5.519453549)
E6 = ((2.0, 1.0, -3.0), (2.0, 1.0, 5.0))
E7 = ((2.0, 3.0, -3.0), (2.0, 3.0, 5.0))
MGA_CONFIGS: dict[str, dict[str, Any]] = {
    "default (vgraph seeds + ellipsoid pruning + local search)": {},
    "paper: plain, unseeded, 12 candidate edges": {"mga.seed_from_vgraph": False, "mga.prune_ellipsoid": False,
                                                   "mga.local_search": False},
    "unseeded, 12 edges, + local search": {"mga.seed_from_vgraph": False, "mga.prune_ellipsoid": False,
                                           "mga.local_search": True},
}
GB = 1e9 / 2 ** 20     # 1 GB (10^9 bytes) in MiB: the memory target


def _scene(spec: dict[str, Any]):
    from pathcoord_ros.core.world.scene import load_scene, scene_from_dict

    if "path" in spec:
        return load_scene(spec["path"])
    from bench.scenegen import generate_scene

    g = spec["generate"]
    return scene_from_dict(generate_scene(g["goals"], g["obstacles"], g["kind"], seed=g["seed"]))


def measure_scene(spec: dict[str, Any], repeats: int = 3, fcl_check: bool = True,
                  trace_memory: bool = False) -> dict[str, Any]:
    """Child-process body: time ``all_pairs`` ``repeats`` times on one scene, then check
    every final path (exact segment test on the grown obstacles; python-fcl on the
    original ones when ``fcl_check``). Returns JSON-able figures."""
    import tracemalloc

    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.legs.leg import all_pairs

    scene = _scene(spec)
    world = scene.world()
    goals = np.asarray(scene.goals, float)
    params = Params()
    m = len(goals)
    iu, ju = np.triu_indices(m, k=1)
    blocked = world.segments_blocked(goals[iu], goals[ju])
    walls, cpus, stages = [], [], []
    res = None
    lengths_runs = []
    with WarningLog() as wl:
        for _ in range(repeats):
            res, wall, cpu = timed(lambda: all_pairs(world, goals, params))
            walls.append(wall)
            cpus.append(cpu)
            stages.append(dict(res.stats["timing"]))
            lengths_runs.append(res.lengths[iu, ju].copy())
        peak_traced = None
        if trace_memory:
            tracemalloc.start()
            all_pairs(world, goals, params)
            peak_traced = tracemalloc.get_traced_memory()[1] / 2 ** 20
            tracemalloc.stop()
    spread = float(np.max(np.ptp(np.vstack(lengths_runs), axis=0))) if len(iu) else 0.0
    # independent checks of every final path
    exact_bad, fcl_bad, end_bad = [], [], []
    verifier = None
    if fcl_check:
        from pathcoord_ros.core.coordinator.verify import Verifier

        verifier = Verifier(scene.obstacles, clearance=scene.robot_radius, tol=world.tol)
    for a, b in zip(iu, ju):
        pts = res.paths.get((int(a), int(b)))
        if pts is None:
            continue
        pts = np.asarray(pts, float)
        if not (np.allclose(pts[0], goals[a]) and np.allclose(pts[-1], goals[b])):
            end_bad.append([int(a), int(b)])
        if world.polyline_blocked(pts):
            exact_bad.append([int(a), int(b)])
        if verifier is not None and verifier.verify_path(pts):
            fcl_bad.append([int(a), int(b)])
    info = res.info
    stage_keys = sorted({k for s in stages for k in s})
    return {
        "goals": m, "obstacles": world.n_obstacles, "edges": int(len(world.edge_a)), "pairs": int(len(iu)),
        "blocked": blocked.tolist(), "i": iu.tolist(), "j": ju.tolist(),
        "lengths": lengths_runs[-1].tolist(),
        "methods": [info[(int(a), int(b))].method for a, b in zip(iu, ju)],
        "candidates": [int(info[(int(a), int(b))].candidates) for a, b in zip(iu, ju)],
        "wall_s": walls, "cpu_s": cpus,
        "stages_median": {k: median(s.get(k, 0.0) for s in stages) for k in stage_keys},
        "stats": {k: v for k, v in res.stats.items() if k != "timing"},
        "repeat_spread": spread,
        "exact_blocked_paths": exact_bad, "fcl_violating_paths": fcl_bad, "bad_endpoints": end_bad,
        "fcl_checked": fcl_check, "peak_traced_mib": peak_traced, "warnings": wl.summary(),
    }


def mga_reliability(seeds: int = 100) -> dict[str, Any]:
    """The paper's box: how often each MGA configuration ends on exactly {e6, e7}."""
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.legs.leg import shortest_path
    from pathcoord_ros.core.world.scene import load_scene

    scene = load_scene(SCENES / "paper_box.yaml")
    world = scene.world()
    ea, eb = np.asarray(world.edge_a, float), np.asarray(world.edge_b, float)

    def endpoints(e: int) -> frozenset:
        # rounded: the grown (radius 0) box's vertices may differ from the integers by rounding
        return frozenset([tuple(round(float(v), 9) for v in ea[e]), tuple(round(float(v), 9) for v in eb[e])])

    target = {frozenset(E6), frozenset(E7)}
    out: dict[str, Any] = {}
    for name, over in MGA_CONFIGS.items():
        runs = []
        for s in range(seeds):
            p = Params({**over, "mga.seed": s})
            pp, wall, cpu = timed(lambda p=p: shortest_path(world, scene.goals, 0, 1, p))
            es = {endpoints(e) for e in pp.edges}
            runs.append({"seed": s, "exact_set": es == target and len(pp.edges) == 2, "length": pp.length,
                         "found_generation": int(pp.found_generation), "generations": int(pp.generations),
                         "method": pp.method, "candidates": int(pp.candidates), "evaluations": int(pp.evaluations),
                         "n_edges": len(pp.edges), "wall_s": wall, "cpu_s": cpu})
        ok = [r for r in runs if r["exact_set"]]
        methods: dict[str, int] = {}
        for r in runs:
            methods[r["method"]] = methods.get(r["method"], 0) + 1
        out[name] = {
            "overrides": over, "seeds": seeds, "exact": len(ok),
            "length_ok": sum(1 for r in runs if abs(r["length"] - PAPER_EXACT) <= 1e-9 * PAPER_EXACT),
            "found_generation_median": median(r["found_generation"] for r in ok) if ok else None,
            "found_generation_max": max((r["found_generation"] for r in ok), default=None),
            "worst_length": max(r["length"] for r in runs),
            "unreachable_seeds": [r["seed"] for r in runs if not np.isfinite(r["length"])],
            "candidates_median": median(r["candidates"] for r in runs),
            "evaluations_median": median(r["evaluations"] for r in runs),
            "wall_median": median(r["wall_s"] for r in runs), "methods": methods,
            "failures": [r for r in runs if not r["exact_set"]][:10],
        }
    return out


# ------------------------------------------------------------------------------ driver
def _compare(meas: dict[str, Any], ref: dict[str, Any] | None, scene_name: str) -> dict[str, Any]:
    L = np.asarray([np.inf if x is None else x for x in meas["lengths"]], float)
    blocked = np.asarray(meas["blocked"], bool)
    out: dict[str, Any] = {"beats": [], "worse": []}
    if ref is None:
        return out
    R = np.asarray([[np.inf if x is None else x for x in row] for row in ref["pair_lengths"]], float)
    i, j = np.asarray(meas["i"]), np.asarray(meas["j"])
    r = R[i, j]
    ok = np.isfinite(r) & (r > 0)
    ratio = np.where(ok, L / np.where(ok, r, 1.0), np.nan)
    for k in np.flatnonzero(ok):
        item = {"scene": scene_name, "i": int(i[k]), "j": int(j[k]), "ours": float(L[k]), "ref": float(r[k]),
                "ratio": float(ratio[k]), "method": meas["methods"][k],
                "exact_free": [int(i[k]), int(j[k])] not in meas["exact_blocked_paths"],
                "fcl_free": (None if not meas["fcl_checked"]
                             else [int(i[k]), int(j[k])] not in meas["fcl_violating_paths"])}
        if ratio[k] < 1 - BEAT_TOL:
            out["beats"].append(item)
        elif ratio[k] > 1 + BEAT_TOL:
            out["worse"].append(item)
    sel_b = ok & blocked
    if ok.any():
        k = int(np.nanargmax(np.where(ok, ratio, -np.inf)))
        out["worst_pair"] = [int(i[k]), int(j[k]), float(ratio[k])]
    out.update(
        ratio_all_max=float(np.nanmax(ratio)) if ok.any() else None,
        ratio_all_median=float(np.nanmedian(ratio)) if ok.any() else None,
        ratio_blocked_max=float(np.nanmax(ratio[sel_b])) if sel_b.any() else None,
        ratio_blocked_median=float(np.nanmedian(ratio[sel_b])) if sel_b.any() else None,
        ratio_blocked_min=float(np.nanmin(ratio[sel_b])) if sel_b.any() else None,
    )
    return out


def run(quick: bool = False, repeats: int | None = None, mga_seeds: int | None = None) -> dict[str, Any]:
    """Measure every case (one subprocess per scene) and return the section's raw data."""
    repeats = repeats or (1 if quick else 3)
    mga_seeds = mga_seeds or (20 if quick else 100)
    stamp = machine_stamp()
    base = baseline_rss_mib()
    cases: list[dict[str, Any]] = []
    for path in sorted(SCENES.glob("*.yaml")):
        cases.append({"name": path.stem, "spec": {"path": str(path)}, "ref": path.with_suffix(".ref.json"),
                      "fcl": True, "trace": True})
    n_big = 20 if quick else 50
    for kind in ("shelf", "rock"):
        cases.append({"name": f"generated {kind} {n_big}x{n_big} (seed 1)",
                      "spec": {"generate": {"goals": n_big, "obstacles": n_big, "kind": kind, "seed": 1}},
                      "ref": None, "fcl": False, "trace": False, "kind": kind})
    rows = []
    for c in cases:
        log(f"pairwise: {c['name']}")
        r = run_isolated("bench.pairwise:measure_scene",
                         {"spec": c["spec"], "repeats": repeats, "fcl_check": c["fcl"], "trace_memory": c["trace"]},
                         timeout=1800)
        if not r["ok"]:
            rows.append({"name": c["name"], "error": r["stderr_tail"] or f"exit {r['returncode']}",
                         "timed_out": r["timed_out"]})
            continue
        meas = r["result"]
        ref = json.loads(Path(c["ref"]).read_text()) if c["ref"] and Path(c["ref"]).exists() else None
        meas_small = {k: v for k, v in meas.items() if k not in ("lengths", "blocked", "i", "j", "methods",
                                                                 "candidates")}
        rows.append({"name": c["name"], "generated": c["ref"] is None, "max_rss_mib": r["max_rss_mib"],
                     "child_cpu_s": r["cpu_s"], **meas_small, "n_blocked": int(np.sum(meas["blocked"])),
                     "compare": _compare(meas, ref, c["name"]),
                     "per_pair": {f"{a}-{b}": [ln, bl, me] for a, b, ln, bl, me in
                                  zip(meas["i"], meas["j"], meas["lengths"], meas["blocked"], meas["methods"])}})
    log("pairwise: paper-box MGA reliability")
    rel = mga_reliability(mga_seeds)
    return {"stamp": stamp, "quick": quick, "repeats": repeats, "baseline_rss_mib": base, "scenes": rows,
            "mga_reliability": rel}


def render(data: dict[str, Any]) -> str:
    """The markdown section of BENCHMARKS.md from :func:`run`'s data."""
    out = ["## Pairwise paths (issue 2)", "", stamp_line(data["stamp"]), ""]
    if data.get("quick"):
        out += ["**Quick run** (1 repeat, 20x20 generated scenes): the targets below are NOT evaluated at "
                "their full size.", ""]
    out += [f"`leg.all_pairs` on `scene.world()` with default `Params()`; wall and CPU time are medians "
            f"of {data['repeats']} runs in one fresh process per scene; peak RSS is that process's own "
            f"high-water mark, VmHWM (a process that only imports the core peaks at "
            f"{data['baseline_rss_mib']:.0f} MiB); traced = "
            "tracemalloc peak of one extra run (Python + numpy allocations only). Ratios are ours / reference "
            "(the reference lengths are upper bounds); 'blocked' pairs are those whose straight segment enters "
            "an obstacle.", ""]
    rows, beats, worse, errs, warns = [], [], [], [], []
    for s in data["scenes"]:
        if "error" in s:
            errs.append(f"- {s['name']}: failed ({'timed out' if s.get('timed_out') else s['error']})")
            continue
        c = s["compare"]
        wall, cpu = median(s["wall_s"]), median(s["cpu_s"])
        st = s["stages_median"]
        split = ", ".join(f"{k} {seconds(v)}" for k, v in st.items())
        rows.append([s["name"], s["goals"], s["obstacles"], f"{s['pairs']} / {s['n_blocked']}",
                     fmt(c.get("ratio_blocked_max"), 10), fmt(c.get("ratio_blocked_median"), 10),
                     fmt(c.get("ratio_all_max"), 10), fmt(c.get("ratio_all_median"), 10),
                     len(c["beats"]) if not s["generated"] else "-",
                     len(c["worse"]) if not s["generated"] else "-",
                     seconds(wall), seconds(cpu), seconds(wall / max(s["pairs"], 1)),
                     seconds((st.get("vgraph", 0) + st.get("mga_rca", 0)) / max(s["n_blocked"], 1)),
                     mib(s["max_rss_mib"]), mib(s["peak_traced_mib"]), split])
        beats += c["beats"]
        worse += c["worse"]
        bad = s["exact_blocked_paths"] + s["fcl_violating_paths"] + s["bad_endpoints"]
        if bad:
            errs.append(f"- {s['name']}: paths failing the independent checks: exact {s['exact_blocked_paths']}, "
                        f"fcl {s['fcl_violating_paths']}, wrong end points {s['bad_endpoints']}")
        if s["repeat_spread"] > 0:
            errs.append(f"- {s['name']}: lengths differ between repeats by up to {s['repeat_spread']:.3g} "
                        "(not deterministic)")
        wp = c.get("worst_pair")
        if wp and 1 + 1e-9 < wp[2] <= 1 + BEAT_TOL:
            warns.append(f"- {s['name']}: worst ratio {wp[2]:.12f} at pair {wp[0]}-{wp[1]} (longer than the "
                         f"reference, but by less than the {BEAT_TOL:g} threshold)")
        st_ = s["stats"]
        if st_.get("vgraph_fallback") or st_.get("unreachable"):
            warns.append(f"- {s['name']}: {st_.get('vgraph_fallback', 0)} pairs answered by the visibility-graph "
                         f"path itself (MGA+RCA found nothing shorter), {st_.get('unreachable', 0)} unreachable")
        for w in s.get("warnings", []):
            warns.append(f"- {s['name']}: warning during planning: `{w}`")
    out += [md_table(["scene", "goals", "obst.", "pairs / blocked", "worst ratio blocked", "median ratio blocked",
                      "worst ratio all", "median ratio all", "beat ref", "worse than ref", "wall all pairs",
                      "CPU", "wall / pair", "wall / blocked pair", "peak RSS", "traced", "stage split (median)"],
                     rows, "lrrrrrrrrrrrrrrrl"), ""]
    if beats:
        out += [f"Pairs that beat the reference (ratio < 1 - {BEAT_TOL:g}); every one re-checked collision-free "
                "with the exact segment test on the grown obstacles and with python-fcl on the original ones:", ""]
        out += [md_table(["scene", "pair", "ours", "reference", "improvement", "method", "exact check", "fcl check"],
                         [[b["scene"], f"{b['i']}-{b['j']}", f"{b['ours']:.9f}", f"{b['ref']:.9f}",
                           f"{100 * (1 - b['ratio']):.5f} %", b["method"], "free" if b["exact_free"] else "BLOCKED",
                           {True: "free", False: "VIOLATES", None: "-"}[b["fcl_free"]]] for b in beats]), ""]
    else:
        out += ["No pair beats its reference by more than 1e-7 relative.", ""]
    if worse:
        out += [f"Pairs WORSE than the reference (ratio > 1 + {BEAT_TOL:g}):", ""]
        out += [md_table(["scene", "pair", "ours", "reference", "excess", "method"],
                         [[b["scene"], f"{b['i']}-{b['j']}", f"{b['ours']:.9f}", f"{b['ref']:.9f}",
                           f"{100 * (b['ratio'] - 1):.5f} %", b["method"]] for b in worse]), ""]
    else:
        out += ["No pair is worse than its reference by more than 1e-7 relative (the worst ratios above show "
                "the remaining sub-1e-7 differences).", ""]
    if errs or warns:
        out += ["Notes:", ""] + errs + warns + [""]
    # targets
    by = {s["name"]: s for s in data["scenes"] if "error" not in s}
    tg = []
    col = by.get("columns")
    if col:
        w = median(col["wall_s"])
        tg.append(["columns.yaml: all 66 pairs <= 1 s wall", f"{seconds(w)} wall (CPU {seconds(median(col['cpu_s']))})",
                   "**met**" if w <= 1.0 and col["pairs"] == 66 else "**NOT met**"])
    if not data.get("quick"):
        for s in data["scenes"]:
            if s["name"].startswith("generated shelf"):
                if "error" in s:
                    tg.append(["50x50 shelf: <= 30 s", "failed", "**NOT met**"])
                    continue
                w = median(s["wall_s"])
                tg.append(["50 goals x 50 shelves (seed 1): <= 30 s wall",
                           f"{seconds(w)} wall (runs: {', '.join(seconds(x) for x in s['wall_s'])}; CPU "
                           f"{seconds(median(s['cpu_s']))})", "**met**" if w <= 30 else "**NOT met**"])
                tg.append(["50 goals x 50 shelves (seed 1): < 1 GB (10^9 B = 954 MiB) peak RSS",
                           mib(s["max_rss_mib"]), "**met**" if s["max_rss_mib"] < GB else "**NOT met**"])
    else:
        tg.append(["50x50 targets", "not evaluated in a quick run", "-"])
    out += ["Targets:", "", md_table(["target", "measured", "verdict"], tg, "lll"), ""]
    # MGA reliability
    rel = data["mga_reliability"]
    out += ["### Paper box: MGA reliability", "",
            "`leg.shortest_path` on paper_box.yaml with the paper's MGA parameters (population 20, "
            "10 generations, p_c 0.7, p_m 0.02, elitism 1) for MGA seeds 0.."
            f"{next(iter(rel.values()))['seeds'] - 1}. 'exact {{e6, e7}}' = the final path bends on exactly the "
            "two vertical box edges (2,1,-3)-(2,1,5) and (2,3,-3)-(2,3,5), identified by their end points; "
            f"'length ok' = within 1e-9 relative of {PAPER_EXACT:.9f}; found generation = the generation in "
            "which the final best chromosome appeared (0 = the first generation, i.e. a seed or a random "
            "initial chromosome, possibly after local search).", ""]
    rr = []
    for name, r in rel.items():
        n = r["seeds"]
        meth = ", ".join(f"{k} {v}" for k, v in sorted(r["methods"].items()))
        rr.append([name, f"{r['exact']}/{n} ({100 * r['exact'] / n:.0f} %)", f"{r['length_ok']}/{n}",
                   fmt(r["found_generation_median"]), fmt(r["found_generation_max"]), fmt(r["candidates_median"]),
                   fmt(r["evaluations_median"]), "inf" if r["worst_length"] is None else f"{r['worst_length']:.6f}",
                   seconds(r["wall_median"]), meth])
    out += [md_table(["configuration", "exact {e6, e7}", "length ok", "found gen. (median)", "found gen. (max)",
                      "candidate edges", "RCA evaluations", "worst length", "wall / run", "answer from"], rr,
                     "lrrrrrrrrl"), ""]
    for name, r in rel.items():
        if r.get("unreachable_seeds"):
            over = " ".join(f"{k}={str(v).lower()}" for k, v in r["overrides"].items())
            out.append(f"- **{name}: no path at all** (length inf, method 'unreachable': the MGA never found a "
                       f"collision-free chromosome in its generations, although the pair is reachable) for seeds "
                       f"{r['unreachable_seeds']} (`--set {over} mga.seed=<seed>`).")
        if r["failures"]:
            f = r["failures"][:5]
            out.append(f"- {name}: first failing seeds " + "; ".join(
                f"seed {x['seed']}: {x['n_edges']} edges, length {x['length']:.6f}" for x in f))
    out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--mga-seeds", type=int, default=None)
    args = ap.parse_args(argv)
    data = run(args.quick, args.repeats, args.mga_seeds)
    save_json("pairwise.json", data)
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

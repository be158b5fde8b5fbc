"""Hand-run benchmark: the project's MGA + RCA against OMPL's InformedRRT* and BIT* (issue 6).

    .venv/bin/python bench/vs_ompl.py [--quick] [--max-pairs 8] [--seeds 3] [--budgets 0.1,1]

For each scene of data/scenes and each blocked goal pair (straight segment enters
an obstacle; a fixed seeded sample of at most ``--max-pairs`` per scene):

* the project: ``leg.shortest_path`` with default ``Params()`` on the two goals
  alone (a single query, what the ``plan_path`` service does), median of 5 runs; and,
  for the amortised figure, ``all_pairs`` over the scene's goals (wall time / blocked pairs);
* OMPL 2.0.1 (PyPI wheel, Python bindings): InformedRRT* and BIT* in a 3D
  ``RealVectorStateSpace`` bounded by the scene's bounding box padded by 1 m, path-length
  objective, ``--budgets`` seconds each, ``--seeds`` seeds (one process per seed, since
  OMPL's global seed can be set only once per process), the solution simplified with
  ``ss.simplifySolution()`` as a user would, under two collision checkers:

  - ``exact``: a Python subclass of ``ob.MotionValidator`` whose ``checkMotion`` is the
    project's exact segment test ``World.segments_blocked`` (grown obstacles), plus state
    validity = not inside any obstacle (``World.points_inside``);
  - ``discrete``: OMPL's default ``DiscreteMotionValidator`` (states every 1 % of the
    space's extent) over the same state validity. Every returned path is then checked
    exactly, and the ones that cut an obstacle are counted.

Both checkers are Python callbacks, so OMPL here runs fewer iterations per second than a
C++ user with a native checker would get; the motion-check counts are recorded.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import (  # noqa: E402
    RESULTS,
    ROOT,
    SCENES,
    fmt,
    load_json,
    log,
    machine_stamp,
    md_table,
    median,
    ompl_length_problem,
    pyplot,
    run_isolated,
    save_json,
    seconds,
    stamp_line,
    timed,
)

PLANNERS = ("InformedRRTstar", "BITstar")
MODES = ("exact", "discrete")
REL = 1e-9      # "shorter" means shorter by more than this relative amount


def blocked_pairs(scene_path: str, max_pairs: int, sample_seed: int = 0) -> list[list[int]]:
    """The blocked goal pairs of a scene; a fixed seeded sample of at most ``max_pairs``."""
    from pathcoord_ros.core.world.scene import load_scene

    sc = load_scene(scene_path)
    g = np.asarray(sc.goals, float)
    i, j = np.triu_indices(len(g), k=1)
    b = sc.world().segments_blocked(g[i], g[j])
    pairs = [[int(a), int(c)] for a, c in zip(i[b], j[b])]
    if len(pairs) > max_pairs:
        rng = np.random.default_rng(sample_seed)
        pick = sorted(rng.choice(len(pairs), size=max_pairs, replace=False).tolist())
        pairs = [pairs[k] for k in pick]
    return pairs


# ------------------------------------------------------------------------ child: project
def project_runs(scene_path: str, pairs: list[list[int]], repeats: int = 5) -> dict[str, Any]:
    """The project's single-query lengths and times per pair, and its all-pairs figures.

    Per pair, through ``planner.plan_single_path`` (what the node's ``plan_path`` serves):
    ``cold_wall_s`` is the first query on the scene's obstacles in this process (no
    prepared scene yet: the leg's own ellipsoid graph); ``wall_s`` the median of
    ``repeats`` further queries (the prepared scene's graph, built once, is reused: a
    node answering queries on one obstacle set). ``cli_pairwise_s``: the pairwise stage
    of a 2-goal ``pathcoord plan --json`` in a fresh process (its JSON ``timing``)."""
    import json
    import subprocess
    import tempfile

    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.planner import plan_single_path
    from pathcoord_ros.core.legs.leg import all_pairs, prepare_scene
    from pathcoord_ros.core.world.scene import load_scene, save_scene, scene_from_parts

    sc = load_scene(scene_path)
    world = sc.world()
    goals = np.asarray(sc.goals, float)
    params = Params()
    out = []
    first = True
    prep = None
    for i, j in pairs:
        p, q = goals[i], goals[j]
        cold = None
        if first:          # the first query of the process on these obstacles
            _, cold, _ = timed(lambda p=p, q=q: plan_single_path(sc.obstacles, p, q, params))
            first = False
            # then the obstacle set's seeding-graph nodes, as repeated queries build them (timed apart)
            _, prep, _ = timed(lambda: prepare_scene(sc.obstacles, sc.robot_radius).nodes(params))
        walls, cpus, res = [], [], None
        for _ in range(repeats):
            res, w, c = timed(lambda p=p, q=q: plan_single_path(sc.obstacles, p, q, params))
            walls.append(w)
            cpus.append(c)
        length, pts = res
        with tempfile.TemporaryDirectory(prefix="pcbench_") as tmp:
            two = scene_from_parts(sc.frame_id, sc.robot_radius, sc.obstacles, goals[[i, j]])
            path = Path(tmp, "two.yaml")
            save_scene(two, path)
            r = subprocess.run([sys.executable, "-m", "pathcoord_ros.cli", "plan", str(path), "--json", "-"],
                               capture_output=True, text=True, timeout=600)
            cli = json.loads(r.stdout) if r.returncode == 0 else None
        out.append({"pair": [i, j], "length": length, "wall_s": median(walls), "cpu_s": median(cpus),
                    "cold_wall_s": cold, "free": not world.polyline_blocked(pts),
                    "cli_pairwise_s": None if cli is None else cli["timing"]["pairwise"],
                    "cli_length": None if cli is None else cli["pair_lengths"][0][1],
                    "cli_kernels_s": None if cli is None else cli["timing"].get("kernels"),
                    "points": np.asarray(pts).tolist()})
    walls, res, stages = [], None, []
    for _ in range(repeats):
        res, w, _ = timed(lambda: all_pairs(world, goals, params))
        walls.append(w)
        stages.append(res.stats["timing"])
    n_blocked = int(res.stats["bent"] + res.stats["unreachable"])
    for r in out:
        i, j = r["pair"]
        r["all_pairs_length"] = float(res.lengths[i, j])
    return {"pairs": out, "all_pairs_wall_s": median(walls), "n_blocked": n_blocked, "prepare_graph_s": prep,
            "all_pairs_stages": {k: median(s.get(k, 0.0) for s in stages) for k in stages[-1]},
            "n_pairs": int(res.stats["pairs"])}


# ------------------------------------------------------------------------ child: OMPL
def ompl_runs(scene_path: str, pairs: list[list[int]], seed: int, mode: str,
              budgets: list[float], planners: tuple[str, ...] = PLANNERS) -> list[dict[str, Any]]:
    """One process = one OMPL seed: every pair x planner x budget under one checker."""
    import ompl.util as ou

    ou.RNG.setSeed(int(seed) + 1)          # must precede every other OMPL object; 0 is not allowed
    ou.setLogLevel(ou.LOG_NONE)
    from ompl import base as ob

    from pathcoord_ros.core.world.scene import load_scene

    sc = load_scene(scene_path)
    world = sc.world()
    goals = np.asarray(sc.goals, float)
    allp = np.vstack([goals, world.bounds])
    lo, hi = allp.min(axis=0) - 1.0, allp.max(axis=0) + 1.0
    keep: list[Any] = []          # OMPL objects referenced from C++ must stay alive
    counters = {"states": 0, "motions": 0}

    def valid(s) -> bool:
        counters["states"] += 1
        return bool(world.points_inside(np.array([[s[0], s[1], s[2]]]))[0] < 0)

    class ExactMotionValidator(ob.MotionValidator):
        """checkMotion = the project's exact segment test on the grown obstacles."""

        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
            counters["motions"] += 1
            p = np.array([[s1[0], s1[1], s1[2]]])
            q = np.array([[s2[0], s2[1], s2[2]]])
            return not bool(world.segments_blocked(p, q)[0])

    def as_array(path) -> np.ndarray:
        return np.array([[path.getState(k)[d] for d in range(3)] for k in range(path.getStateCount())])

    def cuts(x: np.ndarray) -> bool:
        return bool(world.segments_blocked(x[:-1], x[1:]).any()) if len(x) > 1 else False

    out = []
    for i, j in pairs:
        for planner in planners:
            for budget in budgets:
                ss, objs = ompl_length_problem(lo, hi, goals[i], goals[j], valid, planner,
                                               ExactMotionValidator if mode == "exact" else None)
                keep += objs
                counters.update(states=0, motions=0)
                t0 = time.perf_counter()
                ss.solve(float(budget))
                t_solve = time.perf_counter() - t0
                rec: dict[str, Any] = {"pair": [i, j], "planner": planner, "budget": budget, "seed": seed,
                                       "mode": mode, "solve_wall_s": t_solve, "solved": False}
                if ss.haveExactSolutionPath():
                    raw = as_array(ss.getSolutionPath())
                    t0 = time.perf_counter()
                    ss.simplifySolution()
                    t_simp = time.perf_counter() - t0
                    simp = as_array(ss.getSolutionPath())
                    rec.update(solved=True, raw_length=float(np.linalg.norm(np.diff(raw, axis=0), axis=1).sum()),
                               length=float(np.linalg.norm(np.diff(simp, axis=0), axis=1).sum()),
                               raw_cuts=cuts(raw), cuts=cuts(simp), simplify_wall_s=t_simp,
                               endpoints_ok=bool(np.allclose(simp[0], goals[i]) and np.allclose(simp[-1], goals[j])),
                               points=simp.tolist())
                rec.update(state_checks=counters["states"], motion_checks=counters["motions"])
                out.append(rec)
    return out


# ------------------------------------------------------------------------ driver
def run(quick: bool = False, max_pairs: int | None = None, seeds: int | None = None,
        budgets: list[float] | None = None, reuse_ompl: dict[str, Any] | None = None,
        before: dict[str, Any] | None = None) -> dict[str, Any]:
    """All scenes: the project's runs, then one OMPL process per (seed, checker).

    ``reuse_ompl``: a previous result (same pairs, budgets and seeds) whose OMPL runs are
    kept for the scenes it has (OMPL does not change between versions of the project);
    the project is re-measured on every scene. ``before``: a result of an earlier version
    whose project figures are kept per scene as ``before`` for a side-by-side view."""
    max_pairs = max_pairs or (2 if quick else 8)
    seeds = seeds or (1 if quick else 3)
    budgets = budgets or [0.1, 1.0]
    stamp = machine_stamp()
    scenes = []
    old = {s["name"]: s for s in (reuse_ompl or {}).get("scenes", []) if "error" not in s}
    prior = {s["name"]: s["project"] for s in (before or {}).get("scenes", []) if "error" not in s}
    for path in sorted(SCENES.glob("*.yaml")):
        pairs = blocked_pairs(str(path), max_pairs)
        if not pairs:
            continue
        log(f"vs_ompl: {path.stem}: {len(pairs)} pairs, project")
        pr = run_isolated("bench.vs_ompl:project_runs", {"scene_path": str(path), "pairs": pairs}, timeout=1800)
        if not pr["ok"]:
            scenes.append({"name": path.stem, "error": pr["stderr_tail"]})
            continue
        prev = old.get(path.stem)
        if prev is not None and prev.get("pairs") == pairs:
            log(f"vs_ompl: {path.stem}: OMPL runs reused from {reuse_ompl['stamp'].get('date', '?')}")
            scenes.append({"name": path.stem, "pairs": pairs, "project": pr["result"], "ompl": prev["ompl"],
                           "errors": prev.get("errors", []), "ompl_reused": True})
            if path.stem in prior:
                scenes[-1]["before"] = prior[path.stem]
            continue
        runs, errors = [], []
        for mode in MODES:
            for seed in range(seeds):
                log(f"vs_ompl: {path.stem}: OMPL {mode} seed {seed}")
                r = run_isolated("bench.vs_ompl:ompl_runs", {"scene_path": str(path), "pairs": pairs, "seed": seed,
                                                             "mode": mode, "budgets": budgets},
                                 timeout=60 + 10 * len(pairs) * len(PLANNERS) * sum(budgets))
                if r["ok"]:
                    runs += r["result"]
                else:
                    errors.append(f"{mode} seed {seed}: " + ("timed out" if r["timed_out"] else r["stderr_tail"]))
        scenes.append({"name": path.stem, "pairs": pairs, "project": pr["result"], "ompl": runs, "errors": errors})
        if path.stem in prior:
            scenes[-1]["before"] = prior[path.stem]
    data = {"stamp": stamp, "quick": quick, "max_pairs": max_pairs, "seeds": seeds, "budgets": budgets,
            "scenes": scenes}
    data["summary"] = summarise(data)
    return data


def summarise(data: dict[str, Any]) -> dict[str, Any]:
    """Per scene and overall figures (the tables and the plot are drawn from these)."""
    budgets = data["budgets"]
    per_scene = []
    shorter, shorter_cut = [], []
    pts: dict[tuple[str, str, float], list[float]] = {}
    for s in data["scenes"]:
        if "error" in s:
            continue
        proj = {tuple(p["pair"]): p for p in s["project"]["pairs"]}
        n_bl = max(s["project"]["n_blocked"], 1)
        amort = s["project"]["all_pairs_wall_s"] / n_bl
        row: dict[str, Any] = {"name": s["name"], "pairs": len(s["pairs"]),
                               "project_wall_median": median(p["wall_s"] for p in proj.values()),
                               "project_cpu_median": median(p["cpu_s"] for p in proj.values()),
                               "all_pairs_stages": s["project"].get("all_pairs_stages", {}),
                               "project_amortised": amort, "cells": {},
                               "n_blocked": s["project"]["n_blocked"], "n_pairs": s["project"]["n_pairs"]}
        row["apairs_differ"] = [list(k) for k, p in proj.items()
                                if abs(p["all_pairs_length"] - p["length"]) > REL * p["length"]]
        for r in s["ompl"]:
            key = (r["mode"], r["planner"], r["budget"])
            c = row["cells"].setdefault("|".join(map(str, key)), {"runs": 0, "solved": 0, "cut": 0, "raw_cut": 0,
                                                                  "ratios": [], "valid_ratios": []})
            c["runs"] += 1
            if not r["solved"]:
                continue
            p = proj[tuple(r["pair"])]
            c["solved"] += 1
            c["cut"] += int(r["cuts"])
            c["raw_cut"] += int(r["raw_cuts"])
            ratio = r["length"] / p["length"]
            c["ratios"].append(ratio)
            if not r["cuts"]:
                c["valid_ratios"].append(ratio)
                pts.setdefault(key, []).append(ratio)
                if r["length"] < p["length"] * (1 - REL):
                    shorter.append({"scene": s["name"], **{k: r[k] for k in ("pair", "planner", "budget", "seed",
                                                                             "mode", "length")},
                                    "project": p["length"]})
            elif r["length"] < p["length"] * (1 - REL):
                shorter_cut.append({"scene": s["name"], **{k: r[k] for k in ("pair", "planner", "budget", "seed",
                                                                         "mode", "length")}, "project": p["length"]})
        # per pair: OMPL's best valid path at the largest budget, any planner / seed, exact checker
        big = max(budgets)
        best_ok = True
        for k, p in proj.items():
            ls = [r["length"] for r in s["ompl"] if r["solved"] and not r["cuts"] and tuple(r["pair"]) == k
                  and r["budget"] == big and r["mode"] == "exact"]
            if ls and p["length"] > min(ls) * (1 + REL):
                best_ok = False
        row["project_le_best_at_max_budget"] = best_ok
        row["time_ratio"] = {str(b): median(b / p["wall_s"] for p in proj.values()) for b in budgets}
        cold = [p["cold_wall_s"] for p in proj.values() if p.get("cold_wall_s") is not None]
        cli = [p["cli_pairwise_s"] for p in proj.values() if p.get("cli_pairwise_s") is not None]
        row["cold_wall"] = median(cold) if cold else None
        row["cli_pairwise_median"] = median(cli) if cli else None
        kern = [p["cli_kernels_s"] for p in proj.values() if p.get("cli_kernels_s") is not None]
        row["cli_kernels_median"] = median(kern) if kern else None
        row["cli_le_best"] = all(p.get("cli_length") is not None and p["cli_length"] <= p["length"] * (1 + 1e-3)
                                 for p in proj.values())
        before = s.get("before")
        row["before_wall_median"] = median(p["wall_s"] for p in before["pairs"]) if before else None
        row["ompl_reused"] = bool(s.get("ompl_reused"))
        row["time_ratio_amortised"] = {str(b): b / amort for b in budgets}
        per_scene.append(row)
    overall = {"|".join(map(str, k)): {"median": median(v), "q25": float(np.percentile(v, 25)),
                                       "q75": float(np.percentile(v, 75)), "n": len(v)} for k, v in pts.items()}
    return {"scenes": per_scene, "shorter_than_project": shorter, "shorter_only_by_cutting": shorter_cut,
            "overall": overall}


def plot(data: dict[str, Any], path: Path) -> Path:
    """Median simplified-length ratio OMPL / project vs time (log), per planner and checker."""
    plt = pyplot()
    summ = data["summary"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    colors = {"InformedRRTstar": "tab:blue", "BITstar": "tab:orange"}
    shift = {("InformedRRTstar", "exact"): 0.88, ("InformedRRTstar", "discrete"): 0.94,
             ("BITstar", "exact"): 1.06, ("BITstar", "discrete"): 1.12}      # keep the bars apart
    for planner in PLANNERS:
        for mode, ls in (("exact", "-"), ("discrete", "--")):
            xs, ys, lo, hi = [], [], [], []
            for b in data["budgets"]:
                c = summ["overall"].get(f"{mode}|{planner}|{b}")
                if c:
                    xs.append(b * shift[(planner, mode)])
                    ys.append(c["median"])
                    lo.append(c["median"] - c["q25"])
                    hi.append(c["q75"] - c["median"])
            if xs:
                ax.errorbar(xs, ys, yerr=[lo, hi], color=colors[planner], ls=ls, marker="o", capsize=3,
                            label=f"{planner} ({mode} checker; valid paths)")
    pw = [r["project_wall_median"] for r in summ["scenes"]]
    pa = [r["project_amortised"] for r in summ["scenes"]]
    if pw:
        ax.plot([median(pw)], [1.0], "k*", ms=14, label="project, single query (median)")
        ax.plot([median(pa)], [1.0], "kP", ms=10, label="project, amortised in all_pairs (median)")
    ax.set_xscale("log")
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("time per pair [s] (OMPL: planning budget)")
    ax.set_ylabel("path length / project's length")
    ax.set_title("OMPL (simplified) / MGA+RCA length, all shared scenes (bars: IQR)", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def render(data: dict[str, Any]) -> str:
    """The markdown section of BENCHMARKS.md."""
    summ = data["summary"]
    budgets = data["budgets"]
    big, small = max(budgets), min(budgets)
    out = ["## Against OMPL: InformedRRT* and BIT* (issue 6)", "", stamp_line(data["stamp"]), ""]
    if data.get("quick"):
        out += ["**Quick run** (few pairs, 1 seed).", ""]
    out += [f"Up to {data['max_pairs']} blocked pairs per scene (fixed seeded sample), {data['seeds']} OMPL seeds, "
            f"budgets {', '.join(f'{b:g} s' for b in budgets)}, 3D `RealVectorStateSpace` over the scene's bounding "
            "box + 1 m, `PathLengthOptimizationObjective`, solution simplified with `ss.simplifySolution()`. "
            "Checkers: **exact** = a Python subclass of `ob.MotionValidator` calling the project's "
            "`World.segments_blocked` (the binding allows it, so no after-the-fact repair was needed; every "
            "returned path is re-checked exactly anyway); **discrete** = OMPL's default discrete motion check "
            "(resolution 1 % of the extent) over state validity `World.points_inside`. Project = "
            "`planner.plan_single_path` on the pair, warm (single query, median of 5) and, amortised, `all_pairs` wall "
            "time / blocked pairs. Ratios are OMPL / project over solved runs with collision-free paths; "
            "'time ratio' = OMPL budget / project time per pair. Both checkers are Python callbacks, so OMPL "
            "gets fewer iterations per second than with a native C++ checker.", ""]
    rows = []
    for r in summ["scenes"]:
        def cell(mode: str, planner: str, b: float, r=r) -> dict[str, Any]:
            return r["cells"].get(f"{mode}|{planner}|{b}", {"runs": 0, "solved": 0, "cut": 0, "raw_cut": 0,
                                                             "ratios": [], "valid_ratios": []})
        lr = []
        for planner in PLANNERS:
            for b in budgets:
                c = cell("exact", planner, b)
                lr.append(f"{fmt(median(c['valid_ratios']), 4)} ({c['solved']}/{c['runs']})")
        cut = []
        for planner in PLANNERS:
            c = cell("discrete", planner, big)
            cs = cell("discrete", planner, small)
            cut.append(f"{cs['cut'] + c['cut']}/{cs['solved'] + c['solved']}")
        rows.append([r["name"], r["pairs"], *lr,
                     f"{seconds(r['project_wall_median'])} ({seconds(r.get('project_cpu_median'))})",
                     seconds(r["project_amortised"]),
                     fmt(r["time_ratio"][str(big)], 3) + "x", fmt(r["time_ratio_amortised"][str(big)], 3) + "x",
                     *cut, "yes" if r["project_le_best_at_max_budget"] else "**NO**"])
    heads = ["scene", "pairs"]
    heads += [f"{p} {b:g} s ratio (solved)" for p in PLANNERS for b in budgets]
    heads += ["project single query wall (CPU)", "project amortised", f"time ratio {big:g} s (single)",
              f"time ratio {big:g} s (amortised)"]
    heads += [f"{p}: discrete-checker paths cutting an obstacle (both budgets)" for p in PLANNERS]
    heads += [f"project <= OMPL best at {big:g} s"]
    out += [md_table(heads, rows), ""]
    # the ways a user asks for one leg, side by side with the previous version's single query
    lrows = []
    for r in summ["scenes"]:
        lrows.append([r["name"], seconds(r.get("before_wall_median")), seconds(r["project_wall_median"]),
                      seconds(r.get("cold_wall")), seconds(r.get("cli_pairwise_median")),
                      seconds(r.get("cli_kernels_median")),
                      fmt(big / r["project_wall_median"], 3) + "x",
                      fmt(big / r["cli_pairwise_median"], 3) + "x" if r.get("cli_pairwise_median") else "-",
                      "yes" if r.get("cli_le_best") else "**NO**", "reused" if r.get("ompl_reused") else "new"])
    out += ["One blocked leg, whichever way a user asks (median over the sampled pairs): **before** = the "
            "previous version's `shortest_path` single query (from that version's run of this benchmark, "
            "on a quieter machine; '-' where it had no such scene); "
            "`plan_single_path` **warm** = repeated queries on one obstacle set (the prepared scene's graph, "
            "built once, reused: the node's `plan_path`); **cold** = the first query on the scene's "
            "obstacles in the benchmark's process (growing them, building their world, the leg's own "
            "ellipsoid graph); **2-goal CLI** = the pairwise stage of `pathcoord plan --json` on a 2-goal "
            "scene in a fresh process (its JSON timing); **CLI kernel load** = the same process's "
            "`timing.kernels`: loading the compiled kernels from numba's disk cache before the plan "
            "(`core.warmup.load_kernels`, once per process, start-up work like an import, not part of the "
            "leg; the node does it before it is ready). 'CLI length ok': the CLI's leg within 0.1 % of the "
            "single query's. OMPL runs 'reused' were kept from the previous run (same pairs, budgets, seeds).",
            "", md_table(["scene", "before", "warm", "cold", "2-goal CLI", "CLI kernel load", f"{big:g} s / warm",
                          f"{big:g} s / CLI", "CLI length ok", "OMPL runs"], lrows), ""]
    # discrete-checker detail
    drows = []
    for r in summ["scenes"]:
        for planner in PLANNERS:
            for b in budgets:
                c = r["cells"].get(f"discrete|{planner}|{b}")
                if not c:
                    continue
                drows.append([r["name"], planner, f"{b:g} s", f"{c['solved']}/{c['runs']}",
                              f"{c['raw_cut']}/{c['solved']}", f"{c['cut']}/{c['solved']}",
                              fmt(median(c["ratios"]), 4), fmt(median(c["valid_ratios"]), 4)])
    tot = {"solved": 0, "cut": 0, "raw_cut": 0}
    for r in summ["scenes"]:
        for k, c in r["cells"].items():
            if k.startswith("discrete|"):
                for f in tot:
                    tot[f] += c[f]
    pct = 100 * tot["cut"] / max(tot["solved"], 1)
    out += ["OMPL's own default (discrete) motion check: how many returned paths cut an obstacle when checked "
            f"exactly (before / after simplification; over all scenes {tot['raw_cut']}/{tot['solved']} raw and "
            f"**{tot['cut']}/{tot['solved']} ({pct:.0f} %) simplified paths cut an obstacle**), and the median "
            "length ratio of all / of the valid ones:", "",
            md_table(["scene", "planner", "budget", "solved", "raw paths cutting", "simplified paths cutting",
                      "ratio all", "ratio valid"], drows), ""]
    # verdicts
    all_le = all(r["project_le_best_at_max_budget"] for r in summ["scenes"])
    worst_single = min((r["time_ratio"][str(big)] for r in summ["scenes"]), default=float("nan"))
    worst_am = min((r["time_ratio_amortised"][str(big)] for r in summ["scenes"]), default=float("nan"))
    slow = [r["name"] for r in summ["scenes"] if r["time_ratio"][str(big)] < 50]
    slow_am = [r["name"] for r in summ["scenes"] if r["time_ratio_amortised"][str(big)] < 50]
    cli = {r["name"]: big / r["cli_pairwise_median"] for r in summ["scenes"] if r.get("cli_pairwise_median")}
    slow_cli = [k for k, v in cli.items() if v < 50]
    worst_cli = min(cli.values(), default=float("nan"))
    out += ["Verdicts:", "",
            f"- Project's length <= OMPL's best valid path at {big:g} s (any planner, any seed, exact checker) on "
            f"every sampled pair of every shared scene: **{'yes' if all_le else 'NO'}**.",
            f"- Project's time per pair >= 50x below OMPL's {big:g} s budget on every shared scene: single query "
            f"**{'yes' if not slow else 'NO'}** (smallest ratio {worst_single:.0f}x"
            + (f"; below 50x: {', '.join(slow)}" if slow else "") + f"); amortised over all pairs **"
            f"{'yes' if not slow_am else 'NO'}** (smallest ratio {worst_am:.0f}x"
            + (f"; below 50x: {', '.join(slow_am)}" if slow_am else "") + "); a 2-goal `pathcoord plan` "
            f"(its pairwise stage, kernels loaded first) **{'yes' if cli and not slow_cli else 'NO'}** (smallest "
            f"ratio {worst_cli:.0f}x" + (f"; below 50x: {', '.join(slow_cli)}" if slow_cli else "") + ").", ""]
    if slow or slow_am:
        why = []
        for r in summ["scenes"]:
            if r["name"] in slow or r["name"] in slow_am:
                st = r.get("all_pairs_stages", {})
                nb = max(int(r.get("n_blocked", 0)), 1)
                why.append(f"{r['name']}: single query {seconds(r['project_wall_median'])} "
                           f"(CPU {seconds(r.get('project_cpu_median'))}); `all_pairs` over its "
                           f"{r.get('n_pairs', '?')} pairs, {r.get('n_blocked', '?')} blocked: visibility graph "
                           f"{seconds(st.get('vgraph'))} ({seconds(st.get('vgraph', 0) / nb)} per blocked pair), "
                           f"MGA + RCA {seconds(st.get('mga_rca'))} ({seconds(st.get('mga_rca', 0) / nb)} per "
                           "blocked pair)")
        out += ["  Why, from the measurements: the seeding visibility graph (obstacle vertices and edge samples, "
                "segment tests between them) is a per-scene cost that the amortised figure charges to the "
                "blocked pairs only, so it dominates where few pairs are blocked; elsewhere it is the MGA + RCA "
                "per pair:", ""] + [f"  - {w}" for w in why] + [""]
    if summ["shorter_than_project"]:
        out += ["Valid OMPL paths SHORTER than the project's (a core issue to look at):", "",
                md_table(["scene", "pair", "planner", "checker", "budget", "seed", "OMPL", "project", "gain"],
                         [[x["scene"], f"{x['pair'][0]}-{x['pair'][1]}", x["planner"], x["mode"], f"{x['budget']:g} s",
                           x["seed"], f"{x['length']:.9f}", f"{x['project']:.9f}",
                           f"{100 * (1 - x['length'] / x['project']):.4f} %"] for x in summ["shorter_than_project"]]),
                ""]
    else:
        out += ["No collision-free OMPL path was shorter than the project's (by more than 1e-9 relative).", ""]
    if summ["shorter_only_by_cutting"]:
        n = len(summ["shorter_only_by_cutting"])
        out += [f"{n} OMPL paths were shorter than the project's only because they cut an obstacle "
                "(all under the discrete checker)." if all(x["mode"] == "discrete" for x in
                                                           summ["shorter_only_by_cutting"])
                else f"{n} OMPL paths were shorter than the project's only because they cut an obstacle.", ""]
    diff = [(r["name"], d) for r in summ["scenes"] for d in r["apairs_differ"]]
    if diff:
        out += ["Pairs where the project's single-query length differs from its `all_pairs` length (different "
                "visibility-graph seeds): " + ", ".join(f"{n} {a}-{b}" for n, (a, b) in diff) + ".", ""]
    errs = [f"- {s['name']}: {e}" for s in data["scenes"] for e in s.get("errors", [])]
    errs += [f"- {s['name']}: {s['error']}" for s in data["scenes"] if "error" in s]
    if errs:
        out += ["Failures:", ""] + errs + [""]
    png = RESULTS / "vs_ompl.png"
    if png.exists():
        out += ["![length ratio vs time](bench/results/vs_ompl.png)", ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--max-pairs", type=int, default=None, help="blocked pairs per scene (sample)")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--budgets", default="0.1,1")
    ap.add_argument("--reuse-ompl", action="store_true",
                    help="keep the OMPL runs of bench/results/vs_ompl.json for the scenes it has")
    ap.add_argument("--before", default=None, metavar="COMMIT",
                    help="show the project figures of bench/results/vs_ompl.json at COMMIT as 'before'")
    args = ap.parse_args(argv)
    before = None
    if args.before:
        import json
        import subprocess

        git = ["git", "-C", str(ROOT), "show", f"{args.before}:bench/results/vs_ompl.json"]
        before = json.loads(subprocess.run(git, capture_output=True, text=True, check=True).stdout)
    data = run(args.quick, args.max_pairs, args.seeds, [float(x) for x in args.budgets.split(",")],
               reuse_ompl=load_json("vs_ompl.json") if args.reuse_ompl else None, before=before)
    save_json("vs_ompl.json", data)
    plot(data, RESULTS / "vs_ompl.png")
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

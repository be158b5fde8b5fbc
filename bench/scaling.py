"""Hand-run benchmark: how planning time and memory grow with goals and obstacles (issue 6).

    .venv/bin/python bench/scaling.py [--quick] [--limit 120] [--seed 1]

The full pipeline ``pathcoord_ros.core.coordinator.planner.plan`` (configuration space, pairwise
MGA + RCA, Hopfield TSP + polish, python-fcl verification) on generated scenes
(``bench/scenegen.generate_scene``, shelf-like boxes and rock-like hulls, seeded), each
point in a fresh subprocess so that its peak RSS is its own:

* goals 5, 10, 20, 50, 100 at 20 obstacles;
* obstacles 1, 5, 10, 20, 50, 100 at 20 goals.

``planning.time_budget`` is set to ``--limit`` seconds; a point whose time, extrapolated
from the previous two of its sweep on log-log axes, would exceed the limit is skipped
(and reported), and so is one that runs out of budget. Growth exponents are fitted by
least squares on log-log axes: time ~ pairs^a over the goal sweep, time ~ edges^b over
the obstacle sweep (points under 0.05 s are left out of the fit).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import (  # noqa: E402
    RESULTS,
    WarningLog,
    baseline_rss_mib,
    fmt,
    log,
    machine_stamp,
    md_table,
    mib,
    pyplot,
    run_isolated,
    save_json,
    seconds,
    stamp_line,
)

STAGES = ("configuration_space", "pairwise.visibility", "pairwise.vgraph", "pairwise.mga_rca", "tsp", "verify")
GOALS = (5, 10, 20, 50, 100)
OBSTACLES = (1, 5, 10, 20, 50, 100)
FIXED = 20
FIT_FLOOR = 0.05
# (stage, variable) pairs fitted per sweep: the total against the sweep's natural size, and
# each stage against the quantity it should scale with
FITS = {
    "goals": (("total", "pairs"), ("pairwise", "pairs"), ("pairwise.mga_rca", "blocked"),
              ("pairwise.vgraph", "goals"), ("tsp", "goals"), ("verify", "pairs")),
    "obstacles": (("total", "edges"), ("pairwise", "edges"), ("pairwise.vgraph", "edges"),
                  ("pairwise.mga_rca", "edges"), ("verify", "edges")),
}


def plan_point(kind: str, goals: int, obstacles: int, seed: int, budget: float) -> dict[str, Any]:
    """Child-process body: plan one generated scene with the full pipeline."""
    import time

    from bench.scenegen import generate_scene
    from pathcoord_ros.core.base.errors import BudgetExceeded
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.planner import plan
    from pathcoord_ros.core.world.scene import scene_from_dict

    scene = scene_from_dict(generate_scene(goals, obstacles, kind, seed=seed))
    world = scene.world()
    info = {"kind": kind, "goals": goals, "obstacles": obstacles, "seed": seed,
            "edges": int(len(world.edge_a)), "facets": int(len(world.facet_normals)),
            "pairs": goals * (goals - 1) // 2}
    params = Params({"planning.time_budget": budget})
    w0, c0 = time.perf_counter(), time.process_time()
    with WarningLog() as wl:
        try:
            res = plan(scene, params)
        except BudgetExceeded as e:
            return {**info, "status": "budget", "message": str(e), "wall_s": time.perf_counter() - w0}
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    st = res.pairwise.stats
    return {**info, "status": "ok", "wall_s": wall, "cpu_s": cpu, "timing": dict(res.timing),
            "blocked": int(st.get("bent", 0) + st.get("unreachable", 0)), "evaluations": int(st.get("evaluations", 0)),
            "max_candidates": int(st.get("max_candidates", 0)), "graph_links": int(st.get("graph_links", 0)),
            "vgraph_fallback": int(st.get("vgraph_fallback", 0)), "tour_length": res.tour_length,
            "verified": bool(res.verified), "warnings": wl.summary()}


def _predict(points: list[dict[str, Any]], xkey: str, x: float) -> float | None:
    """Log-log extrapolation of total time to ``x`` from the last two measured points."""
    ok = [p for p in points if p.get("status") == "ok" and p["wall_s"] > 0]
    if len(ok) < 2:
        return None
    a, b = ok[-2], ok[-1]
    xa, xb = a[xkey], b[xkey]
    if xa <= 0 or xb <= xa:
        return None
    slope = max(1.0, math.log(b["wall_s"] / a["wall_s"]) / math.log(xb / xa))
    return b["wall_s"] * (x / xb) ** slope


def fit(points: list[dict[str, Any]], xkey: str, ykey: str = "total") -> dict[str, Any] | None:
    """Least-squares exponent of y ~ x^k on log-log axes (y = a stage of timing, or 'total')."""
    xs, ys = [], []
    for p in points:
        if p.get("status") != "ok":
            continue
        y = p["timing"].get(ykey, 0.0) if ykey != "wall" else p["wall_s"]
        if p[xkey] > 0 and y >= FIT_FLOOR:
            xs.append(p[xkey])
            ys.append(y)
    if len(xs) < 2:
        return None
    lx, ly = np.log(xs), np.log(ys)
    k, c = np.polyfit(lx, ly, 1)
    r = np.corrcoef(lx, ly)[0, 1] if len(xs) > 2 else 1.0
    return {"exponent": float(k), "coef": float(math.exp(c)), "n": len(xs), "r": float(r),
            "x_range": [min(xs), max(xs)]}


def run(quick: bool = False, limit: float = 120.0, seed: int = 1) -> dict[str, Any]:
    """Both sweeps for both scene kinds, one subprocess per point."""
    goals = (5, 10, 20) if quick else GOALS
    obstacles = (1, 5, 20) if quick else OBSTACLES
    stamp = machine_stamp()
    base = baseline_rss_mib()
    cache: dict[tuple[str, int, int], dict[str, Any]] = {}
    sweeps: dict[str, dict[str, list[dict[str, Any]]]] = {}

    def point(kind: str, g: int, o: int, done: list[dict[str, Any]], xkey: str, x: float) -> dict[str, Any]:
        key = (kind, g, o)
        if key in cache:
            return cache[key]
        pred = _predict(done, xkey, x)
        if pred is not None and pred > limit:
            p = {"kind": kind, "goals": g, "obstacles": o, "status": "skipped", "predicted_s": pred,
                 "pairs": g * (g - 1) // 2}
            log(f"scaling: {kind} {g} goals x {o} obstacles skipped (predicted {pred:.0f} s)")
        else:
            log(f"scaling: {kind} {g} goals x {o} obstacles")
            r = run_isolated("bench.scaling:plan_point", {"kind": kind, "goals": g, "obstacles": o, "seed": seed,
                                                          "budget": limit}, timeout=limit * 1.5 + 30)
            if r["ok"]:
                p = {**r["result"], "max_rss_mib": r["max_rss_mib"], "child_cpu_s": r["cpu_s"]}
            else:
                p = {"kind": kind, "goals": g, "obstacles": o, "pairs": g * (g - 1) // 2,
                     "status": "timeout" if r["timed_out"] else "error", "message": r["stderr_tail"]}
        cache[key] = p
        return p

    for kind in ("shelf", "rock"):
        gs: list[dict[str, Any]] = []
        for g in goals:
            gs.append(point(kind, g, FIXED, gs, "pairs", g * (g - 1) // 2))
        os_: list[dict[str, Any]] = []
        for o in obstacles:
            # the edge count of a point is known only after generating it: extrapolate in obstacles
            os_.append(point(kind, FIXED, o, os_, "obstacles", o))
        sweeps[kind] = {"goals": gs, "obstacles": os_}
    fits: dict[str, Any] = {}
    for kind, sw in sweeps.items():
        fits[kind] = {sweep: {f"{y} ~ {x}": fit(sw[sweep], x, y) for y, x in FITS[sweep]} for sweep in FITS}
    return {"stamp": stamp, "quick": quick, "limit_s": limit, "seed": seed, "baseline_rss_mib": base,
            "fixed": FIXED, "sweeps": sweeps, "fits": fits}


def _stack(ax, pts: list[dict[str, Any]], xkey: str, title: str) -> None:
    ok = [p for p in pts if p.get("status") == "ok"]
    labels = [str(p[xkey]) for p in pts]
    x = np.arange(len(pts))
    bottom = np.zeros(len(pts))
    colors = ["tab:gray", "tab:olive", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
    for stage, col in zip((*STAGES, "other"), colors):
        vals = []
        for p in pts:
            if p.get("status") != "ok":
                vals.append(0.0)
            elif stage == "other":
                vals.append(max(p["timing"].get("total", 0.0) - sum(p["timing"].get(s, 0.0) for s in STAGES), 0.0))
            else:
                vals.append(p["timing"].get(stage, 0.0))
        ax.bar(x, vals, bottom=bottom, color=col, label=stage)
        bottom += np.asarray(vals)
    for k, p in enumerate(pts):
        if p.get("status") != "ok":
            ax.text(k, 0, p.get("status", "?"), ha="center", va="bottom", rotation=90, fontsize=8)
    ax.set_xticks(x, labels)
    ax.set_title(title, fontsize=9)
    ax.set_ylabel("time [s]")
    ax2 = ax.twinx()
    mem = [p.get("max_rss_mib", np.nan) if p.get("status") == "ok" else np.nan for p in pts]
    ax2.plot(x, mem, "k.--", lw=0.8, label="peak RSS")
    ax2.set_ylabel("peak RSS [MiB]", fontsize=8)
    ax2.set_ylim(bottom=0)
    if ok:
        ax.set_ylim(bottom=0)


def plot(data: dict[str, Any]) -> list[Path]:
    plt = pyplot()
    out = []
    for sweep, xkey, xlabel in (("goals", "goals", f"goals (at {data['fixed']} obstacles)"),
                                ("obstacles", "obstacles", f"obstacles (at {data['fixed']} goals)")):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        for ax, kind in zip(axes, ("shelf", "rock")):
            _stack(ax, data["sweeps"][kind][sweep], xkey, f"{kind}-like: time by stage vs {sweep}")
            ax.set_xlabel(xlabel)
        axes[0].legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        p = RESULTS / f"scaling_{sweep}.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        out.append(p)
    return out


def render(data: dict[str, Any]) -> str:
    out = ["## Scaling of the full pipeline (issue 6)", "", stamp_line(data["stamp"]), ""]
    if data.get("quick"):
        out += ["**Quick run** (small sweeps only).", ""]
    out += [f"`planner.plan` (configuration space, pairwise MGA + RCA, Hopfield TSP + polish, python-fcl "
            f"verification) with default parameters and `planning.time_budget` = {data['limit_s']:g} s, on "
            f"`generate_scene(goals, obstacles, kind, seed={data['seed']})`, one fresh process per point. Peak RSS "
            f"is the process's own high-water mark (VmHWM; an import-only process: {data['baseline_rss_mib']:.0f} "
            "MiB). Stage times from `PlanResult.timing`; `configuration_space` is ~0 because the grown obstacles "
            "are built (and cached) while the scene is validated, before `plan` starts. 'blocked' = pairs whose "
            "straight segment enters an obstacle (MGA + RCA pairs).", ""]
    for sweep in ("goals", "obstacles"):
        rows = []
        for kind in ("shelf", "rock"):
            for p in data["sweeps"][kind][sweep]:
                if p.get("status") != "ok":
                    why = (f"skipped: predicted {p['predicted_s']:.0f} s > {data['limit_s']:g} s"
                           if p.get("status") == "skipped" else f"{p.get('status')}: {p.get('message', '')[:80]}")
                    rows.append([kind, p["goals"], p["obstacles"], p.get("edges", "-"), p["pairs"], "-", why,
                                 *["-"] * (len(STAGES) + 2)])
                    continue
                t = p["timing"]
                rows.append([kind, p["goals"], p["obstacles"], p["edges"], p["pairs"], p["blocked"],
                             seconds(t.get("total", p["wall_s"])), *[seconds(t.get(s)) for s in STAGES],
                             seconds(p["cpu_s"]), mib(p["max_rss_mib"])])
        out += [f"### Growing {sweep}", "",
                md_table(["kind", "goals", "obstacles", "edges", "pairs", "blocked", "total", *STAGES, "CPU",
                          "peak RSS"], rows), ""]
    # fits
    frows = []
    for kind, f in data["fits"].items():
        for sweep in ("goals", "obstacles"):
            for name, r in f[sweep].items():
                if r is None:
                    continue
                frows.append([kind, f"growing {sweep}", f"time({name.split(' ~ ')[0]}) ~ {name.split(' ~ ')[1]}^k",
                              f"{r['exponent']:.2f}", f"{r['r']:.3f}", r["n"],
                              f"{fmt(r['x_range'][0])}-{fmt(r['x_range'][1])}"])
    out += ["### Growth on log-log axes", "",
            f"time ~ c x^k fitted by least squares over the points of a sweep with time >= {FIT_FLOOR} s:", "",
            md_table(["kind", "sweep", "fit", "exponent k", "correlation (log-log)", "points", "x range"], frows), ""]
    # where the time goes
    lines = []
    for kind in ("shelf", "rock"):
        for sweep in ("goals", "obstacles"):
            ok = [p for p in data["sweeps"][kind][sweep] if p.get("status") == "ok"]
            if not ok:
                continue
            p = ok[-1]
            tot = p["timing"].get("total", p["wall_s"])
            parts = sorted(((p["timing"].get(s, 0.0), s) for s in STAGES), reverse=True)
            share = ", ".join(f"{s} {100 * v / tot:.0f} %" for v, s in parts if v / tot >= 0.01)
            lines.append(f"- {kind}, largest {sweep} point measured ({p['goals']} goals x {p['obstacles']} "
                         f"obstacles, {seconds(tot)}): {share}.")
            var = "pairs" if sweep == "goals" else "edges"
            ft = data["fits"][kind][sweep].get(f"total ~ {var}")
            if ft:
                lines[-1] += f" Total time grows like {var}^{ft['exponent']:.2f} over this sweep."
    out += ["Where the time goes:", ""] + lines + [""]
    for name in ("scaling_goals.png", "scaling_obstacles.png"):
        if (RESULTS / name).exists():
            out += [f"![{name}](bench/results/{name})", ""]
    warns = sorted({f"{p['kind']} {p['goals']}x{p['obstacles']}: {w}" for kind in data["sweeps"].values()
                    for sw in kind.values() for p in sw for w in p.get("warnings", [])})
    if warns:
        out += ["Warnings raised while planning:", ""] + [f"- `{w}`" for w in warns] + [""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--limit", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    data = run(args.quick, args.limit, args.seed)
    save_json("scaling.json", data)
    plot(data)
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: the compiled kernels of issue 9 against the former numpy code, side by side.

    .venv/bin/python bench/kernels.py [--quick] [--no-profile]

Same data, same process, old and new one after the other (the former implementations are
kept in ``bench/reference/``):

- ``rca``: per-call time of ``rca_batch`` on the populations the MGA really asks for,
  captured while planning the dense shared scenes (every call of the plan's MGA and
  descent, replayed), and on synthetic box-edge populations;
- ``segments``: ``World.segments_blocked`` on batches of vertex-to-vertex links (grazing
  cases are common there) and random segments, on the dense shared scenes and generated
  ones; with the number of answers that differ and how often the former test disagreed
  with itself (batch against single / reversed);
- ``vgraph``: the visibility graph's build on dense rocks, dense shelves and 20 goals x
  100 rocks; and how far a deadline is overshot on 2000 obstacles;
- ``cold_start``: first-call cost of the compiled kernels in a fresh interpreter with an
  empty numba cache, and with the cache filled (what the CLI pays);
- ``profile`` (not with ``--quick``/``--no-profile``): cProfile of a whole plan of 50
  goals x 50 shelves and 20 goals x 100 rocks, before (``--before-rev``, a ``git archive``
  of the tree before the kernels) and after, with where the time went.
"""

from __future__ import annotations

import argparse
import copy
import io
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import (  # noqa: E402
    ROOT,
    SCENES,
    layout_shim,
    load_json,
    log,
    machine_stamp,
    md_table,
    median,
    save_json,
    stamp_line,
)
from bench.reference import rca_numpy, vgraph_numpy, world_numpy  # noqa: E402
from bench.scenegen import generate_scene  # noqa: E402
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.base.termination import Termination  # noqa: E402
from pathcoord_ros.core.coordinator.planner import plan  # noqa: E402
from pathcoord_ros.core.legs import avoidance as pairwise  # noqa: E402
from pathcoord_ros.core.legs import (
    mga,  # noqa: E402
    rca,  # noqa: E402
)
from pathcoord_ros.core.legs.avoidance import _scene_scale, graph_samples  # noqa: E402
from pathcoord_ros.core.legs.vgraph import VisibilityGraph  # noqa: E402
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict  # noqa: E402

BEFORE_REV = "49a8870"     # main before the kernels (the branch point of `kernels`)


def _best(repeat: int, fn, *args, **kw) -> tuple[Any, float]:
    """Result and median wall time of ``repeat`` calls ``fn(*args, **kw)``."""
    ts, res = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        res = fn(*args, **kw)
        ts.append(time.perf_counter() - t)
    return res, median(ts)


# ------------------------------------------------------------------------------ RCA
def capture_rca_calls(scene, max_calls: int, budget: float) -> list[tuple[tuple, dict]]:
    """The RCA calls a plan of ``scene`` makes (MGA, seeds and descent), copied as
    ``rca_batch`` arguments (the MGA's ragged rows padded into a batch with a mask)."""
    calls: list[tuple[tuple, dict]] = []
    real, real_ragged = rca.rca_batch, rca.rca_ragged

    def spy(*a, **k):
        if len(calls) < max_calls:
            calls.append((copy.deepcopy(a), copy.deepcopy(k)))
        return real(*a, **k)

    def spy_ragged(S, G, EA, EB, off, **k):
        if len(calls) < max_calls:
            off = np.asarray(off)
            n = np.diff(off)
            B, L = len(n), max(int(n.max()) if len(n) else 0, 1)
            mask = np.arange(L)[None, :] < n[:, None]
            ea, eb = np.zeros((B, L, 3)), np.zeros((B, L, 3))
            ea[mask], eb[mask] = EA, EB
            calls.append(((np.array(S, float), np.array(G, float), ea, eb, mask), copy.deepcopy(k)))
        return real_ragged(S, G, EA, EB, off, **k)

    mga.rca_ragged, pairwise.rca_batch = spy_ragged, spy
    try:
        plan(scene, Params({"planning.time_budget": budget}))
    except Exception as e:                    # a budget stop still leaves the calls captured
        log(f"kernels: capture plan stopped: {type(e).__name__}")
    finally:
        mga.rca_ragged, pairwise.rca_batch = real_ragged, real
    return calls


def _box_population(rng, B: int) -> tuple[tuple, dict]:
    from bench.rca import box_population

    S, G, a, b, mask = box_population(rng, B=B)
    return (S, G, a, b, mask), {}


def bench_rca(quick: bool) -> list[dict[str, Any]]:
    rows = []
    rng = np.random.default_rng(0)
    sets = []
    for name in ("dense_shelves", "dense_rocks"):
        sc = load_scene(SCENES / f"{name}.yaml")
        calls = capture_rca_calls(sc, 15 if quick else 60, 20.0 if quick else 120.0)
        sets.append((f"{name}: the plan's calls", calls))
    sets.append(("box-edge population 400 x 12", [_box_population(rng, 400) for _ in range(3 if quick else 10)]))
    for label, calls in sets:
        t_old, t_new, dlen, rows_n, edges, lmax, it_eq = [], [], 0.0, 0, 0, 0, []
        for a, k in calls:
            r0, t0 = _best(1 if quick else 3, rca_numpy.rca_batch, *a, **k)
            r1, t1 = _best(1 if quick else 3, rca.rca_batch, *a, **k)
            t_old.append(t0)
            t_new.append(t1)
            dlen = max(dlen, float(np.max(np.abs(r0.lengths - r1.lengths))) if len(r0.lengths) else 0.0)
            it_eq.append(float(np.mean(r0.iterations == r1.iterations)) if len(r0.lengths) else 1.0)
            mask = a[4] if len(a) > 4 and a[4] is not None else k.get("mask")
            rows_n += len(r0.lengths)
            n_e = np.asarray(mask).sum() if mask is not None else np.asarray(a[2]).shape[0] * np.asarray(a[2]).shape[1]
            edges += int(n_e)
            lmax = max(lmax, np.asarray(a[2]).shape[1])
        rows.append({"case": label, "calls": len(calls), "rows": rows_n, "edges": edges, "max_L": lmax,
                     "old_ms_median": 1e3 * median(t_old), "new_ms_median": 1e3 * median(t_new),
                     "old_s_total": float(np.sum(t_old)), "new_s_total": float(np.sum(t_new)),
                     "speedup_total": float(np.sum(t_old) / max(np.sum(t_new), 1e-12)),
                     "max_dlen": dlen, "iterations_equal": float(np.mean(it_eq)) if it_eq else 1.0})
        log(f"kernels: rca {label}: {rows[-1]['speedup_total']:.1f}x")
    return rows


# ------------------------------------------------------------------------------ segments
def _scenes(quick: bool) -> list[tuple[str, Any]]:
    out = [("dense_rocks", load_scene(SCENES / "dense_rocks.yaml")),
           ("dense_shelves", load_scene(SCENES / "dense_shelves.yaml")),
           ("generated 50 shelves", scene_from_dict(generate_scene(50, 50, "shelf"))),
           ("generated 100 rocks", scene_from_dict(generate_scene(20, 100, "rock")))]
    return out[:2] if quick else out


def bench_segments(quick: bool) -> list[dict[str, Any]]:
    rows = []
    rng = np.random.default_rng(1)
    M = 5000 if quick else 20000
    for name, sc in _scenes(quick):
        w = sc.world()
        V = w.vertex_points
        lo, hi = w.bounds
        i, j = rng.integers(0, len(V), (2, M))
        for kind, (P, Q) in (("vertex links", (V[i], V[j])),
                             ("random", (rng.uniform(lo, hi, (M, 3)), rng.uniform(lo, hi, (M, 3))))):
            b0, t0 = _best(1 if quick else 3, world_numpy.segments_blocked, w, P, Q)
            b1, t1 = _best(1 if quick else 3, w.segments_blocked, P, Q)
            rev0 = world_numpy.segments_blocked(w, Q, P)
            half0 = np.concatenate([world_numpy.segments_blocked(w, P[:M // 3], Q[:M // 3]),
                                    world_numpy.segments_blocked(w, P[M // 3:], Q[M // 3:])])
            rows.append({"scene": name, "obstacles": w.n_obstacles, "kind": kind, "segments": M,
                         "blocked": float(b1.mean()), "old_ms": 1e3 * t0, "new_ms": 1e3 * t1,
                         "speedup": t0 / max(t1, 1e-12), "differ": int(np.sum(b0 != b1)),
                         "old_self_inconsistent": int(np.sum((rev0 != b0) | (half0 != b0))),
                         "new_self_inconsistent": int(np.sum(w.segments_blocked(Q, P) != b1))})
            log(f"kernels: segments {name} {kind}: {rows[-1]['speedup']:.1f}x")
    return rows


# ------------------------------------------------------------------------------ vgraph
def _graph_args(sc):
    w = sc.world()
    pr = Params()
    return w, sc.goals, graph_samples(w, pr), pr["vgraph.min_spacing"] * _scene_scale(w, sc.goals)


def _links_differ(g0: Any, g1: Any, m: int) -> int:
    """Links in one graph and not the other (the numpy reference puts the m points first,
    twice, then the obstacle nodes; the graph puts the obstacle nodes first, then the points)."""
    n = g1.n_obstacle_nodes
    to1 = np.r_[n + np.arange(m), n + np.arange(m), np.arange(n)]
    c0, c1 = g0.graph.tocoo(), g1.graph.tocoo()
    links0 = {(min(a, b), max(a, b)) for a, b in zip(to1[c0.row].tolist(), to1[c0.col].tolist())}
    links1 = {(min(a, b), max(a, b)) for a, b in zip(c1.row.tolist(), c1.col.tolist())}
    return len(links0 ^ links1)


def bench_vgraph(quick: bool) -> dict[str, Any]:
    rows = []
    cases = [("dense_rocks", load_scene(SCENES / "dense_rocks.yaml")),
             ("dense_shelves", load_scene(SCENES / "dense_shelves.yaml")),
             ("20 goals x 100 rocks", scene_from_dict(generate_scene(20, 100, "rock")))]
    for name, sc in cases[:2] if quick else cases:
        w, g, k, sp = _graph_args(sc)
        g0, t0 = _best(1, vgraph_numpy.VisibilityGraph, w, g, k, min_spacing=sp)
        g1, t1 = _best(1 if quick else 3, VisibilityGraph, w, g, k, min_spacing=sp)
        rows.append({"scene": name, "nodes": len(g1.nodes), "old_links": g0.n_links, "new_links": g1.n_links,
                     "links_differ": _links_differ(g0, g1, len(g)), "old_s": t0, "new_s": t1,
                     "speedup": t0 / max(t1, 1e-12)})
        log(f"kernels: vgraph {name}: {rows[-1]['speedup']:.1f}x")
    # a deadline on 2000 obstacles
    dl = []
    n_obs = 500 if quick else 2000
    t = time.perf_counter()
    sc = scene_from_dict(generate_scene(20, n_obs, "rock", seed=2))
    w, g, k, sp = _graph_args(sc)
    t_world = time.perf_counter() - t
    for budget in (0.1, 0.3, 1.0):
        t = time.monotonic()
        gr = VisibilityGraph(w, g, k, min_spacing=sp, stop=Termination.at(t + budget))
        el = time.monotonic() - t
        dl.append({"obstacles": n_obs, "nodes": len(gr.nodes), "budget_s": budget, "elapsed_s": el,
                   "overshoot_s": el - budget, "complete": gr.complete, "links": gr.n_links})
    return {"builds": rows, "deadline": dl, "deadline_world_s": t_world}


# ------------------------------------------------------------------------------ cold start
_COLD = """
import time
t = time.perf_counter()
import numpy as np
from pathcoord_ros.core.legs.rca import rca_batch
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.world import World
from pathcoord_ros.core.legs.vgraph import VisibilityGraph
t_import = time.perf_counter() - t
t = time.perf_counter()
rca_batch([0, 0, 0], [1, 1, 1], np.zeros((2, 3, 3)), np.ones((2, 3, 3)))
t_rca = time.perf_counter() - t
t = time.perf_counter()
w = World([ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "b")])
w.segments_blocked([[-1, 0.5, 0.5]], [[2, 0.5, 0.5]]); w.segments_blocked_by([[-1, 0.5, 0.5]], [[2, 0.5, 0.5]])
t_seg = time.perf_counter() - t
t = time.perf_counter()
VisibilityGraph(w, np.array([[-1.0, 0.5, 0.5], [2, 0.5, 0.5]]), 1)
t_vg = time.perf_counter() - t
print({"import": t_import, "rca": t_rca, "segments": t_seg, "vgraph": t_vg})
"""


def bench_cold_start() -> dict[str, Any]:
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty cache (compile)", "cache filled"):
            p = subprocess.run([sys.executable, "-c", _COLD], cwd=str(ROOT), env=env, capture_output=True,
                               text=True, timeout=900)
            out[label] = eval(p.stdout.strip().splitlines()[-1]) if p.returncode == 0 else {"error": p.stderr[-500:]}
    return out


# ------------------------------------------------------------------------------ profiles
_PROFILE = """
import cProfile, json, sys, time
sys.path.insert(0, sys.argv[1])
#LAYOUT_SHIM
from bench.scenegen import generate_scene
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.world.scene import scene_from_dict
n, m, kind = int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
unlimited = Params({"planning.time_budget": 0.0})
plan(scene_from_dict(generate_scene(3, 4, kind)))            # kernels compiled / loaded first
sc = scene_from_dict(generate_scene(n, m, kind))
t = time.perf_counter()
res = plan(sc, unlimited)
wall = time.perf_counter() - t
pr = cProfile.Profile()
pr.enable()
plan(scene_from_dict(generate_scene(n, m, kind)), unlimited)
pr.disable()
pr.dump_stats(sys.argv[5])
print(json.dumps({"wall_s": wall, "tour_length": res.tour_length, "timing": res.timing}))
"""

# Entry points whose cumulative time says where a plan's time went (each includes the
# numpy / compiled work below it): (label, file suffixes: the flat core's and the rooms',
# function names).
_ENTRIES = (("rca_batch", ("core/rca.py", "core/legs/rca.py"), ("rca_batch",)),
            ("segment tests", ("core/world.py", "core/world/world.py"), ("segments_blocked", "segments_blocked_by")),
            ("visibility graph build", ("core/vgraph.py", "core/legs/vgraph.py"), ("__init__",)),
            ("seed edges", ("core/pairwise.py", "core/legs/avoidance.py"), ("seed_edges_t", "seed_sequences")),
            ("MGA evaluation", ("core/mga.py", "core/legs/mga.py"), ("evaluate_orders",)),
            ("pairwise stage", ("core/pairwise.py", "core/legs/leg.py"), ("all_pairs", "plan_legs")))
#: Entries whose matched functions call one another (their times are not summed).
_NESTED = frozenset({"MGA evaluation", "pairwise stage"})


def _profile_summary(path: str, tree: str) -> dict[str, Any]:
    st = pstats.Stats(path, stream=io.StringIO())
    total = max((v[3] for (f, _, fn), v in st.stats.items() if fn == "plan" and f.endswith("planner.py")),
                default=sum(v[2] for v in st.stats.values()))
    entries = {}
    for label, suffix, funcs in _ENTRIES:
        # outermost calls only: the cumulative time of a function is not counted again
        # for its recursive or nested calls (pstats' cumtime already excludes recursion)
        cum = [v[3] for (f, _, fn), v in st.stats.items() if f.endswith(suffix) and fn in funcs]
        # where one matched function holds another, the outer one (the larger): BatchEvaluator.
        # evaluate_orders holds PathEvaluator.evaluate_orders, all_pairs holds plan_legs
        entries[label] = (max(cum) if cum else 0.0) if label in _NESTED else sum(cum)
    top = []
    for (fname, line, func), (_cc, _nc, tt, ct, _callers) in st.stats.items():
        rel = fname
        for pref in (tree + os.sep, str(ROOT) + os.sep):
            rel = rel.replace(pref, "")
        if "site-packages" in rel:
            rel = rel.split("site-packages" + os.sep, 1)[1]
        top.append((tt, ct, f"{rel}:{line}({func})"))
    top.sort(reverse=True)
    return {"total_s": total, "entries": entries,
            "top": [{"tottime_s": a, "cumtime_s": b, "function": c} for a, b, c in top[:12]]}


def bench_profile(before_rev: str) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        before.mkdir()
        arch = subprocess.run(["git", "archive", before_rev], cwd=str(ROOT), capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(before)], input=arch.stdout, check=True)
        for n, m, kind in ((50, 50, "shelf"), (20, 100, "rock")):
            for label, tree in (("before", str(before)), ("after", str(ROOT))):
                prof = str(Path(tmp) / f"{label}_{kind}.prof")
                src = _PROFILE.replace("#LAYOUT_SHIM\n", layout_shim())
                p = subprocess.run([sys.executable, "-c", src, tree, str(n), str(m), kind, prof],
                                   cwd=tmp, capture_output=True, text=True, timeout=3600)
                if p.returncode != 0:
                    rows.append({"scene": f"{n} x {m} {kind}", "version": label, "error": p.stderr[-800:]})
                    continue
                res = json.loads(p.stdout.strip().splitlines()[-1])
                rows.append({"scene": f"{n} goals x {m} {'shelves' if kind == 'shelf' else 'rocks'}",
                             "version": label, **res,
                             "profile": _profile_summary(prof, tree)})
                log(f"kernels: profile {n}x{m} {kind} {label}: {res['wall_s']:.1f} s")
    return rows


# ------------------------------------------------------------------------------ run / render
PARTS = ("cold_start", "profile", "rca", "segments", "vgraph")


def run(quick: bool = False, profile: bool = True, before_rev: str = BEFORE_REV,
        only: tuple[str, ...] = PARTS, previous: dict[str, Any] | None = None) -> dict[str, Any]:
    """All parts (or ``only`` some, the others kept from ``previous``)."""
    import numba

    data: dict[str, Any] = dict(previous or {})
    data.update({"stamp": machine_stamp(), "quick": quick, "numba": numba.__version__})
    if only != PARTS:
        data["stamp"]["parts_measured"] = list(only)
    fns = {"cold_start": bench_cold_start,
           "profile": lambda: bench_profile(before_rev) if profile and not quick else [],
           "rca": lambda: bench_rca(quick), "segments": lambda: bench_segments(quick),
           "vgraph": lambda: bench_vgraph(quick)}
    for part in PARTS:
        if part in only:
            data[part] = fns[part]()
    data["stamp"]["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    return data


def render(d: dict[str, Any]) -> str:
    out = ["## Compiled kernels: RCA, segment tests, visibility graph (issue 9)", "", stamp_line(d["stamp"]), ""]
    if d["stamp"].get("parts_measured"):
        out += [f"(Re-measured at that date: {', '.join(d['stamp']['parts_measured'])}; the other parts are "
                "from an earlier run of the same script.)", ""]
    le = d["stamp"].get("load_avg_end")
    out += [f"From `bench/kernels.py{' --quick' if d.get('quick') else ''}`, numba {d.get('numba')}; "
            f"load average at the end {le[0] if le else '?'} (a loaded machine: ratios are side by side, "
            "same data, same process). *old* = the former numpy code (bench/reference/), *new* = the "
            "compiled kernels.", ""]
    cs = d.get("cold_start", {})
    if cs:
        out += ["Cold start (fresh interpreter; first call of each kernel, s):", "",
                md_table(["numba cache", "import", "rca_batch", "segment tests", "visibility graph"],
                         [[k, *(f"{v.get(x, float('nan')):.2f}" for x in ("import", "rca", "segments", "vgraph"))]
                          for k, v in cs.items()]), ""]
    out += ["`rca_batch`, per call (median) and in total over the calls:", "",
            md_table(["case", "calls", "rows", "max L", "old ms", "new ms", "total old s", "total new s", "speed-up",
                      "max |dlen|", "same iterations"],
                     [[r["case"], r["calls"], r["rows"], r["max_L"], f"{r['old_ms_median']:.2f}",
                       f"{r['new_ms_median']:.3f}", f"{r['old_s_total']:.2f}", f"{r['new_s_total']:.3f}",
                       f"{r['speedup_total']:.1f}x", f"{r['max_dlen']:.1e}", f"{100 * r['iterations_equal']:.1f} %"]
                      for r in d["rca"]]), ""]
    out += ["`World.segments_blocked` (differ = answers that changed, all on grazing segments; "
            "self-inconsistent = answers that changed with the batch's split or the direction):", "",
            md_table(["scene", "obstacles", "segments", "blocked", "old ms", "new ms", "speed-up", "differ",
                      "old self-inconsistent", "new self-inconsistent"],
                     [[r["scene"], r["obstacles"], f"{r['segments']} {r['kind']}", f"{100 * r['blocked']:.0f} %",
                       f"{r['old_ms']:.0f}", f"{r['new_ms']:.1f}", f"{r['speedup']:.1f}x", r["differ"],
                       r["old_self_inconsistent"], r["new_self_inconsistent"]] for r in d["segments"]]), ""]
    vg = d["vgraph"]
    out += ["Visibility graph build:", "",
            md_table(["scene", "nodes", "links old / new", "graph entries differ", "old s", "new s", "speed-up"],
                     [[r["scene"], r["nodes"], f"{r['old_links']} / {r['new_links']}", r["links_differ"],
                       f"{r['old_s']:.2f}", f"{r['new_s']:.2f}", f"{r['speedup']:.1f}x"] for r in vg["builds"]]), ""]
    out += [f"Deadline of the graph build on {vg['deadline'][0]['obstacles']} rocks (scene and World built in "
            f"{vg['deadline_world_s']:.1f} s beforehand):", "",
            md_table(["nodes", "budget s", "elapsed s", "overshoot s", "complete", "links"],
                     [[r["nodes"], r["budget_s"], f"{r['elapsed_s']:.3f}", f"{r['overshoot_s']:+.3f}", r["complete"],
                       r["links"]] for r in vg["deadline"]]), ""]
    if d.get("profile"):
        out += ["Whole plans (default parameters, no time budget), before and after; wall time of a plain "
                "run, then cumulative time under cProfile of the plan and of its parts (the parts overlap: "
                "the pairwise stage holds the others; MGA evaluation = its RCA and segment-test calls; before, the "
                "graph's link tests were segment tests too):", ""]
        labels = [e[0] for e in _ENTRIES]
        rows = []
        for r in d["profile"]:
            if "error" in r:
                rows.append([r["scene"], r["version"], "error", *[""] * (len(labels) + 2)])
                continue
            pf = r["profile"]
            tot = max(pf["total_s"], 1e-12)
            rows.append([r["scene"], r["version"], f"{r['wall_s']:.1f}", f"{r['tour_length']:.6f}", f"{tot:.1f}",
                         *(f"{pf['entries'][x]:.1f} ({100 * pf['entries'][x] / tot:.0f} %)" for x in labels)])
        out += [md_table(["scene", "version", "wall s", "tour length", "profiled plan s", *labels], rows), ""]
        for r in d["profile"]:
            if "error" in r:
                continue
            out += [f"<details><summary>{r['scene']}, {r['version']}: top functions by own time</summary>", "",
                    md_table(["own s", "cumulative s", "function"],
                             [[f"{t['tottime_s']:.2f}", f"{t['cumtime_s']:.2f}", f"`{t['function']}`"]
                              for t in r["profile"]["top"]]), "", "</details>", ""]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--before-rev", default=BEFORE_REV)
    ap.add_argument("--only", default="", help=f"comma list of parts to re-measure ({', '.join(PARTS)}); "
                    "the others are kept from bench/results/kernels.json")
    args = ap.parse_args()
    only = tuple(args.only.split(",")) if args.only else PARTS
    bad = [x for x in only if x not in PARTS]
    if bad:
        ap.error(f"unknown part(s) {bad}")
    data = run(args.quick, not args.no_profile, args.before_rev, only,
               load_json("kernels.json") if args.only else None)
    save_json("kernels.json", data)
    print(render(data))


if __name__ == "__main__":
    main()

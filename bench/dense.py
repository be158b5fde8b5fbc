"""Exact legs in dense clutter and legs that scale with the leg (issue 21), side by side.

    .venv/bin/python bench/dense.py [--quick] [--before COMMIT]

Before = ``BEFORE`` (the scene-wide seeding graph with its minimum spacing, the MGA
decoding in the guide's order, the whole result turned into lists), extracted with ``git
archive``; after = this tree. Every measurement in a fresh process, before and after
alternating, on the same scene files (this tree's ``data/scenes``):

* **exact**: all pairs of every shared scene with a reference (``data/scenes/*.ref.json``)
  and of the ten dense scenes (``data/scenes/dense``): legs more than 0.1 % over the best
  known, the worst ratio, legs shorter than the best known, CPU time;
* **warm legs**: every blocked pair of ``dense_shelves`` / ``dense_rocks`` planned one by
  one on a prepared scene after one warm-up leg (CPU per leg, median);
* **two goals**: the pairwise stage of a 2-goal plan on ``dense_shelves`` (warm process);
* **50 x 50**: all pairs of 50 goals among 50 shelves;
  (every plan here without a time budget: the default 60 s would stop the slowest);
* **big**: 5 goals among 500 boxes (the whole plan), and one bent leg among 2000 boxes
  cold and warm (a prepared scene, the second leg);
* **3000 goals**: ``pathcoord plan --json`` of 3000 goals among 100 shelves, from the
  process's start to its exit, and its peak RSS.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import ROOT, log, machine_stamp, md_table, median, run_child_script, save_json, stamp_line  # noqa: E402
from bench.scenegen import generate_scene  # noqa: E402

#: main before issue 21's legs (the fleet merge).
BEFORE = "73a2107"

_CHILD = r"""
import glob, json, os, sys, time
sys.path.insert(0, {root!r})
import numpy as np
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.coordinator.warmup import load_kernels
from pathcoord_ros.core.legs.leg import plan_leg, prepare_scene
from pathcoord_ros.core.world.scene import load_scene
job = json.loads(sys.argv[1])
load_kernels()
ONE = Params({{"planning.pairs": "all", "planning.workers": 1, "planning.time_budget": 0}})

def blocked(world, g):
    return [(i, j) for i in range(len(g)) for j in range(i + 1, len(g))
            if world.segments_blocked(g[i][None], g[j][None])[0]]

out = {{}}
if job["what"] == "exact":
    for f in job["scenes"]:
        ref = json.load(open(f[:-5] + ".ref.json"))
        R = np.array([[np.inf if v is None else v for v in row] for row in ref["pair_lengths"]])
        c0 = time.process_time()
        r = plan(load_scene(f), ONE)
        cpu = time.process_time() - c0
        L = np.asarray(r.pair_lengths, float)
        iu = np.triu_indices(len(L), 1)
        ok = np.isfinite(R[iu])
        ratio = L[iu][ok] / R[iu][ok]
        out[os.path.basename(f)] = {{"pairs": int(ok.sum()), "over": int((ratio > 1.001).sum()),
                                    "worst": float(ratio.max()), "shorter": int((ratio < 1 - 1e-9).sum()),
                                    "best": float(ratio.min()), "cpu_s": cpu, "tour": float(r.tour_length)}}
elif job["what"] == "warm":
    for f in job["scenes"]:
        sc = load_scene(f)
        sn = prepare_scene(sc.obstacles, sc.robot_radius)
        g = np.asarray(sc.goals, float)
        pairs = blocked(sn.world, g)
        plan_leg(sn, g[pairs[0][0]], g[pairs[0][1]], Params())
        ts = []
        for i, j in pairs[1:]:
            c0 = time.process_time()
            plan_leg(sn, g[i], g[j], Params())
            ts.append(time.process_time() - c0)
        out[os.path.basename(f)] = {{"legs": len(ts), "median_ms": float(np.median(ts) * 1e3),
                                    "max_ms": float(np.max(ts) * 1e3)}}
elif job["what"] == "two_goals":
    sc = load_scene(job["scene"])
    from pathcoord_ros.core.world.scene import scene_from_dict
    import yaml
    d = yaml.safe_load(open(job["scene"]))
    ts = []
    for k in range(job["repeats"] + 1):
        d2 = dict(d, goals=d["goals"][k % 3: k % 3 + 2])
        r = plan(scene_from_dict(d2), ONE)
        if k:
            ts.append(r.timing["pairwise"])
    out = {{"pairwise_ms": float(np.median(ts) * 1e3)}}
elif job["what"] == "plan":
    sc = load_scene(job["scene"])
    w0, c0 = time.perf_counter(), time.process_time()
    r = plan(sc, Params({{"planning.pairs": job.get("pairs", "all"), "planning.workers": 1,
                         "planning.time_budget": 0}}))
    out = {{"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0, "length": float(r.tour_length)}}
elif job["what"] == "big_leg":
    sc = load_scene(job["scene"])
    c0 = time.process_time()
    sn = prepare_scene(sc.obstacles, sc.robot_radius)
    prep = time.process_time() - c0
    g = np.asarray(sc.goals, float)
    pairs = blocked(sn.world, g)
    ts, lens = [], []
    for i, j in pairs[:job["legs"]]:
        c0 = time.process_time()
        lens.append(float(plan_leg(sn, g[i], g[j], Params()).length))
        ts.append(time.process_time() - c0)
    out = {{"prepare_s": prep, "cold_s": ts[0], "warm_ms": float(np.median(ts[1:]) * 1e3) if len(ts) > 1 else None,
            "legs": len(ts), "lengths": lens}}
import resource as _r
out["peak_mib"] = _r.getrusage(_r.RUSAGE_SELF).ru_maxrss / 1024.0
print("RESULT" + json.dumps(out))
"""

_CLI = r"""
import sys
sys.path.insert(0, {root!r})
from pathcoord_ros.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _cli_run(root: str, scene: Path, out: Path, timeout: float) -> dict[str, Any]:
    """``pathcoord plan SCENE --json OUT -q`` of the tree ``root`` in a fresh process: wall
    time from start to exit and the process's own peak RSS (``wait4``)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", _CLI.format(root=root), "plan", str(scene), "--json", str(out),
                             "-q"], cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while True:
        pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() - t0 > timeout:
            proc.kill()
            proc.wait()
            return {"error": f"timed out after {timeout:.0f} s"}
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        return {"error": f"exit {os.waitstatus_to_exitcode(status)}"}
    size = out.stat().st_size if out.exists() else None
    return {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_mib": ru.ru_maxrss / 1024.0,
            "json_mib": size / 2**20 if size else None}


def _scene_file(tmp: Path, name: str, scene: dict[str, Any]) -> str:
    """A generated scene written as a scene file (both trees read it the same way)."""
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(scene))
    return str(path)


def _jobs(quick: bool, tmp: Path) -> list[dict[str, Any]]:
    scenes = ROOT / "data" / "scenes"
    shared = sorted(str(p) for p in scenes.glob("*.yaml") if p.with_suffix(".ref.json").exists())
    dense = sorted(str(p) for p in (scenes / "dense").glob("*.yaml"))
    jobs: list[dict[str, Any]] = [
        {"name": "exact: shared scenes", "what": "exact", "scenes": shared},
        {"name": "exact: dense scenes", "what": "exact", "scenes": dense[:2] if quick else dense},
        {"name": "warm legs", "what": "warm",
         "scenes": [str(scenes / "dense_shelves.yaml"), str(scenes / "dense_rocks.yaml")]},
        {"name": "two goals", "what": "two_goals", "scene": str(scenes / "dense_shelves.yaml"),
         "repeats": 3 if quick else 9},
        {"name": "50 goals x 50 shelves, all pairs", "what": "plan",
         "scene": _scene_file(tmp, "s50x50", generate_scene(50, 50, "shelf", seed=1))},
        {"name": "5 goals x 500 boxes, the plan", "what": "plan",
         "scene": _scene_file(tmp, "s5x500", generate_scene(5, 500, "shelf", seed=1))},
        {"name": "a bent leg among 2000 boxes", "what": "big_leg", "legs": 3 if quick else 6,
         "scene": _scene_file(tmp, "s12x2000", generate_scene(12, 2000, "shelf", seed=1))},
    ]
    return jobs


def run(before: str = BEFORE, repeats: int = 3, quick: bool = False) -> dict[str, Any]:
    """Every job before and after, alternating; then the 3000-goal CLI run."""
    stamp = machine_stamp()
    rows = []
    with tempfile.TemporaryDirectory(prefix="pcbench_dense_") as tmp:
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", before], capture_output=True, check=True)
        old = Path(tmp, "before")
        old.mkdir()
        subprocess.run(["tar", "-x", "-C", str(old)], input=arch.stdout, check=True)
        trees = (("before", str(old)), ("after", str(ROOT)))
        for job in _jobs(quick, Path(tmp)):
            got: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
            reps = 1 if job["what"] in ("exact", "warm", "two_goals") else repeats
            for k in range(reps):
                for which, root in trees:
                    log(f"dense: {job['name']}: {which} {k + 1}/{reps}")
                    got[which].append(run_child_script(_CHILD, root, job, 3600))
            rows.append({"name": job["name"], "what": job["what"], **got})
        n = 500 if quick else 3000
        scene = Path(tmp, f"goals{n}.yaml")
        scene.write_text(yaml.safe_dump(generate_scene(n, 100, "shelf", seed=3)))
        many: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
        for k in range(1 if quick else 2):
            for which, root in trees:
                log(f"dense: {n} goals CLI: {which} {k + 1}")
                many[which].append(_cli_run(root, scene, Path(tmp, f"{which}.json"), 1800))
                Path(tmp, f"{which}.json").unlink(missing_ok=True)
        rows.append({"name": f"`pathcoord plan --json`, {n} goals x 100 shelves", "what": "cli", **many})
    return {"stamp": stamp, "before_commit": before, "repeats": repeats, "rows": rows,
            "load": os.getloadavg()}


def _cell(what: str, rs: list[dict[str, Any]]) -> str:
    """One side's figures of one job (medians over the repeats)."""
    bad = [r for r in rs if "error" in r]
    if bad or not rs:
        return f"error: {bad[0]['error'][:80]}" if bad else "-"
    r0 = rs[0]
    if what == "exact":
        legs = sum(v["pairs"] for v in r0.values() if isinstance(v, dict))
        over = sum(v["over"] for v in r0.values() if isinstance(v, dict))
        short = sum(v["shorter"] for v in r0.values() if isinstance(v, dict))
        worst = max(v["worst"] for v in r0.values() if isinstance(v, dict))
        cpu = sum(v["cpu_s"] for v in r0.values() if isinstance(v, dict))
        return f"{over} of {legs} legs > 0.1 % over (worst x{worst:.5f}); {short} shorter; {cpu:.1f} s CPU"
    if what == "warm":
        return "; ".join(f"{k.split('.')[0]}: {v['median_ms']:.1f} ms median ({v['legs']} legs, max "
                         f"{v['max_ms']:.0f})" for k, v in r0.items() if isinstance(v, dict))
    if what == "two_goals":
        return f"{r0['pairwise_ms']:.1f} ms"
    if what == "plan":
        return (f"{median(r['wall_s'] for r in rs):.2f} s wall, {median(r['cpu_s'] for r in rs):.2f} s CPU, "
                f"{median(r['peak_mib'] for r in rs):.0f} MiB")
    if what == "big_leg":
        warm = [r["warm_ms"] for r in rs if r.get("warm_ms") is not None]
        cold = median(r["cold_s"] for r in rs)
        return (f"prepare {median(r['prepare_s'] for r in rs):.2f} s, first leg {cold:.2f} s"
                + (f", warm {median(warm):.0f} ms" if warm else ""))
    if what == "cli":
        js = [r["json_mib"] for r in rs if r.get("json_mib")]
        return (f"{median(r['wall_s'] for r in rs):.1f} s, peak {median(r['peak_mib'] for r in rs):.0f} MiB"
                + (f", JSON {median(js):.0f} MiB" if js else ""))
    return str(r0)[:80]


def render(data: dict[str, Any]) -> str:
    """The markdown section of one run."""
    out = ["## Exact in dense clutter, fast in big scenes (issue 21)", "", stamp_line(data["stamp"]), "",
           f"Before = commit `{data['before_commit']}`, after = this tree; each measurement in a fresh process, "
           f"before and after alternating (load at the end {data['load'][0]:.1f}). CPU per leg where noted; "
           f"medians of {data['repeats']} repeats for the timed plans.", ""]
    rows = [[r["name"], _cell(r["what"], r["before"]), _cell(r["what"], r["after"])] for r in data["rows"]]
    out += [md_table(["measurement", "before", "after"], rows), ""]
    for r in data["rows"]:
        if r["what"] == "exact" and r["after"] and "error" not in r["after"][0]:
            per = [[k, v["pairs"], v["over"], f"x{v['worst']:.5f}", v["shorter"], f"x{v['best']:.5f}"]
                   for k, v in sorted(r["after"][0].items()) if isinstance(v, dict)]
            out += [f"{r['name']}, after, per scene:", "",
                    md_table(["scene", "legs", "> 0.1 % over", "worst", "shorter than best known", "best"], per), ""]
    out += ["The best known lengths of data/scenes/ were computed with seams passable (a path may run in the "
            "contact face between two touching obstacles); the product blocks seams by default. On gate.yaml the "
            "lid lies on the two pillars, and its legs over the best known are exactly those whose reference path "
            "runs in such a contact face (test/test_pairwise.py, `test_gate_seams_blocked_lengthen_exactly_the_"
            "seam_pairs`: 2-5 and 5-8); with seams passable every gate leg is within its reference (the pairwise "
            "section).", ""]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--before", default=BEFORE)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    data = run(args.before, 1 if args.quick else args.repeats, args.quick)
    save_json("dense", data)
    print(render(data))


if __name__ == "__main__":
    main()

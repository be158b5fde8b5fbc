"""Hand-run benchmark of the layout move (issue 18): the same answers and the same speed.

    .venv/bin/python bench/layout.py [--before REV] [--repeats N]

The core was moved into rooms (docs/ARCHITECTURE.md) with a termination object, typed
configs and the plan as named stages: behaviour must not change. **Before** (commit
``--before``, default :data:`BEFORE`, the last commit with the flat core, extracted with
``git archive``; its children import the new module names through
``bench.common.LAYOUT_SHIM``) and **after** (this tree), each measurement in a fresh
process, alternating, ``--repeats`` times:

- every ``data/scenes/*.yaml`` planned with all pairs (``planning.pairs: all``): the
  length matrix's bits (sha256), the tour's order and length must be equal;
- CPU time of three plans on generated scenes (50 goals x 50 shelves all pairs, 200 x 50
  lazy, 20 goals x 100 rocks all pairs, one worker), kernels loaded before the timed call.

It also records the layout itself (``python -m pathcoord_ros.layout``: rooms, import
arrows, cycles, the longest functions). Results: bench/results/layout.json.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path
from statistics import median
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import ROOT, log, machine_stamp, md_table, run_child_script, save_json, stamp_line  # noqa: E402

#: The last commit of main with the flat core (before issue 18's rooms).
BEFORE = "93a1b64"

_CHILD = r"""
import glob, hashlib, json, os, sys, time
sys.path.insert(0, {root!r})
import numpy as np
from bench.scenegen import generate_scene
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.coordinator.warmup import load_kernels
from pathcoord_ros.core.world.scene import load_scene, scene_from_dict
job = json.loads(sys.argv[1])
load_kernels()
out = {{}}
if job["what"] == "scenes":
    for f in sorted(glob.glob(os.path.join({root!r}, "data", "scenes", "*.yaml"))):
        r = plan(load_scene(f), Params({{"planning.pairs": "all", "planning.workers": 1}}))
        out[os.path.basename(f)] = {{"sha": hashlib.sha256(np.ascontiguousarray(r.pair_lengths).tobytes()).hexdigest(),
                                    "order": [int(x) for x in r.order], "length": float(r.tour_length)}}
else:
    sc = scene_from_dict(generate_scene(job["goals"], job["obstacles"], job["kind"], seed=job["seed"]))
    w0, c0 = time.perf_counter(), time.process_time()
    r = plan(sc, Params({{"planning.pairs": job["pairs"], "planning.workers": 1}}))
    out = {{"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0, "length": float(r.tour_length)}}
print("RESULT" + json.dumps(out))
"""

JOBS = [
    {"name": "50 goals x 50 shelves, all pairs", "what": "plan", "goals": 50, "obstacles": 50, "kind": "shelf",
     "seed": 1, "pairs": "all"},
    {"name": "200 goals x 50 shelves, lazy", "what": "plan", "goals": 200, "obstacles": 50, "kind": "shelf",
     "seed": 2, "pairs": "lazy"},
    {"name": "20 goals x 100 rocks, all pairs", "what": "plan", "goals": 20, "obstacles": 100, "kind": "rock",
     "seed": 1, "pairs": "all"},
]


def _layout_report() -> str:
    p = subprocess.run([sys.executable, "-m", "pathcoord_ros.layout"], cwd=str(ROOT), capture_output=True, text=True)
    return p.stdout


def run(before: str = BEFORE, repeats: int = 3) -> dict[str, Any]:
    """The scenes once per tree, then every plan job, before and after alternating."""
    stamp = machine_stamp()
    rows = []
    with tempfile.TemporaryDirectory(prefix="pcbench_layout_") as tmp:
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", before], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        scenes = {}
        for which, root in (("before", tmp), ("after", str(ROOT))):
            log(f"layout: every shared scene, all pairs: {which}")
            scenes[which] = run_child_script(_CHILD, root, {"what": "scenes"}, 3600)
        for job in JOBS:
            got: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
            for k in range(repeats):
                for which, root in (("before", tmp), ("after", str(ROOT))):
                    log(f"layout: {job['name']}: {which} {k + 1}/{repeats}")
                    got[which].append(run_child_script(_CHILD, root, job, 1800))
            rows.append({"job": job, **got})
    return {"stamp": stamp, "before_commit": before, "repeats": repeats, "scenes": scenes, "rows": rows,
            "layout": _layout_report()}


def render(data: dict[str, Any]) -> str:
    """The markdown section of one run."""
    out = ["## The layout move: the same answers, the same speed (issue 18)", "", stamp_line(data["stamp"]), "",
           f"Before = commit `{data['before_commit']}` (the flat core), after = this tree; each measurement in a "
           f"fresh process, alternating, {data['repeats']} repeats.", ""]
    sb, sa = data["scenes"].get("before", {}), data["scenes"].get("after", {})
    rows = []
    for name in sorted(set(sb) | set(sa)):
        b, a = sb.get(name), sa.get(name)
        if not isinstance(b, dict) or not isinstance(a, dict):
            rows.append([name, "error", str(b)[:60], str(a)[:60]])
            continue
        rows.append([name, "yes" if a["sha"] == b["sha"] else "**no**",
                     "yes" if a["order"] == b["order"] else "**no**",
                     f"{a['length']:.9f}" + ("" if a["length"] == b["length"] else f" (before {b['length']:.9f})")])
    out += ["Every shared scene planned with all pairs:", "",
            md_table(["scene", "length matrix bit-identical", "same order", "tour length"], rows), ""]
    rows = []
    for r in data["rows"]:
        cells = [r["job"]["name"]]
        for which in ("before", "after"):
            cpu = [x["cpu_s"] for x in r[which] if "cpu_s" in x]
            cells.append(f"{median(cpu):.2f} s [{min(cpu):.2f}-{max(cpu):.2f}]" if cpu
                         else next((x["error"] for x in r[which] if "error" in x), "-"))
        lens = {x.get("length") for w in ("before", "after") for x in r[w]} - {None}
        bm = [x["cpu_s"] for x in r["before"] if "cpu_s" in x]
        am = [x["cpu_s"] for x in r["after"] if "cpu_s" in x]
        cells.append(f"{median(am) / median(bm):.2f}" if am and bm else "-")
        cells.append("same" if len(lens) == 1 else "differ")
        rows.append(cells)
    out += ["CPU time of the whole plan (median [min-max]), kernels loaded before it:", "",
            md_table(["plan", "before", "after", "after / before", "tour length"], rows), "",
            "The layout (`python -m pathcoord_ros.layout`):", "", "```", data["layout"].rstrip(), "```", ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", default=BEFORE, help="commit to compare against")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    data = run(args.before, args.repeats)
    save_json("layout.json", data)
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

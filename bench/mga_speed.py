"""Hand-run side-by-side benchmark of the batched MGA (issue 9's last figures): all pairs in <= 3 s.

    .venv/bin/python bench/mga_speed.py [--before REV] [--repeats N]

``leg.all_pairs`` (default ``Params()``) on ``generate_scene(50, 50, "shelf", seed=1)``
and ``generate_scene(20, 100, "rock", seed=1)``, each measurement in a fresh process (as
bench/legs.py measures it: scene loaded, then the timed call, which includes building the
seeding graph), **before** (commit ``--before``, default :data:`BEFORE`, extracted with
``git archive``) and **after** (this tree) alternating, ``--repeats`` times each. Reported:
minimum and median wall time, CPU time, the sum of all leg lengths and whether the length
matrices agree bit for bit. And the single leg warm (``planner.plan_single_path`` on a
prepared obstacle set, median over the blocked pairs of the shelves scene).

Results: bench/results/mga_speed.json and the markdown printed (and pasted into a report).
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
from bench.legs import JOBS as LEG_JOBS  # noqa: E402

#: main before the batched MGA (the branch point of `mgafast`).
BEFORE = "bfc7c82"

_CHILD = r"""
import hashlib, json, sys, time
sys.path.insert(0, {root!r})
import numpy as np
from bench.scenegen import generate_scene
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.world.scene import scene_from_dict
job = json.loads(sys.argv[1])
sc = scene_from_dict(generate_scene(job["goals"], job["obstacles"], job["kind"], seed=1))
out = {{}}
if job["what"] == "all_pairs":
    from pathcoord_ros.core.legs.leg import all_pairs
    world = sc.world()
    w0, c0 = time.perf_counter(), time.process_time()
    res = all_pairs(world, sc.goals, Params())
    out["wall_s"], out["cpu_s"] = time.perf_counter() - w0, time.process_time() - c0
    iu = np.triu_indices(len(res.lengths), 1)
    out["total_length"] = float(np.sum(res.lengths[iu]))
    out["lengths_sha"] = hashlib.sha256(np.ascontiguousarray(res.lengths).tobytes()).hexdigest()[:16]
else:
    from pathcoord_ros.core.coordinator.planner import plan_single_path
    G = np.asarray(sc.goals, float)
    world = sc.world()
    pairs = [(i, j) for i in range(len(G)) for j in range(i + 1, len(G))]
    blocked = [pr for pr, b in zip(pairs, world.segments_blocked(G[[i for i, _ in pairs]], G[[j for _, j in pairs]]))
               if b][:job["legs"]]
    prm = Params()
    for i, j in blocked[:3]:
        plan_single_path(sc.obstacles, G[i], G[j], prm)          # warm: the prepared scene's graph
    ts = []
    for i, j in blocked:
        t0 = time.perf_counter()
        plan_single_path(sc.obstacles, G[i], G[j], prm)
        ts.append(time.perf_counter() - t0)
    out["median_ms"] = 1e3 * float(np.median(ts))
    out["legs"] = len(ts)
print("RESULT" + json.dumps(out))
"""


def child(root: str, job: dict[str, Any], timeout: float = 900) -> dict[str, Any]:
    """One measurement in a fresh interpreter importing the package from ``root``."""
    return run_child_script(_CHILD, root, job, timeout)


JOBS = [
    *(j for j in LEG_JOBS if j["what"] == "all_pairs"),      # the two scenes of bench/legs.py
    {"name": "single leg warm, 50 x 50 shelves", "what": "single", "goals": 50, "obstacles": 50, "kind": "shelf",
     "legs": 60},
]


def run(before: str = BEFORE, repeats: int = 3) -> dict[str, Any]:
    """Every job, before and after alternating, ``repeats`` times."""
    stamp = machine_stamp()
    rows = []
    with tempfile.TemporaryDirectory(prefix="pcbench_mga_") as tmp:
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", before], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        for job in JOBS:                    # compile the old tree's kernels once (a small scene each)
            child(tmp, {**job, "goals": 10, "obstacles": 12, "legs": 5})
        for job in JOBS:
            got: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
            for k in range(repeats):
                for which, root in (("before", tmp), ("after", str(ROOT))):
                    log(f"mga_speed: {job['name']}: {which} {k + 1}/{repeats}")
                    got[which].append(child(root, job))
            rows.append({"job": job, **got})
    return {"stamp": stamp, "before_commit": before, "repeats": repeats, "rows": rows}


def _summary(runs: list[dict[str, Any]], key: str) -> tuple[float, float] | None:
    vals = [r[key] for r in runs if key in r]
    return (min(vals), median(vals)) if vals else None


def render(data: dict[str, Any]) -> str:
    """The markdown table of one run."""
    out = ["## The batched MGA: all pairs side by side (issue 9)", "", stamp_line(data["stamp"]), "",
           f"Before = commit `{data['before_commit']}`, after = this tree, each measurement in a fresh process, "
           f"alternating, {data['repeats']} repeats: "
           "minimum / median wall time, median CPU time, sum of all leg lengths; `same` = the length matrices "
           "agree bit for bit with before.", ""]
    rows = []
    for r in data["rows"]:
        job = r["job"]
        key = "wall_s" if job["what"] == "all_pairs" else "median_ms"
        unit = "s" if key == "wall_s" else "ms"
        cells = [job["name"]]
        for which in ("before", "after"):
            s = _summary(r[which], key)
            if s is None:
                cells.append(next((x["error"] for x in r[which] if "error" in x), "-"))
                continue
            cpu = _summary(r[which], "cpu_s")
            cells.append(f"{s[0]:.2f} / {s[1]:.2f} {unit}" + (f" (CPU {cpu[1]:.2f} s)" if cpu else ""))
        if job["what"] == "all_pairs":
            shas = {x.get("lengths_sha") for w in ("before", "after") for x in r[w]}
            tot = next((x["total_length"] for x in r["after"] if "total_length" in x), float("nan"))
            cells += [f"{tot:.6f}", "same" if len(shas - {None}) == 1 else "differ"]
        else:
            cells += ["-", "-"]
        rows.append(cells)
    out.append(md_table(["job", "before", "after", "sum of legs", "lengths"], rows))
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", default=BEFORE, help="commit to compare against")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    data = run(args.before, args.repeats)
    save_json("mga_speed.json", data)
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The node's memory over a soak, side by side: an earlier checkout's node against this tree's.

Runs bench/soak.py's cycles (this tree's client, the same seed and background traffic)
against the node of ``--before-root`` (a checkout of the earlier commit with its own
``.venv``, e.g. ``git worktree add ../before <commit>`` and its ``scripts/venv.sh``) and
against this tree's node, alternated (before, after, before, ...), each node as its own
process on its own domain. ``--together`` runs each before/after pair at once instead, so
that both see the same machine load (the growth per cycle of a leak driven by the
background traffic depends on how long a cycle takes).

Reported per run: VmRSS after start-up, after 100 cycles and at the end, the growth after
the first 100 cycles (VmRSS and RssAnon, means of 10 cycles), the growth of every further
100 cycles, and the outcomes. Raw per-cycle values are kept in the JSON.

    .venv/bin/python bench/soak_memory.py --before-root ../before [--cycles 1000] [--repeats 1] [--together]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.soak import NodeCommand, machine, run  # noqa: E402


def git_commit(root: Path) -> str:
    p = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return p.stdout.strip() or "?"


def one(label: str, root: Path | None, domain: int, a: argparse.Namespace) -> dict[str, Any]:
    t0 = time.monotonic()
    r = run(a.cycles, a.seed, domain, a.budget, a.timeout, a.start_hz, a.obstacles_hz, node=NodeCommand(root=root))
    keep = {k: r.get(k) for k in ("cycles", "outcomes", "stale_retries", "requests_lost", "node_alive_at_end",
                                  "rss_start_mib", "rss_growth_after_100_mib", "rss_anon_growth_after_100_mib",
                                  "rss_growth_per_100_mib", "rss_kib_per_cycle", "rssanon_kib_per_cycle",
                                  "cycle_time_s", "planning_time_s", "published_beside")}
    rss = r["rss_kib_per_cycle"]
    keep.update(label=label, commit=git_commit(root or ROOT), wall_s=round(time.monotonic() - t0, 1),
                rss_after_100_mib=round(rss[min(99, len(rss) - 1)] / 1024, 1), rss_end_mib=round(rss[-1] / 1024, 1),
                load_before=os.getloadavg()[0])
    print(f"{label}: growth after 100 cycles {keep['rss_growth_after_100_mib']} MiB "
          f"(per 100: {keep['rss_growth_per_100_mib']})", flush=True)
    return keep


def markdown(res: dict[str, Any]) -> str:
    m = res["machine"]
    out = ["# The node's memory over the soak, before / after (bench/soak_memory.py)", "",
           f"Machine: {m['cpu']}, {m['cores']} cores; {m['system']}; date {m['date']}; "
           f"{res['cycles']} cycles each, {'pairs run at once' if res['together'] else 'runs alternated'}.", "",
           "| run | commit | VmRSS start / after 100 / end [MiB] | growth after 100 cycles, VmRSS / RssAnon [MiB] "
           "| growth per further 100 cycles [MiB] | median cycle [s] | outcomes |", "|---|---|---|---|---|---|---|"]
    for r in res["runs"]:
        per = ", ".join(f"{v:+.1f}" for v in r.get("rss_growth_per_100_mib") or [])
        out.append(f"| {r['label']} | `{r['commit']}` | {r['rss_start_mib']:.0f} / {r['rss_after_100_mib']:.0f} / "
                   f"{r['rss_end_mib']:.0f} | {r.get('rss_growth_after_100_mib', float('nan')):+.1f} / "
                   f"{r.get('rss_anon_growth_after_100_mib', float('nan')):+.1f} | {per} | "
                   f"{r['cycle_time_s']['median']:.2f} | "
                   + ", ".join(f"{k}: {v}" for k, v in sorted(r["outcomes"].items())) + " |")
    if res.get("diagnosis"):
        out += ["", res["diagnosis"]]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before-root", required=True, help="checkout of the earlier commit, with its .venv")
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--together", action="store_true", help="run each before/after pair at once")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "58")),
                    help="ROS domain of the before run (the after run takes the next one)")
    ap.add_argument("--budget", type=float, default=30.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--start-hz", type=float, default=30.0)
    ap.add_argument("--obstacles-hz", type=float, default=5.0)
    ap.add_argument("--diagnosis", default="", help="a paragraph kept with the result (what was found where)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "soak_memory.json"))
    a = ap.parse_args(argv)
    before = Path(a.before_root).resolve()
    runs: list[dict[str, Any]] = []
    for _ in range(a.repeats):
        if a.together:
            pair: dict[str, dict[str, Any]] = {}
            ts = [threading.Thread(target=lambda lb=lb, rt=rt, d=d, p=pair: p.__setitem__(lb, one(lb, rt, d, a)))
                  for lb, rt, d in (("before", before, a.domain), ("after", None, a.domain + 1))]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
            runs += [pair[k] for k in ("before", "after") if k in pair]
        else:
            runs.append(one("before", before, a.domain, a))
            runs.append(one("after", None, a.domain + 1, a))
    res = {"cycles": a.cycles, "together": a.together, "machine": machine(), "runs": runs, "diagnosis": a.diagnosis}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    md = markdown(res)
    out.with_suffix(".md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

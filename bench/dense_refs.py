"""Hand-run: the dense clutter scenes of data/scenes/dense/ and their best-known leg lengths.

    .venv/bin/python bench/dense_refs.py [--scenes] [--dense] [--ompl BUDGET] [--only NAME]

* ``--scenes`` writes the scenes: five of shelves and five of rocks
  (:func:`bench.scenegen.generate_dense_scene`, seeds :data:`SEEDS`; other seeds than
  data/scenes/dense_*.yaml), 13 goals each, as ``data/scenes/dense/<name>.yaml``;
* ``--dense`` plans every pair of every scene with a much denser planner than the default
  (:data:`DENSE_RUNS`: 10 and 16 interior samples on every edge, no minimum spacing, a
  60 x 40 MGA), each configuration in a fresh process, and keeps per pair the shortest
  collision-free path over the runs;
* ``--ompl BUDGET`` runs OMPL's BIT* and InformedRRT* (exact motion checker, the project's
  segment test; ``BUDGET`` seconds each, one seed) on every blocked pair, as an
  independent reference (a path OMPL finds shorter than the dense runs replaces theirs);
* every step rewrites ``data/scenes/dense/<name>.ref.json``: ``pair_lengths`` (the best
  known, ``null`` on the diagonal never), ``paths``, and per source its lengths
  (``dense_runs``, ``ompl``) and what it was run with.

The references were computed with seams passable (``World(block_seams=False)``), as
data/scenes/*.ref.json (random boxes do not touch face to face). The product's tests read
them (test/test_dense.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import ROOT, log, run_isolated  # noqa: E402

DENSE = ROOT / "data" / "scenes" / "dense"
#: generator seeds (data/scenes/dense_shelves.yaml and dense_rocks.yaml came from another generator)
SEEDS = {"shelf": [11, 12, 13, 14, 15], "rock": [21, 22, 23, 24, 25]}
#: the much denser planner runs behind the best-known lengths
DENSE_RUNS: dict[str, dict[str, Any]] = {
    "k10": {"vgraph.samples_per_edge": 10, "vgraph.min_spacing": 0.0, "vgraph.max_nodes": 100000,
            "mga.population": 60, "mga.generations": 40, "vgraph.via_paths": 200, "vgraph.via_slack": 0.2,
            "planning.time_budget": 0},
    "k16": {"vgraph.samples_per_edge": 16, "vgraph.min_spacing": 0.0, "vgraph.max_nodes": 100000,
            "mga.population": 60, "mga.generations": 40, "vgraph.via_paths": 200, "vgraph.via_slack": 0.2,
            "planning.time_budget": 0},
}


def scene_names() -> list[str]:
    """The names of the dense scenes, shelves first."""
    return [f"dense_{'shelves' if k == 'shelf' else 'rocks'}_s{s}" for k in ("shelf", "rock") for s in SEEDS[k]]


def write_scenes() -> list[Path]:
    """Generate the scenes into data/scenes/dense/."""
    import yaml

    from bench.scenegen import generate_dense_scene

    DENSE.mkdir(parents=True, exist_ok=True)
    out = []
    for kind in ("shelf", "rock"):
        for s in SEEDS[kind]:
            name = f"dense_{'shelves' if kind == 'shelf' else 'rocks'}_s{s}"
            d = generate_dense_scene(kind, s)
            head = (f"# bench.scenegen.generate_dense_scene({kind!r}, seed={s}): dense clutter, 13 goals;\n"
                    f"# best-known leg lengths in {name}.ref.json (bench/dense_refs.py)\n")
            p = DENSE / f"{name}.yaml"
            p.write_text(head + yaml.safe_dump(d, sort_keys=False, default_flow_style=None))
            out.append(p)
    return out


def dense_run(scene_path: str, values: dict[str, Any]) -> dict[str, Any]:
    """All pairs of one scene with the parameters ``values`` (child process)."""
    from pathcoord_ros.core.pairwise import all_pairs
    from pathcoord_ros.core.params import Params
    from pathcoord_ros.core.scene import load_scene

    from pathcoord_ros.core.world import World

    sc = load_scene(scene_path)
    world = World([o.grown(sc.robot_radius) for o in sc.obstacles], block_seams=False)
    goals = np.asarray(sc.goals, float)
    t0 = time.process_time()
    res = all_pairs(world, goals, Params(values))
    n = len(goals)
    paths = {}
    for i in range(n):
        for j in range(i + 1, n):
            pts = res.paths[(i, j)]
            assert not world.segments_blocked(pts[:-1], pts[1:]).any(), (scene_path, i, j)
            paths[f"{i}-{j}"] = np.asarray(pts).tolist()
    return {"lengths": res.lengths.tolist(), "paths": paths, "cpu_s": time.process_time() - t0}


def ompl_run(scene_path: str, pairs: list[list[int]], budget: float, seed: int = 0) -> list[dict[str, Any]]:
    """BIT* and InformedRRT* with the exact motion checker on ``pairs`` (child process)."""
    from bench.vs_ompl import ompl_runs

    return ompl_runs(scene_path, pairs, seed, "exact", [budget])


def _path_length(pts: list[list[float]]) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(pts, float), axis=0), axis=1).sum())


def _load_ref(name: str) -> dict[str, Any]:
    p = DENSE / f"{name}.ref.json"
    return json.loads(p.read_text()) if p.exists() else {"scene": f"{name}.yaml"}


def _merge(ref: dict[str, Any], new: list[tuple[str, str, list]]) -> None:
    """``pair_lengths`` / ``paths`` / ``best_source``: per pair the shortest of the paths
    kept so far and the ``new`` candidates ``(source, "i-j", points)``."""
    n = int(ref["n"])
    best = np.full((n, n), np.inf)
    np.fill_diagonal(best, 0.0)
    paths: dict[str, Any] = dict(ref.get("paths", {}))
    source: dict[str, str] = dict(ref.get("best_source", {}))
    for key, pts in paths.items():
        i, j = (int(x) for x in key.split("-"))
        best[i, j] = best[j, i] = _path_length(pts)
    for tag, key, pts in new:
        i, j = (int(x) for x in key.split("-"))
        ln = _path_length(pts)
        if ln < best[i, j] * (1 - 1e-12):
            best[i, j] = best[j, i] = ln
            paths[key] = pts
            source[key] = tag
    order = sorted(paths, key=lambda k: tuple(int(x) for x in k.split("-")))
    ref["pair_lengths"] = [[float(x) if np.isfinite(x) else None for x in row] for row in best]
    ref["paths"] = {k: paths[k] for k in order}
    ref["best_source"] = {k: source[k] for k in order}


def _save_ref(name: str, ref: dict[str, Any]) -> None:
    (DENSE / f"{name}.ref.json").write_text(json.dumps(ref, separators=(",", ":")) + "\n")


def run_dense(names: list[str]) -> None:
    """The dense planner runs of every scene (fresh process per scene and configuration)."""
    for name in names:
        ref = _load_ref(name)
        ref.setdefault("dense_runs", {})
        for tag, values in DENSE_RUNS.items():
            log(f"dense_refs: {name}: dense run {tag}")
            r = run_isolated("bench.dense_refs:dense_run", {"scene_path": str(DENSE / f"{name}.yaml"),
                                                             "values": values}, timeout=7200)
            if not r["ok"]:
                raise RuntimeError(f"{name} {tag}: {r['stderr_tail']}")
            res = r["result"]
            ref["n"] = len(res["lengths"])
            ref["dense_runs"][tag] = {"params": values, "lengths": res["lengths"], "cpu_s": res["cpu_s"]}
            _merge(ref, [(tag, k, v) for k, v in res["paths"].items()])
        _save_ref(name, ref)


def run_ompl(names: list[str], budget: float) -> None:
    """OMPL on every blocked pair of every scene (one process per scene)."""
    from bench.vs_ompl import blocked_pairs

    for name in names:
        path = str(DENSE / f"{name}.yaml")
        pairs = blocked_pairs(path, 10**6)
        log(f"dense_refs: {name}: OMPL on {len(pairs)} blocked pairs, {budget:g} s each x 2 planners")
        r = run_isolated("bench.dense_refs:ompl_run", {"scene_path": path, "pairs": pairs, "budget": budget},
                         timeout=120 + 3 * len(pairs) * budget)
        if not r["ok"]:
            raise RuntimeError(f"{name} OMPL: {r['stderr_tail']}")
        ref = _load_ref(name)
        runs = r["result"]
        ref["ompl"] = {"budget_s": budget, "planners": ["InformedRRTstar", "BITstar"], "checker": "exact",
                       "seed": 0, "runs": [{k: v for k, v in rec.items() if k != "points"} for rec in runs]}
        _merge(ref, [(f"ompl:{rec['planner']}", f"{rec['pair'][0]}-{rec['pair'][1]}", rec["points"])
                     for rec in runs if rec.get("solved") and not rec.get("cuts") and rec.get("endpoints_ok")])
        _save_ref(name, ref)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", action="store_true", help="(re)write the scene files")
    ap.add_argument("--dense", action="store_true", help="the dense planner runs")
    ap.add_argument("--ompl", type=float, default=None, metavar="BUDGET", help="OMPL with BUDGET seconds per run")
    ap.add_argument("--only", action="append", default=None, help="only this scene (repeatable)")
    args = ap.parse_args(argv)
    if args.scenes:
        for p in write_scenes():
            log(f"dense_refs: wrote {p.relative_to(ROOT)}")
    names = args.only or scene_names()
    if args.dense:
        run_dense(names)
    if args.ompl:
        run_ompl(names, args.ompl)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

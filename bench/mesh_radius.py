"""Hand-run benchmark: the robot radius on meshes (issue 19, items 3 and the OMPL check).

    .venv/bin/python bench/mesh_radius.py [--quick] [--growth-only | --ompl-only] [--budget 10]

* **growth** (section ``mesh_growth``): how close the legs come to the TRUE configuration
  space (each piece's Minkowski sum with the robot's ball) and what it costs. Per scene, in
  a fresh process each, all pairs of legs three ways: the grown pieces as searched
  (74 facets a box; 0.86 % of r along edges, up to 8.5 % at corners) without the exact
  tightening (``pairwise.exact_clearance: false``); the same search with the tightening
  (the product); and pieces grown within ~1 % EVERYWHERE (tangent planes in 300 spread
  directions besides the edge bevels: 306 facets a box), untightened. Reported: CPU time
  of all pairs, how far each bend's contact is from the true sum (the worst ``clearance /
  r`` of what holds a bend), and the legs' lengths against the fine growth's. Scenes: the
  building floor of data/scenes/meshes at r 0.4 (walls, doors: edges matter) and six boxes
  of 0.05-0.6 m at r 0.35 (small pieces: corners matter).
* **OMPL** (section ``mesh_ompl``): every bent leg of the building floor at robot radius
  0.3, 0.4 and 0.48 m (doors of 1 m), the project's all-pairs legs against OMPL 2.0.1's
  InformedRRT* and BIT*, ``--budget`` (10) s per leg and planner, whose motion check is
  EXACT on the ORIGINAL mesh: fcl's distance from the segment to the building's triangles
  >= the radius (the verifier's ``MeshCheck``), inside the building's bounding box; the
  solution simplified as a user would. Per leg the better of the two planners is the
  reference; the verdict is the project's length against it (within 1 % or shorter).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import (  # noqa: E402
    ROOT,
    load_json,
    log,
    machine_stamp,
    md_table,
    ompl_length_problem,
    run_isolated,
    save_json,
    stamp_line,
)

BUILDING = ROOT / "data" / "scenes" / "meshes" / "building.yaml"
VARIANTS = ("searched", "tightened", "fine")
OMPL_RADII = (0.3, 0.4, 0.48)
OMPL_PLANNERS = ("InformedRRTstar", "BITstar")
FINE_DIRECTIONS = 300


def _boxes() -> tuple[list[Any], np.ndarray, float]:
    """Six boxes of 0.05-0.6 m and eight points 1.8 r clear of them (seeded)."""
    from pathcoord_ros.core.world.geometry import ConvexPolyhedron

    rng = np.random.default_rng(1)
    obs = []
    for k in range(6):
        c = rng.uniform([0, 0, 0], [4, 4, 2])
        s = rng.uniform(0.05, 0.6, 3)
        obs.append(ConvexPolyhedron.box(c - s / 2, c + s / 2, f"b{k}"))
    r = 0.35
    pts: list[np.ndarray] = []
    while len(pts) < 8:
        x = rng.uniform([-0.5, -0.5, -0.5], [4.5, 4.5, 2.5])
        gap = min(float(np.max(np.abs(x - (o.bounds[0] + o.bounds[1]) / 2) - (o.bounds[1] - o.bounds[0]) / 2))
                  for o in obs)
        if gap > 1.8 * r:
            pts.append(x)
    return obs, np.array(pts), r


def _scene(name: str, cache: str) -> tuple[list[Any], np.ndarray, float]:
    if name == "boxes":
        return _boxes()
    from pathcoord_ros.core.world.scene import load_scene

    sc = load_scene(BUILDING, options={"mesh.cache_dir": cache})
    return list(sc.obstacles), np.asarray(sc.goals), float(sc.robot_radius)


def _finely_grown(o: Any, r: float) -> Any:
    from pathcoord_ros.core.world.geometry import ConvexPolyhedron, fibonacci_directions, growth_directions

    m = np.vstack([growth_directions(o.normals, o.edge_facets, np.zeros((0, 3))),
                   fibonacci_directions(FINE_DIRECTIONS)])
    return ConvexPolyhedron.from_halfspaces(m, o.support(m) + r, o.name, o.centroid)


def growth_child(scene: str, variant: str, cache: str) -> dict[str, Any]:
    """All pairs of one scene under one variant (module docstring), in this process."""
    import time

    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.warmup import load_kernels
    from pathcoord_ros.core.legs.leg import all_pairs
    from pathcoord_ros.core.world.clearance import ExactPieces
    from pathcoord_ros.core.world.world import World, grown_world

    load_kernels()
    obs, pts, r = _scene(scene, cache)
    c0, t0 = time.process_time(), time.perf_counter()
    world = World([_finely_grown(o, r) for o in obs]) if variant == "fine" else grown_world(obs, r)
    grow_cpu = time.process_time() - c0
    params = Params({"pairwise.exact_clearance": variant == "tightened"})
    c1 = time.process_time()
    res = all_pairs(world, pts, params)
    cpu, wall = time.process_time() - c1, time.perf_counter() - t0
    ex = ExactPieces(obs, r)
    held, least = [], np.inf
    for path in res.paths.values():
        c = ex.clearances(path)
        least = min(least, float(c.min()) / r)
        if len(path) > 2:
            held.append(float(np.minimum(c[:-1], c[1:]).max()) / r)
    times = sorted(p.time_s for p in res.info.values() if p.method != "straight")
    return {"scene": scene, "variant": variant, "radius": r, "pieces": len(obs),
            "facets": int(len(world.facet_normals)), "edges": int(len(world.edge_a)), "grow_cpu_s": grow_cpu,
            "all_pairs_cpu_s": cpu, "all_pairs_wall_s": wall, "bent": len(times),
            "leg_median_s": float(np.median(times)) if times else None,
            "worst_held": max(held) if held else None, "least_clearance": least,
            "lengths": np.asarray(res.lengths).tolist()}


def run_growth(quick: bool = False) -> dict[str, Any]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="pcbench_growth_") as cache:
        for scene in ("boxes",) if quick else ("boxes", "building"):
            for variant in VARIANTS:
                log(f"mesh_radius: growth, {scene}, {variant}")
                r = run_isolated("bench.mesh_radius:growth_child", {"scene": scene, "variant": variant,
                                                                      "cache": cache}, timeout=7200)
                row = r["result"] if r["ok"] else {"scene": scene, "variant": variant,
                                                   "error": r["stderr_tail"][-300:]}
                row["child_cpu_s"] = r.get("cpu_s")
                rows.append(row)
    return {"stamp": machine_stamp(), "quick": quick, "rows": rows}


def project_building(radius: float, cache: str) -> dict[str, Any]:
    """The project's legs of the building floor at ``radius`` (all pairs), checked."""
    import time

    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.verify import Verifier
    from pathcoord_ros.core.coordinator.warmup import load_kernels
    from pathcoord_ros.core.legs.leg import all_pairs
    from pathcoord_ros.core.world.scene import load_scene

    load_kernels()
    sc = load_scene(BUILDING, options={"mesh.cache_dir": cache})
    g = np.asarray(sc.goals)
    c0 = time.process_time()
    res = all_pairs(sc.world(radius), g, Params({"robot_radius": radius}))
    cpu = time.process_time() - c0
    ver = Verifier([], clearance=radius, meshes=sc.meshes)
    bad = ver.verify_paths(res.paths)
    bent = [[i, j] for (i, j), p in res.paths.items() if len(p) > 2]
    return {"radius": radius, "all_pairs_cpu_s": cpu, "violations": len(bad), "bent": bent,
            "lengths": np.asarray(res.lengths).tolist()}


def ompl_building(radius: float, planner: str, pairs: list[list[int]], seed: int, budget: float,
                  cache: str) -> list[dict[str, Any]]:
    """OMPL on the building's legs ``pairs`` at ``radius``: exact capsule motion check on
    the original mesh (module docstring), one process per radius and planner."""
    import time

    import ompl.util as ou

    ou.RNG.setSeed(int(seed) + 1)          # must precede every other OMPL object
    ou.setLogLevel(ou.LOG_NONE)
    from ompl import base as ob

    from pathcoord_ros.core.coordinator.verify import Verifier
    from pathcoord_ros.core.world.scene import load_scene

    sc = load_scene(BUILDING, options={"mesh.cache_dir": cache})
    ver = Verifier([], clearance=radius, meshes=sc.meshes)
    g = np.asarray(sc.goals)
    lo, hi = ver.meshes[0].bounds
    keep: list[Any] = []

    def valid(s: Any) -> bool:
        x = np.array([[s[0], s[1], s[2]]])
        return not bool(ver.segments_violate(x, x)[0])

    class CapsuleMotionValidator(ob.MotionValidator):
        def checkMotion(self, s1: Any, s2: Any) -> bool:  # noqa: N802 - OMPL's name
            p = np.array([[s1[0], s1[1], s1[2]]])
            q = np.array([[s2[0], s2[1], s2[2]]])
            return not bool(ver.segments_violate(p, q)[0])

    out = []
    for i, j in pairs:
        ss, objs = ompl_length_problem(lo, hi, g[i], g[j], valid, planner, CapsuleMotionValidator)
        keep += objs
        t0 = time.perf_counter()
        ss.solve(float(budget))
        rec: dict[str, Any] = {"pair": [i, j], "planner": planner, "radius": radius,
                               "solve_s": time.perf_counter() - t0, "solved": bool(ss.haveExactSolutionPath())}
        if rec["solved"]:
            ss.simplifySolution()
            path = ss.getSolutionPath()
            x = np.array([[path.getState(k)[d] for d in range(3)] for k in range(path.getStateCount())])
            rec.update(length=float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum()),
                       violations=len(ver.verify_path(x)))
        out.append(rec)
    return out


def run_ompl(quick: bool = False, budget: float = 10.0) -> dict[str, Any]:
    radii = OMPL_RADII[1:2] if quick else OMPL_RADII
    out: dict[str, Any] = {"stamp": machine_stamp(), "quick": quick, "budget": budget, "radii": {}}
    with tempfile.TemporaryDirectory(prefix="pcbench_ompl_") as cache:
        for r in radii:
            log(f"mesh_radius: OMPL, project at r {r}")
            p = run_isolated("bench.mesh_radius:project_building", {"radius": r, "cache": cache}, timeout=3600)
            if not p["ok"]:
                out["radii"][str(r)] = {"error": p["stderr_tail"][-300:]}
                continue
            proj = p["result"]
            pairs = proj["bent"][:3] if quick else proj["bent"]
            runs = []
            for planner in OMPL_PLANNERS:
                log(f"mesh_radius: OMPL, {planner} at r {r}, {len(pairs)} legs")
                o = run_isolated("bench.mesh_radius:ompl_building",
                                 {"radius": r, "planner": planner, "pairs": pairs, "seed": 0, "budget": budget,
                                  "cache": cache}, timeout=len(pairs) * (budget * 3 + 30) + 600)
                runs += o["result"] if o["ok"] else [{"planner": planner, "error": o["stderr_tail"][-300:]}]
            out["radii"][str(r)] = {"project": proj, "ompl": runs}
    return out


def render_growth(data: dict[str, Any]) -> str:
    out = ["## Meshes: the robot radius, growth against exact clearance (issue 19)", "",
           stamp_line(data["stamp"]), "",
           "`bench/mesh_radius.py --growth-only`: all pairs of legs in a fresh process per row. "
           "*searched*: the grown pieces the planner searches (a box: 74 facets; 0.86 % of r along edges, "
           "up to 8.5 % at corners), legs as found; *tightened*: the same search, each leg then tightened "
           "against the true rounded obstacles (`core/world/clearance.py`, the default); *fine*: pieces "
           f"grown within ~1 % everywhere ({FINE_DIRECTIONS} tangent directions besides the edge bevels), "
           "legs as found. *worst bend*: the largest clearance / r of what holds a bend (1 = on the true "
           "sum); *least*: the smallest clearance / r of any segment (>= 1: never inside the true sum); "
           "lengths against the fine growth's legs (pairs with a bent leg).", ""]
    rows = data["rows"]
    fine = {r["scene"]: np.asarray(r["lengths"]) for r in rows if r.get("variant") == "fine" and "lengths" in r}
    tab = []
    for r in rows:
        if "error" in r:
            tab.append([r["scene"], r["variant"], "error", r["error"][-60:], "", "", "", "", ""])
            continue
        L = np.asarray(r["lengths"])
        vs = "-"
        if r["scene"] in fine:
            F = fine[r["scene"]]
            iu = np.triu_indices(len(L), 1)
            ok = np.isfinite(F[iu]) & (F[iu] > 0)
            rel = L[iu][ok] / F[iu][ok] - 1.0
            vs = f"{100 * rel.min():+.3f} .. {100 * rel.max():+.3f} %"
        med = r.get("leg_median_s")
        tab.append([r["scene"], f"r {r['radius']:g}", r["variant"], f"{r['facets']} / {r['edges']}",
                    f"{r['all_pairs_cpu_s']:.2f} s", "-" if med is None else f"{1e3 * med:.0f} ms",
                    "-" if r["worst_held"] is None else f"{r['worst_held']:.4f}", f"{r['least_clearance']:.6f}", vs])
    out += [md_table(["scene", "radius", "legs", "facets / edges", "all pairs (CPU)", "bent leg (median, wall)",
                      "worst bend", "least", "length vs fine"], tab), ""]
    return "\n".join(out)


def render_ompl(data: dict[str, Any]) -> str:
    out = ["## Meshes: the building floor with doors against OMPL (issue 19)", "", stamp_line(data["stamp"]), "",
           "`bench/mesh_radius.py --ompl-only`: every bent leg of data/scenes/meshes/building.yaml (doors "
           f"1 m wide) at each radius: the project's all-pairs legs, and OMPL's InformedRRT* and BIT* at "
           f"{data['budget']:g} s per leg, exact capsule motion check on the ORIGINAL mesh (fcl distance "
           "segment-triangles >= r), simplified; per leg the better OMPL path is the reference. Every path "
           "is re-checked by the project's verifier against the triangles.", ""]
    tab = []
    for r, d in data["radii"].items():
        if "error" in d:
            tab.append([r, "error", d["error"][-60:], "", "", "", ""])
            continue
        L = np.asarray(d["project"]["lengths"])
        best: dict[tuple[int, int], float] = {}
        unsolved = 0
        for o in d["ompl"]:
            if "error" in o:
                continue
            if not o["solved"] or o.get("violations"):
                unsolved += not o["solved"]
                continue
            k = (o["pair"][0], o["pair"][1])
            best[k] = min(best.get(k, np.inf), o["length"])
        rel = np.array([L[k] / v - 1.0 for k, v in best.items()])
        within = int(np.count_nonzero(rel <= 0.01)) if len(rel) else 0
        tab.append([r, len(d["project"]["bent"]), d["project"]["violations"], len(best),
                    f"{within} of {len(rel)}", f"{100 * rel.max():+.3f} %" if len(rel) else "-",
                    f"{100 * np.median(rel):+.3f} %" if len(rel) else "-"])
    out += [md_table(["radius", "bent legs", "project violations", "legs OMPL solved", "within 1 % or shorter",
                      "worst vs OMPL", "median vs OMPL"], tab), ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--growth-only", action="store_true")
    ap.add_argument("--ompl-only", action="store_true")
    ap.add_argument("--budget", type=float, default=10.0)
    args = ap.parse_args(argv)
    if not args.ompl_only:
        save_json("mesh_growth.json", run_growth(args.quick))
        print(render_growth(load_json("mesh_growth.json")))
    if not args.growth_only:
        save_json("mesh_ompl.json", run_ompl(args.quick, args.budget))
        print(render_ompl(load_json("mesh_ompl.json")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

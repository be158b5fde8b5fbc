"""Hand-run benchmark: mesh decomposition and its cache, and the room of single-quad walls
against OMPL (issue 12).

    .venv/bin/python bench/meshes.py [--quick] [--seeds 3] [--budget 10]

* **decomposition**: ``core.mesh.decompose`` (``mesh.decomposition: auto``) on non-convex
  closed meshes of about 1k, 20k and 200k triangles, each in a fresh process with an empty
  cache directory: the first run (components, convexity check, decimation to
  ``COACD_MAX_FACES``, CoACD, conservative growth over the original triangles, cache
  write) and the cached second run (hash + load), median of 5. Meshes: a torus (curved:
  CoACD's hard case) with exactly 1 024 / 20 480 / 200 000 triangles, and the arch of
  test/data/meshes (a closed surface of flat faces) subdivided to 704 / 11 264 / 180 224.
* **room**: test/data/room.yaml (a COLLADA room of zero-thickness quads with a door gap,
  robot radius 0.1 m): the leg from the goal outside to the goal inside, planned by the
  project (``all_pairs``), against OMPL 2.0.1's InformedRRT* with a 10 s budget per seed
  in a fresh process, whose motion check is EXACT on the same mesh: fcl's distance from
  the segment (a capsule of radius 0) to the room's triangles (BVH) >= the radius, the
  same ``MeshCheck`` the project's verification uses; state validity likewise. Every
  path is then checked by that verifier. OMPL's solution is simplified as a user would.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import (  # noqa: E402
    ROOT,
    log,
    machine_stamp,
    md_table,
    median,
    ompl_length_problem,
    run_isolated,
    save_json,
    seconds,
    stamp_line,
)

ROOM = ROOT / "test" / "data" / "room.yaml"
MESH_SCENES = ROOT / "data" / "scenes" / "meshes"
#: "today" for the buildings section: main before the issue-19 mesh work
BEFORE = "93a1b64"
BUILDINGS = ("rack", "office", "office_fine", "room_door", "room_window", "building", "scan", "rack_200k")

# One scene in a fresh interpreter of either tree (before: the flat core; after: the rooms):
# load (empty mesh cache, then cached), all pairs of legs, a tour, the fcl check.
_BUILDING_CHILD = r"""
import json, resource, sys, tempfile, time
sys.path.insert(0, {root!r})
job = json.loads(sys.argv[1])
try:
    from pathcoord_ros.core.world.scene import load_scene
    from pathcoord_ros.core.legs.leg import all_pairs
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.planner import plan
except ImportError:
    from pathcoord_ros.core.scene import load_scene
    from pathcoord_ros.core.pairwise import all_pairs
    from pathcoord_ros.core.params import Params
    from pathcoord_ros.core.planner import plan
import numpy as np
out = {{}}
with tempfile.TemporaryDirectory() as cache:
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        sc = load_scene(job["scene"], options={{"mesh.cache_dir": cache}})
    except Exception as e:
        print("RESULT" + json.dumps({{"error": str(e)[:300]}})); raise SystemExit
    out["load_s"], out["load_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
    t0 = time.perf_counter()
    load_scene(job["scene"], options={{"mesh.cache_dir": cache}})
    out["cached_load_s"] = time.perf_counter() - t0
mp = list(sc.meshes.values())[0]
out.update(pieces=len(mp.pieces), walls=int(mp.walls), warnings=list(mp.warnings)[:3],
           edges=int(sum(len(o.edges) for o in sc.obstacles)))
g = np.asarray(sc.goals)
w = sc.world()
t0, c0 = time.perf_counter(), time.process_time()
res = all_pairs(w, g, Params())
out["all_pairs_s"], out["all_pairs_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
n = len(g)
L = np.asarray(res.lengths)
out["lengths"] = [[float(L[i, j]) for j in range(n)] for i in range(n)]
# warm single legs: each blocked pair planned again alone, median
times = []
for i in range(n):
    for j in range(i + 1, n):
        if len(res.paths[(i, j)]) > 2:
            t0 = time.perf_counter()
            all_pairs(w, g[[i, j]], Params())
            times.append(time.perf_counter() - t0)
out["leg_median_s"] = float(np.median(times)) if times else None
out["bent_legs"] = len(times)
t0 = time.perf_counter()
try:
    r = plan(sc, Params({{"robot_radius": sc.robot_radius}}))
    out["tour_s"], out["tour_verified"] = time.perf_counter() - t0, bool(r.verified)
except Exception as e:
    out["tour_error"] = str(e)[:200]
out["max_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print("RESULT" + json.dumps(out))
"""


def _before_tree(tmp: str) -> str:
    """``BEFORE`` extracted with git archive into ``tmp`` (the package imports from there)."""
    import subprocess

    subprocess.run(f"git -C {ROOT} archive {BEFORE} | tar -x -C {tmp}", shell=True, check=True)
    return tmp


def buildings(names: Sequence[str] = BUILDINGS, timeout: float = 1800,
              before_timeout: float = 300) -> list[dict[str, Any]]:
    """Each building scene in a fresh process of today's tree (``BEFORE``) and of this one,
    alternated; with the pair lengths against the exact parts' references where they exist.
    The old tree's runs stop after ``before_timeout`` (its building, scan and 200k-triangle
    rack did not finish in 9-19 min in earlier runs: the table says it timed out)."""
    from bench.common import run_child_script

    sys.path.insert(0, str(ROOT / "test"))
    from meshgen import ensure_big_meshes

    ensure_big_meshes()
    rows = []
    with tempfile.TemporaryDirectory(prefix="pcbench_before_") as tmp:
        before = _before_tree(tmp)
        for name in names:
            scene = str(MESH_SCENES / f"{name}.yaml")
            row: dict[str, Any] = {"scene": name}
            for label, root in (("before", before), ("after", str(ROOT))):
                log(f"meshes: {name}, {label}")
                row[label] = run_child_script(_BUILDING_CHILD, root, {"scene": scene},
                                              before_timeout if label == "before" else timeout)
            ref = MESH_SCENES / f"{name.split('_')[0]}_parts.ref.json"
            if ref.is_file() and "lengths" in row["after"]:
                import json

                R = np.asarray(json.loads(ref.read_text())["pair_lengths"])
                L = np.asarray(row["after"]["lengths"])
                off = np.triu(np.ones_like(R, dtype=bool), 1)
                row["worst_vs_ref"] = float(np.max(L[off] / R[off] - 1.0))
            rows.append(row)
    return rows
SIZES = {"torus": [(32, 16), (128, 80), (400, 250)], "arch": [1, 3, 5]}


def _mesh(kind: str, size: Any) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    if kind == "torus":
        maj, mn = size
        m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=maj, minor_sections=mn)
        return np.asarray(m.vertices), np.asarray(m.faces)
    sys.path.insert(0, str(ROOT / "test"))
    from meshgen import ARCH_PARTS, union_surface

    v, f = union_surface(ARCH_PARTS, 0.5)
    m = trimesh.Trimesh(v, f)
    for _ in range(int(size)):
        m = m.subdivide()
    return np.asarray(m.vertices), np.asarray(m.faces)


def decompose_child(kind: str, size: Any, repeats: int = 5) -> dict[str, Any]:
    """One mesh in a fresh process: first (cold) and cached decomposition times."""
    import time

    import coacd  # noqa: F401 - imported before timing

    from pathcoord_ros.core.world.mesh import decompose

    v, f = _mesh(kind, size)
    with tempfile.TemporaryDirectory(prefix="pcbench_mesh_") as cache:
        t0 = time.perf_counter()
        mp = decompose(v, f, kind, cache_dir=cache)
        first = time.perf_counter() - t0
        cached = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            again = decompose(v, f, kind, cache_dir=cache)
            cached.append(time.perf_counter() - t0)
        assert again.cached
    import manifold3d
    import trimesh

    # the volume of the pieces' union (manifold3d): pieces overlap where CoACD's parts
    # were pushed out or took in missed triangles, and a sum would count that twice
    hulls = [manifold3d.Manifold.hull_points(np.asarray(p.vertices, dtype=np.float64)) for p in mp.pieces]
    vol = float(manifold3d.Manifold.batch_boolean(hulls, manifold3d.OpType.Add).volume())

    mesh_vol = float(trimesh.Trimesh(v, f).volume)
    return {"kind": kind, "triangles": int(len(f)), "pieces": len(mp.pieces), "first_s": first,
            "cached_s": median(cached), "volume_excess": vol / mesh_vol - 1.0, "warnings": list(mp.warnings)}


def project_room() -> dict[str, Any]:
    """The project's leg outside -> inside of the room, and its verification."""
    import time

    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.verify import Verifier
    from pathcoord_ros.core.legs.leg import all_pairs
    from pathcoord_ros.core.world.scene import load_scene

    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        sc = load_scene(ROOM, options={"mesh.cache_dir": cache})
        t_load = time.perf_counter() - t0
    g = np.asarray(sc.goals)
    t0 = time.perf_counter()
    res = all_pairs(sc.world(), g, Params())
    t_plan = time.perf_counter() - t0
    pts = res.paths[(0, 1)]
    ver = Verifier([], clearance=sc.robot_radius, meshes=sc.meshes)
    return {"length": float(res.lengths[0, 1]), "load_s": t_load, "all_pairs_s": t_plan,
            "violations": len(ver.verify_path(pts)), "points": np.asarray(pts).tolist()}


def ompl_room(seed: int, budget: float) -> dict[str, Any]:
    """OMPL InformedRRT* on the room leg, exact capsule motion check on the mesh."""
    import time

    import ompl.util as ou

    ou.RNG.setSeed(int(seed) + 1)
    ou.setLogLevel(ou.LOG_NONE)
    from ompl import base as ob

    from pathcoord_ros.core.coordinator.verify import Verifier
    from pathcoord_ros.core.world.scene import load_scene

    with tempfile.TemporaryDirectory() as cache:
        sc = load_scene(ROOM, options={"mesh.cache_dir": cache})
    r = sc.robot_radius
    ver = Verifier([], clearance=r, meshes=sc.meshes)
    g = np.asarray(sc.goals)
    mv_ = ver.meshes[0]
    lo = np.minimum(mv_.bounds[0], g.min(axis=0)) - 1.0
    hi = np.maximum(mv_.bounds[1], g.max(axis=0)) + 1.0
    counters = {"motions": 0}

    def valid(s) -> bool:
        x = np.array([s[0], s[1], s[2]])
        return not ver.segments_violate(x[None], x[None])[0]

    class CapsuleMotionValidator(ob.MotionValidator):
        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
            counters["motions"] += 1
            p = np.array([[s1[0], s1[1], s1[2]]])
            q = np.array([[s2[0], s2[1], s2[2]]])
            return not bool(ver.segments_violate(p, q)[0])

    ss, _keep = ompl_length_problem(lo, hi, g[0], g[1], valid, "InformedRRTstar", CapsuleMotionValidator)
    t0 = time.perf_counter()
    ss.solve(float(budget))
    out: dict[str, Any] = {"seed": seed, "budget": budget, "solve_s": time.perf_counter() - t0,
                           "solved": bool(ss.haveExactSolutionPath()), "motion_checks": counters["motions"]}
    if out["solved"]:
        ss.simplifySolution()
        path = ss.getSolutionPath()
        x = np.array([[path.getState(k)[d] for d in range(3)] for k in range(path.getStateCount())])
        out.update(length=float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum()),
                   violations=len(ver.verify_path(x)), points=x.tolist())
    return out


def run(quick: bool = False, seeds: int = 3, budget: float = 10.0, room_only: bool = False,
        buildings_only: bool = False) -> dict[str, Any]:
    stamp = machine_stamp()
    if buildings_only:
        return {"stamp": stamp, "buildings": buildings(BUILDINGS[:3] if quick else BUILDINGS)}
    rows = []
    for kind, sizes in ({} if room_only else SIZES).items():
        for size in (sizes[:1] if quick else sizes):
            log(f"meshes: decomposing {kind} {size}")
            r = run_isolated("bench.meshes:decompose_child", {"kind": kind, "size": size}, timeout=3600)
            rows.append(r["result"] if r["ok"] else {"kind": kind, "size": size, "error": r["stderr_tail"]})
    log("meshes: room, the project")
    proj = run_isolated("bench.meshes:project_room", {}, timeout=600)
    ompl = []
    for seed in range(1 if quick else seeds):
        log(f"meshes: room, OMPL InformedRRT* seed {seed}")
        o = run_isolated("bench.meshes:ompl_room", {"seed": seed, "budget": 1.0 if quick else budget},
                         timeout=600)
        ompl.append(o["result"] if o["ok"] else {"seed": seed, "error": o["stderr_tail"]})
    return {"stamp": stamp, "quick": quick, "decomposition": rows,
            "room": {"project": proj["result"] if proj["ok"] else {"error": proj["stderr_tail"]},
                     "ompl": ompl, "budget": 1.0 if quick else budget}}


def render_buildings(rows: list[dict[str, Any]]) -> list[str]:
    """The buildings table: today's tree against this one, per scene."""
    out = ["### Buildings and CAD solids as they come (issue 19)", "",
           f"`bench/meshes.py --buildings`: each scene of data/scenes/meshes in a fresh process, before "
           f"(`{BEFORE}`, main before the issue-19 work) and after; load with an empty mesh cache and "
           "cached, all pairs of legs, the median warm bent leg planned alone, a tour (`plan`), peak RSS; "
           "worst leg against the exact parts' reference (`*_parts.ref.json`, upper bounds).", ""]
    tab = []
    for r in rows:
        for label in ("before", "after"):
            x = r.get(label, {})
            if "error" in x:
                tab.append([r["scene"], label, f"error: {x['error'][:70]}", "", "", "", "", "", ""])
                continue
            med = x.get("leg_median_s")
            tab.append([r["scene"], label, f"{x['pieces']} ({x['walls']} walls)", seconds(x["load_s"]),
                        seconds(x["cached_load_s"]), seconds(x["all_pairs_s"]),
                        "-" if med is None else f"{1e3 * med:.0f} ms",
                        seconds(x["tour_s"]) if "tour_s" in x else x.get("tour_error", "-")[:40],
                        f"{x['max_rss_mib']:.0f} MiB"])
        if "worst_vs_ref" in r:
            tab[-1][2] += f"; worst leg {100 * r['worst_vs_ref']:+.3f} % vs ref"
    out += [md_table(["scene", "tree", "pieces", "first load", "cached", "all pairs", "bent leg (median)",
                      "tour", "peak RSS"], tab), ""]
    return out


def render(data: dict[str, Any]) -> str:
    if "buildings" in data and "decomposition" not in data:
        return "\n".join(["## Meshes: buildings (issue 19)", "", stamp_line(data["stamp"]), "",
                          *render_buildings(data["buildings"])])
    out = ["## Meshes: decomposition, cache, and a room of walls vs OMPL (issue 12)", "",
           stamp_line(data.get("decomposition_stamp") or data["stamp"]), ""]
    if data.get("quick"):
        out += ["**Quick run** (smallest meshes, one OMPL seed at 1 s).", ""]
    out += ["`bench/meshes.py`: `mesh.decomposition: auto` on non-convex closed meshes, each in a fresh "
            "process with an empty cache: first run, and the cached second run (median of 5). "
            "Volume excess: how much more volume the union of the conservative pieces has than the mesh "
            "(manifold3d).", ""]
    rows = []
    for r in data["decomposition"]:
        if "error" in r:
            rows.append([r["kind"], "-", "-", f"error: {r['error'][:100]}", "-", "-"])
            continue
        rows.append([r["kind"], f"{r['triangles']:,}", r["pieces"], seconds(r["first_s"]),
                     f"{1e3 * r['cached_s']:.1f} ms", f"{100 * r['volume_excess']:.2f} %"])
    out += [md_table(["mesh", "triangles", "pieces", "first run", "cached run", "volume excess"], rows), ""]
    room = data["room"]
    p = room["project"]
    if data.get("decomposition_stamp"):
        out += ["The room, re-measured on its own:", "", stamp_line(data["stamp"]), ""]
    out += ["The room (test/data/room.yaml: COLLADA, single-quad walls of zero thickness with a door gap, "
            "robot radius 0.1 m), leg from the goal outside to the goal inside. OMPL: InformedRRT*, "
            f"{room['budget']:g} s per seed, exact capsule motion check (fcl distance from the segment to "
            "the room's triangles >= radius), solution simplified; every path re-checked by the "
            "project's verifier against the triangles.", ""]
    rows = []
    if "error" not in p:
        rows.append(["project (MGA + RCA)", f"{p['length']:.7g}", seconds(p["all_pairs_s"]), p["violations"], "-"])
    for o in room["ompl"]:
        if "error" in o:
            rows.append([f"OMPL seed {o['seed']}", "error", "-", "-", "-"])
        elif not o["solved"]:
            rows.append([f"OMPL seed {o['seed']}", "no solution", seconds(o["solve_s"]), "-", o["motion_checks"]])
        else:
            ratio = o["length"] / p["length"] if "error" not in p else float("nan")
            rows.append([f"OMPL seed {o['seed']}", f"{o['length']:.7g} ({ratio:.6f} x)", seconds(o["solve_s"]),
                         o["violations"], o["motion_checks"]])
    out += [md_table(["planner", "length", "time", "violations", "motion checks"], rows), ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--budget", type=float, default=10.0)
    ap.add_argument("--room-only", action="store_true", help="re-measure the room, keep the decomposition rows")
    ap.add_argument("--buildings", action="store_true", help="only the buildings, before/after (issue 19)")
    args = ap.parse_args(argv)
    data = run(args.quick, args.seeds, args.budget, room_only=args.room_only, buildings_only=args.buildings)
    if args.buildings:
        save_json("meshes_buildings.json", data)
        print(render(data))
        return 0
    if args.room_only:
        from bench.common import load_json

        old = load_json("meshes.json") or {}
        data["decomposition"] = old.get("decomposition", [])
        data["decomposition_stamp"] = old.get("stamp")
    save_json("meshes.json", data)
    print(render(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

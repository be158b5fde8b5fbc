"""Run every hand-run benchmark and regenerate BENCHMARKS.md from their raw results.

    .venv/bin/python bench/run_all.py            # full run (about 25 minutes on 2 cores)
    .venv/bin/python bench/run_all.py --quick    # smoke run, a few minutes
    .venv/bin/python bench/run_all.py --only pairwise,ompl   # re-measure some sections
    .venv/bin/python bench/run_all.py --render   # only rebuild BENCHMARKS.md from bench/results/*.json

Sections: ``layout`` (bench/layout.py: the layout move's answers and speed against the flat core),
``pairwise`` (bench/pairwise.py), ``tour`` (bench/tour.py, run through its CLI
with ``--json``; its rows are turned into markdown here), ``ompl`` (bench/vs_ompl.py),
``scaling`` (bench/scaling.py), ``kernels`` (bench/kernels.py: the compiled kernels against
the former numpy code), ``legs`` (bench/legs.py: whole scenes and budgets before/after the
prepared-scene architecture), ``meshes`` (bench/meshes.py: decomposition, its cache, the
room of walls vs OMPL), ``mesh_buildings`` (bench/meshes.py --buildings: the building
scenes of data/scenes/meshes before/after issue 19), ``mesh_growth`` and ``mesh_ompl``
(bench/mesh_radius.py: the robot radius, growth against exact clearance; the building
floor against OMPL), ``many_goals`` (bench/many_goals.py: lazy legs, workers, Ray),
``mga_speed`` (bench/mga_speed.py: all pairs before/after the batched MGA), ``dense``
(bench/dense.py: dense clutter, big scenes and 3000 goals before/after issue 21), ``fleet``
(bench/fleet.py: robots sharing the goals against OR-Tools and PyVRP), ``replan``
(bench/replan.py: the leg cache), and the node's ``node_latency`` (bench/node_latency.py),
``node_fleet`` (bench/node_fleet.py) and ``soak`` (bench/soak.py), run through their command lines; those write
their own markdown table into bench/results/, which is included as it is. Each section's raw results are kept as JSON in
bench/results/ (``pairwise.json``, ``tour.json`` + ``tour_meta.json``, ``vs_ompl.json``,
``scaling.json``, ``replan.json``, ...) with the PNG plots, so a section can be re-measured on its own; every
section of BENCHMARKS.md carries the machine and date of its own measurement.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench import (  # noqa: E402
    dense,
    fleet,
    kernels,
    layout,
    legs,
    lk_side,
    many_goals,
    mesh_radius,
    meshes,
    mga_speed,
    pairwise,
    replan,
    scaling,
    vs_ompl,
)
from bench.common import (  # noqa: E402
    RESULTS,
    ROOT,
    core_fingerprint,
    load_json,
    log,
    machine_stamp,
    md_table,
    save_json,
    seconds,
    stamp_line,
)

SECTIONS = ("layout", "pairwise", "tour", "ompl", "scaling", "kernels", "legs", "mga_speed", "many_goals", "replan",
            "fleet", "lk", "dense",
            "node_latency", "soak", "meshes", "mesh_buildings", "mesh_growth", "mesh_ompl")

# Sections measured by colleagues' scripts that write their own markdown into bench/results/:
# (section, script, full-run args, quick-run args, heading, timeout s)
NODE_SECTIONS = {
    "node_latency": ("node_latency.py", ["--repeats", "3"], ["--repeats", "1"],
                     "## The node: plan_tour latency (issue 4)", 900),
    "node_fleet": ("node_fleet.py", ["--repeats", "3"], ["--repeats", "1"],
                   "## The node: compute_fleet_tour latency and cancel (issue 22)", 900),
    "soak": ("soak.py", [], ["--cycles", "50"], "## Soak: plan_tour cycles against the node (issue 5)", 3600),
    "node_decomposition": ("node_decomposition.py", ["--repeats", "2"], ["--repeats", "1"],
                           "## The node: a 200k-triangle mesh marker, decomposed off the executor (issue 19)", 1800),
}
SECTIONS += ("node_fleet",)  # the node sections after the core's
SECTIONS += ("node_decomposition",)


# ------------------------------------------------------------------------------ tour
def run_tour(quick: bool) -> dict[str, Any]:
    """bench/tour.py through its command line, its JSON kept."""
    stamp = machine_stamp()
    args = ["--json", str((RESULTS / "tour.json").relative_to(ROOT))]
    args += (["--seeds", "1", "--max-n", "60", "--size", "200,500", "--old-cap", "60"] if quick
             else ["--seeds", "3"])
    RESULTS.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, str(ROOT / "bench" / "tour.py"), *args], cwd=str(ROOT),
                       capture_output=True, text=True)
    (RESULTS / "tour.log").write_text(p.stdout + ("\n--- stderr ---\n" + p.stderr if p.stderr else ""))
    meta = {"stamp": stamp, "quick": quick, "args": args, "returncode": p.returncode,
            "wall_s": time.perf_counter() - t0, "stderr_tail": p.stderr[-2000:]}
    save_json("tour_meta.json", meta)
    return meta


def render_tour(meta: dict[str, Any] | None, rows: list[dict[str, Any]] | None) -> str:
    out = ["## Tour: TSP solver on TSPLIB and on the scenes' pair lengths", ""]
    if meta is None or rows is None:
        return "\n".join(out + ["Not measured yet (`bench/run_all.py --only tour`).", ""])
    out += [stamp_line(meta["stamp"]), ""]
    if meta.get("quick"):
        out += ["**Quick run** (instances up to 60 cities, 1 seed).", ""]
    if meta["returncode"] != 0:
        out += [f"bench/tour.py exited with status {meta['returncode']}: `{meta['stderr_tail'][-300:]}`", ""]
    out += [f"From `bench/tour.py {' '.join(meta['args'])}` (full output in bench/results/tour.log). Ratios "
            "are tour length / known optimum (TSPLIB's own distance rounding). *textbook* = the Hopfield-Tank "
            "network alone with the paper's parameters (valid = fraction of restarts ending in a strict "
            "permutation; raw = best valid one), then the assignment repair, then 2-opt / Or-opt; *product* = "
            "`solve_tsp` with the defaults (worst over seeds; wall median / max, CPU median); LKH-3 via elkai "
            "(10 runs) and OR-Tools guided local search (1 s limit) for comparison.", ""]

    def r(x: float | None, opt: float) -> str:
        return "-" if x is None else f"{x / opt:.3f}"

    ts = [x for x in rows if "nearest" in x]
    sz = [x for x in rows if x.get("kind") == "size"]
    sc = [x for x in rows if "nearest" not in x and x.get("kind") != "size"]
    trows = []
    for x in ts:
        tb, pr, nn = x["textbook"], x["product"], x["nearest"]
        lk, ot, opt = x.get("lkh"), x.get("ortools"), x["opt"]
        trows.append([x["name"], x["n"], f"{100 * tb['valid_fraction']:.0f} %", r(tb["raw"], opt),
                      r(tb["repaired"], opt), r(tb["2opt"], opt), r(tb["oropt"], opt), f"{pr['worst'] / opt:.4f}",
                      f"{seconds(pr['wall_median'])} / {seconds(pr['wall_max'])}", seconds(pr["cpu_median"]),
                      f"{nn['worst'] / opt:.4f}", "-" if lk is None else f"{lk['length'] / opt:.4f}",
                      "-" if lk is None else seconds(lk["wall"]), "-" if ot is None else f"{ot['length'] / opt:.4f}",
                      "-" if ot is None else seconds(ot["wall"])])
    out += [md_table(["instance", "n", "textbook valid", "raw", "repaired", "+2opt", "+oropt", "product worst",
                      "product wall med / max", "CPU", "nearest+or3", "LKH-3", "LKH s", "OR-Tools", "OR s"], trows), ""]
    small = [x for x in ts if x["n"] <= 100]
    big = [x for x in ts if x["n"] > 100]
    for name, grp in (("n <= 100", small), ("n > 100", big)):
        if grp:
            out.append(f"- product, {name}: worst ratio {max(x['product']['worst'] / x['opt'] for x in grp):.4f}, "
                       f"max wall {seconds(max(x['product']['wall_max'] for x in grp))}.")
    out.append("")
    if sc:
        srows = [[x["name"].split(".")[0], x["n"], f"{100 * x['textbook']['valid_fraction']:.0f} %",
                  r(x["textbook"]["raw"], x["opt"]), r(x["textbook"]["repaired"], x["opt"]),
                  f"{x['product']['worst'] / x['opt']:.4f}", seconds(x["product"]["wall_max"])] for x in sc]
        out += ["On the reference pair lengths of the example scenes (optimum = the reference tour):", "",
                md_table(["scene", "goals", "textbook valid", "raw", "repaired", "product worst", "wall max"], srows),
                ""]
    if sz:
        out += render_tour_size(sz)
    return "\n".join(out)


def render_tour_size(rows: list[dict[str, Any]]) -> list[str]:
    """The size rows of bench/tour.py (issue 10 item 4): new vs old polish against LKH-3."""
    out = ["### The tour search at size (issue 10, item 4)", "",
           "Random uniform instances (n points in a 10000 x 10000 square, TSPLIB EUC_2D rounding) and TSPLIB "
           "a280; ratios are tour length / LKH-3's (elkai, runs as shown). *new* and *old* polish start from the "
           "SAME greedy-edge tour: *new* = the product's compiled 'lk' (2-opt + Or-opt + a Lin-Kernighan move + "
           "double-bridge ILS over 10 nearest neighbours, don't-look bits, numba; CPU s beside it), *or3* = the "
           "same without the Lin-Kernighan move (the previous compiled polish), *old* = the pure-Python 'or3' "
           "(full neighbour lists; bench/old_polish.py), cut at the cap when marked. *product* = `solve_tsp` "
           "with the defaults "
           "(first stage: the Hopfield network up to `tsp.hopfield_max_goals`, else the greedy tour). One run "
           "each, wall seconds on the shared machine.", ""]
    trows = []
    for x in rows:
        lk = x.get("lkh")
        ref = lk["length"] if lk else (x.get("opt") or x["new"]["length"])
        old = f"{x['old']['length'] / ref:.4f}" + (" (cut)" if x["old"].get("cut") else "")
        trows.append([x["name"], x["n"], f"{x['greedy'] / ref:.4f}",
                      "-" if lk is None else f"{seconds(lk['wall'])} ({lk.get('runs', 1)} run)",
                      f"{x['new']['length'] / ref:.4f}", f"{x['new'].get('cpu', float('nan')):.2f}",
                      f"{x['or3']['length'] / ref:.4f}" if "or3" in x else "-",
                      f"{x['or3']['cpu']:.2f}" if "or3" in x else "-", old, seconds(x["old"]["wall"]),
                      f"{x['product']['length'] / ref:.4f}", seconds(x["product"]["wall"]),
                      str(x["product"].get("initial"))])
    out += [md_table(["instance", "n", "greedy", "LKH-3 s", "new polish", "new CPU s", "or3 polish", "or3 CPU s",
                      "old polish", "old s",
                      "product", "product s", "first stage"], trows), ""]
    return out


# ------------------------------------------------------------------------------ node sections
def run_script_section(sec: str, quick: bool) -> dict[str, Any]:
    """Run a colleague's benchmark script through its command line; it writes
    bench/results/<sec>.json and <sec>.md itself. The outcome is kept in <sec>_meta.json."""
    script, full, short, _, timeout = NODE_SECTIONS[sec]
    args = short if quick else full
    stamp = machine_stamp()
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, str(ROOT / "bench" / script), *args], cwd=str(ROOT),
                           capture_output=True, text=True, timeout=timeout)
        rc, err = p.returncode, p.stderr
    except subprocess.TimeoutExpired as e:
        rc, err = -1, f"timed out after {timeout} s\n{e.stderr or ''}"
    meta = {"stamp": stamp, "quick": quick, "script": script, "args": args, "returncode": rc,
            "wall_s": time.perf_counter() - t0, "stderr_tail": (err or "")[-2000:]}
    save_json(f"{sec}_meta.json", meta)
    return meta


def render_script_section(sec: str) -> str:
    script, _, _, heading, _ = NODE_SECTIONS[sec]
    meta = load_json(f"{sec}_meta.json")
    md = RESULTS / f"{sec}.md"
    out = [heading, ""]
    if meta is None and not md.exists():
        return "\n".join(out + [f"Not measured yet (`bench/run_all.py --only {sec}`).", ""])
    if meta is not None:
        cmd = " ".join(["bench/" + meta["script"], *meta["args"]])
        if meta["returncode"] != 0:
            out += [f"**`{cmd}` failed** (exit status {meta['returncode']}) in the run of {meta['stamp']['date']}: "
                    f"`{meta['stderr_tail'][-400:].strip()}`", ""]
            return "\n".join(out)
        out += [f"From `.venv/bin/python {cmd}` (its own table, raw results in bench/results/{sec}.json)"
                + (", **quick run**" if meta.get("quick") else "") + ".", ""]
    else:
        out += [f"From `bench/{script}`, run by hand (not by run_all); raw results in bench/results/{sec}.json.", ""]
    body = md.read_text().strip()
    if body.startswith("# "):          # the script's own title: the section heading replaces it
        body = body.split("\n", 1)[1].strip() if "\n" in body else ""
    return "\n".join(out + [body, ""])


# ------------------------------------------------------------------------------ document
HEADER = """# Benchmarks

Everything below is produced by the committed scripts in `bench/`, by
`.venv/bin/python bench/run_all.py` (sections can be re-measured alone with `--only`;
raw results and plots are in `bench/results/`). Benchmarks are run by hand, never by the
test suite. The machine is shared and noisy: times are medians over repeats, CPU time is
shown beside wall time where it helps, and ratios are measured side by side in one run.
Each section is stamped with the machine and date of its own measurement.
"""


def render_all() -> str:
    shas = set()
    for name in ("layout.json", "pairwise.json", "tour_meta.json", "vs_ompl.json", "scaling.json", "kernels.json",
                 "legs.json", "mga_speed.json", "meshes.json", "many_goals.json", "replan.json", "fleet.json",
                 "meshes_buildings.json", "mesh_growth.json", "mesh_ompl.json", "lk_side.json", "dense.json",
                 *(f"{sec}_meta.json" for sec in NODE_SECTIONS)):
        d = load_json(name)
        if d is not None:
            shas |= {d["stamp"].get("core_sha"), d["stamp"].get("core_sha_end") or d["stamp"].get("core_sha")}
    now = machine_stamp()
    parts = [HEADER, f"Document generated {now['date']}; core sources sha256 now {now['core_sha']}."]
    if len(shas - {None}) > 1:
        parts.append(f"**Note: the sections below measured different versions of the core** "
                     f"({', '.join(sorted(shas - {None}))}); see each section's stamp.")
    failed = load_json(FAILURES) or {}
    if failed:
        why = [f"`{sec}` ({f['date']}, core {f.get('core_sha')}: {f['traceback'].strip().splitlines()[-1][:160]})"
               for sec, f in sorted(failed.items())]
        parts.append("**Sections that failed in their last run** (what is below for them is from an earlier run, "
                     "or says not measured): " + "; ".join(why) + ".")
    parts.append("")
    ly = load_json("layout.json")
    parts.append(layout.render(ly) if ly else "## The layout move (issue 18)\n\nNot measured yet.\n")
    p = load_json("pairwise.json")
    parts.append(pairwise.render(p) if p else "## Pairwise paths (issue 2)\n\nNot measured yet.\n")
    parts.append(render_tour(load_json("tour_meta.json"), load_json("tour.json")))
    o = load_json("vs_ompl.json")
    parts.append(vs_ompl.render(o) if o else "## Against OMPL (issue 6)\n\nNot measured yet.\n")
    s = load_json("scaling.json")
    parts.append(scaling.render(s) if s else "## Scaling (issue 6)\n\nNot measured yet.\n")
    k = load_json("kernels.json")
    parts.append(kernels.render(k) if k else "## Compiled kernels (issue 9)\n\nNot measured yet.\n")
    lg = load_json("legs.json")
    parts.append(legs.render(lg) if lg else "## One leg in milliseconds (issue 9)\n\nNot measured yet.\n")
    ms = load_json("mga_speed.json")
    parts.append(mga_speed.render(ms) if ms else "## The batched MGA: all pairs side by side (issue 9)\n\n"
                 "Not measured yet.\n")
    mg = load_json("many_goals.json")
    parts.append(many_goals.render(mg) if mg else "## Hundreds to thousands of goals (issue 10)\n\nNot measured yet.\n")
    r = load_json("replan.json")
    parts.append(replan.render(r) if r else "## Replanning after small changes: the leg cache (issue 13)\n\n"
                 "Not measured yet.\n")
    fl = load_json("fleet.json")
    parts.append(fleet.render(fl) if fl else "## Fleets: k robots share the goals (issue 22)\n\nNot measured yet.\n")
    lk = load_json("lk_side.json")
    parts.append(lk_side.render(lk) if lk else "## The Lin-Kernighan move against main's (issue 22, item 4)\n\n"
                 "Not measured yet.\n")
    dn = load_json("dense.json")
    parts.append(dense.render(dn) if dn else "## Exact in dense clutter, fast in big scenes (issue 21)\n\n"
                 "Not measured yet.\n")
    for sec in NODE_SECTIONS:
        parts.append(render_script_section(sec))
    m = load_json("meshes.json")
    parts.append(meshes.render(m) if m else "## Meshes (issue 12)\n\nNot measured yet.\n")
    mb = load_json("meshes_buildings.json")
    parts.append(meshes.render(mb) if mb else "## Meshes: buildings (issue 19)\n\nNot measured yet.\n")
    mr = load_json("mesh_growth.json")
    parts.append(mesh_radius.render_growth(mr) if mr else "## Meshes: the robot radius (issue 19)\n\n"
                 "Not measured yet.\n")
    mo = load_json("mesh_ompl.json")
    parts.append(mesh_radius.render_ompl(mo) if mo else "## Meshes: the building against OMPL (issue 19)\n\n"
                 "Not measured yet.\n")
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small smoke run of every section")
    ap.add_argument("--only", default="", help=f"comma list of sections to re-measure: {', '.join(SECTIONS)}")
    ap.add_argument("--render", action="store_true", help="measure nothing, only rebuild the markdown")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    ap.add_argument("--ompl-pairs", type=int, default=None, help="blocked pairs per scene for vs_ompl")
    ap.add_argument("--scaling-limit", type=float, default=120.0, help="skip scaling points beyond this [s]")
    args = ap.parse_args(argv)
    todo = [] if args.render else (args.only.split(",") if args.only else list(SECTIONS))
    bad = [s for s in todo if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {bad}; choose from {SECTIONS}")
    t0 = time.perf_counter()
    for sec in todo:
        ts = time.perf_counter()
        log(f"run_all: section {sec}")
        try:
            _run_section(sec, args)
        except Exception:  # noqa: BLE001 - one broken section must not end the run
            import traceback

            tb = traceback.format_exc()
            log(f"run_all: section {sec} FAILED after {time.perf_counter() - ts:.0f} s:\n{tb}")
            _note_failure(sec, tb)
            continue
        _note_failure(sec, None)
        name = {"layout": "layout.json", "pairwise": "pairwise.json", "tour": "tour_meta.json", "ompl": "vs_ompl.json",
                "scaling": "scaling.json", "kernels": "kernels.json", "legs": "legs.json",
                "mga_speed": "mga_speed.json", "meshes": "meshes.json", "many_goals": "many_goals.json",
                "replan": "replan.json", "fleet": "fleet.json", "lk": "lk_side.json", "dense": "dense.json",
                "mesh_buildings": "meshes_buildings.json", "mesh_growth": "mesh_growth.json",
                "mesh_ompl": "mesh_ompl.json"}.get(sec, f"{sec}_meta.json")
        data = load_json(name)
        if data is not None:
            data["stamp"]["core_sha_end"] = core_fingerprint()
            data["stamp"]["section_seconds"] = round(time.perf_counter() - ts, 1)
            save_json(name, data)
        log(f"run_all: section {sec} took {time.perf_counter() - ts:.0f} s")
    Path(args.out).write_text(render_all())
    log(f"run_all: wrote {args.out} ({time.perf_counter() - t0:.0f} s)")
    return 0


FAILURES = "run_all_failures.json"


def _note_failure(sec: str, tb: str | None) -> None:
    """Record (or, with ``tb`` None, clear) a section's failure in its last run, so that the
    document says which of its tables are older than that run."""
    failed = load_json(FAILURES) or {}
    if tb is None:
        if sec not in failed:
            return
        failed.pop(sec)
    else:
        st = machine_stamp()
        failed[sec] = {"date": st["date"], "core_sha": st.get("core_sha"), "traceback": tb[-3000:]}
    save_json(FAILURES, failed)


def _run_section(sec: str, args: argparse.Namespace) -> None:
    """Measure one section and save its raw results."""
    if sec == "layout":
        save_json("layout.json", layout.run(repeats=1 if args.quick else 3))
    elif sec == "pairwise":
        save_json("pairwise.json", pairwise.run(args.quick))
    elif sec == "tour":
        run_tour(args.quick)
    elif sec == "ompl":
        data = vs_ompl.run(args.quick, args.ompl_pairs)
        save_json("vs_ompl.json", data)
        vs_ompl.plot(data, RESULTS / "vs_ompl.png")
    elif sec == "meshes":
        save_json("meshes.json", meshes.run(args.quick))
    elif sec == "mesh_buildings":
        save_json("meshes_buildings.json", meshes.run(args.quick, buildings_only=True))
    elif sec == "mesh_growth":
        save_json("mesh_growth.json", mesh_radius.run_growth(args.quick))
    elif sec == "mesh_ompl":
        save_json("mesh_ompl.json", mesh_radius.run_ompl(args.quick))
    elif sec == "scaling":
        data = scaling.run(args.quick, args.scaling_limit)
        save_json("scaling.json", data)
        scaling.plot(data)
    elif sec == "kernels":
        save_json("kernels.json", kernels.run(args.quick))
    elif sec == "legs":
        save_json("legs.json", legs.run(args.quick))
    elif sec == "mga_speed":
        save_json("mga_speed.json", mga_speed.run(repeats=1 if args.quick else 3))
    elif sec == "many_goals":
        save_json("many_goals.json", many_goals.run(args.quick))
    elif sec == "replan":
        save_json("replan.json", replan.run(args.quick))
    elif sec == "lk":
        save_json("lk_side.json", lk_side.run(args.quick))
    elif sec == "dense":
        save_json("dense.json", dense.run(repeats=1 if args.quick else 2, quick=args.quick))
    elif sec == "fleet":
        save_json("fleet.json", fleet.run([(3, 50)] if args.quick else [(3, 50), (10, 500, 0), (10, 500, 40)],
                                          5.0 if args.quick else 30.0, seeds=1 if args.quick else 3))
    else:
        run_script_section(sec, args.quick)


if __name__ == "__main__":
    raise SystemExit(main())

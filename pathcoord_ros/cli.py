"""The ``pathcoord`` command line: plan a YAML scene offline, the way the node does.

Commands::

    pathcoord plan SCENE.yaml [--json OUT.json|-] [--plot OUT.png] [--set key=value ...]
                              [--reuse PREVIOUS.json] [--trace-mga I-J ...] [--quiet] [--debug]
    pathcoord params [--yaml] [--all]

``plan`` loads the scene (:func:`pathcoord_ros.core.world.scene.load_scene`), calls the same
pipeline as the node (:func:`pathcoord_ros.core.coordinator.planner.plan`), prints a short summary,
and optionally writes the INTERFACE.md JSON object and a PNG picture. ``--trace-mga``
prints the modified Genetic Algorithm's generations of a goal pair in the layout of the
paper's Tables 1 and 2. ``--reuse PREVIOUS.json`` takes the legs of an earlier ``--json``
result (its ``reuse`` object names the obstacles it was planned among), keeps those that
provably stay shortest after the change (:mod:`pathcoord_ros.core.legs.cache`) and plans
only the others; the answer is the same as planning from scratch. ``params`` lists the
parameter table (names, defaults, ranges, meanings) that ``--set`` and the node's
parameters share. A scene file's optional ``params`` mapping applies too, with ``--set`` taking precedence.

Exit status (docs/INTERFACE.md): 0 on success, 2 on bad input (scene, parameter,
missing file, bad option; the reason in one line on stderr), 1 on any other failure
(planning failed, budget exceeded, a bug; one line on stderr, a traceback with
``--debug``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import textwrap
import traceback
from collections.abc import Mapping, Sequence
from typing import Any, TextIO

from .core.base.errors import InputError, ParameterError, PathcoordError
from .core.base.params import PARAM_SPECS, SPECS, Params, ParamSpec, parse_set_options

PROG = "pathcoord"


class UsageError(InputError):
    """A bad command line (unknown option, missing argument, malformed value)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises instead of printing usage and calling ``sys.exit``.

    So that every bad-input case ends the same way: one line ``pathcoord: error: ...``
    on stderr and exit status 2, and ``main`` can be called in-process by tests.
    """

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Shortest collision-free 3D tour through many goals among convex polyhedral "
                    "obstacles (RCA + modified Genetic Algorithm + Hopfield-Tank TSP).",
        epilog="Exit status: 0 success, 2 bad input, 1 other failure.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("plan", help="plan the closed tour of a scene file",
                       description="Plan the closed tour of a YAML scene file and print a summary.")
    p.add_argument("scene", metavar="SCENE.yaml", nargs="?", help="scene file (see INTERFACE.md)")
    p.add_argument("--json", metavar="OUT.json", dest="json_out",
                   help="write the plan as one JSON object to this file ('-' = stdout; the summary "
                        "then goes to stderr)")
    p.add_argument("--plot", metavar="OUT.png", dest="plot_out",
                   help="draw the obstacles, goals and tour (3D view and top view) into a PNG")
    p.add_argument("--set", metavar="KEY=VALUE", dest="set_items", nargs="+", action="extend",
                   default=[], help="override a parameter (names as in 'pathcoord params'); repeatable")
    p.add_argument("--reuse", metavar="PREVIOUS.json", dest="reuse",
                   help="reuse the legs of an earlier --json result of this scene after a change "
                        "(obstacles moved, added or removed; goals added or removed): only the legs the "
                        "change can affect are planned")
    p.add_argument("--trace-mga", metavar="I-J", dest="trace_pairs", nargs="+", action="extend",
                   default=[], help="print every MGA generation of the path between goals I and J "
                                    "(as the paper's Tables 1-2); with a start, index n is the start")
    p.add_argument("--all-pairs", dest="all_pairs", action="store_true",
                   help="plan the legs between every pair of goals (same as --set planning.pairs=all; "
                        "default: only the legs the tour search needs)")
    p.add_argument("--title", help="title of the plot (default: scene name and tour length)")
    p.add_argument("-q", "--quiet", action="store_true", help="do not print the summary")
    p.add_argument("--debug", action="store_true", help="print tracebacks on failure")

    q = sub.add_parser("params", help="list the parameters, their defaults, ranges and meanings",
                       description="List the planner's parameters (the names --set and the node use).")
    q.add_argument("--yaml", action="store_true",
                   help="print a node parameters file (ros__parameters) with every default instead")
    q.add_argument("--all", action="store_true", help="include node-only parameters in the table")
    q.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    return parser


# ----------------------------------------------------------------------------- helpers


def _parse_pair(text: str) -> tuple[int, int]:
    """``"I-J"`` (also ``I,J`` or ``I:J``) -> ``(min, max)``; raises UsageError."""
    for sep in ("-", ",", ":"):
        if sep in text:
            a, _, b = text.partition(sep)
            break
    else:
        raise UsageError(f"--trace-mga expects a goal pair I-J, got {text!r}")
    try:
        i, j = int(a), int(b)
    except ValueError:
        raise UsageError(f"--trace-mga expects a goal pair I-J of integers, got {text!r}") from None
    if i < 0 or j < 0 or i == j:
        raise UsageError(f"--trace-mga pair {text!r} must name two different non-negative indices")
    return (min(i, j), max(i, j))


def _check_output_path(path: str | None, option: str) -> None:
    """Fail fast (before planning) when an output file could not be written."""
    if path is None or path == "-":
        return
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise UsageError(f"{option} {path!r}: directory {parent!r} does not exist")
    if os.path.isdir(path):
        raise UsageError(f"{option} {path!r} is a directory")


def _range_text(spec: ParamSpec) -> str:
    if spec.choices is not None:
        return "|".join(spec.choices)
    if spec.type is bool:
        return "true|false"
    if spec.low is None and spec.high is None:
        return "-"

    def fmt(v: float | None) -> str:
        if v is None:
            return ""
        if spec.type is int or float(v).is_integer() and abs(v) < 1e7:
            return str(int(v))
        return f"{v:g}"

    return f"[{fmt(spec.low)}, {fmt(spec.high)}]"


def _default_text(spec: ParamSpec) -> str:
    v = spec.default
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def format_params_table(include_node_only: bool = False, width: int | None = None) -> str:
    """The parameter table as aligned text: name, type, default, range, description.

    Descriptions wrap at ``width`` columns (default: the terminal's width).
    """
    specs = [s for s in PARAM_SPECS if include_node_only or not s.node_only]
    rows = [(s.name + (" (node)" if s.node_only else ""), s.type.__name__, _default_text(s),
             _range_text(s), s.description) for s in specs]
    head = ("name", "type", "default", "range", "description")
    widths = [max(len(r[k]) for r in [head, *rows]) for k in range(4)]
    indent = sum(widths) + 2 * len(widths)
    width = max(indent + 30, width or shutil.get_terminal_size((120, 24)).columns)
    lines = ["  ".join(h.ljust(w) for h, w in zip(head[:4], widths)) + "  " + head[4]]
    lines.append("  ".join("-" * w for w in widths) + "  " + "-" * len(head[4]))
    for r in rows:
        desc = textwrap.wrap(r[4], width - indent) or [""]
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + "  " + desc[0])
        lines.extend(" " * indent + d for d in desc[1:])
    return "\n".join(lines)


def _yaml_float(v: float) -> str:
    """A float that YAML 1.1 (PyYAML, rcl) reads back as a double: ``1.0e-12``, not ``1e-12``."""
    text = repr(float(v))
    mant, e, exp = text.partition("e")
    if "." not in mant:
        mant += ".0"
    return mant + (e + exp if e else "")


def format_params_yaml(node_name: str = "/**/path_coordinator") -> str:
    """A node ``--params-file`` with every default, nested by the dotted names. The default
    key ``/**/path_coordinator`` matches the node in any namespace."""
    tree: dict[str, Any] = {}
    for s in PARAM_SPECS:
        node = tree
        *parents, leaf = s.name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = s

    out = [f"{node_name}:", "  ros__parameters:"]

    def emit(node: Mapping[str, Any], indent: int) -> None:
        pad = " " * indent
        for key, val in node.items():
            if isinstance(val, ParamSpec):
                v = val.default
                if isinstance(v, str):
                    text = json.dumps(v)
                elif isinstance(v, float):
                    text = _yaml_float(v)
                else:
                    text = _default_text(val)
                out.append(f"{pad}# {val.description} Range: {_range_text(val)}.")
                out.append(f"{pad}{key}: {text}")
            else:
                out.append(f"{pad}{key}:")
                emit(val, indent + 2)

    emit(tree, 4)
    return "\n".join(out)


def _fmt_distance(d: Any) -> str:
    """Distance in the paper's style (``1.599E+01``); 'collides' for an infeasible path."""
    try:
        x = float(d)
    except (TypeError, ValueError):
        return "collides"
    if not math.isfinite(x):
        return "collides"
    return f"{x:.3E}"


def _fmt_fitness(f: Any) -> str:
    try:
        x = float(f)
    except (TypeError, ValueError):
        return "0%"
    if not math.isfinite(x):
        return "0%"
    return f"{x:.0f}%"


def format_mga_generation(pair: tuple[int, int], record: Any, position: int = 0,
                          show_edges: bool = True) -> str:
    """One MGA generation as a table in the layout of the paper's Tables 1-2.

    ``record`` is ``{"generation": g, "rows": [...], "candidate_edges": [...]}`` (a bare
    list of rows is accepted too); each row has ``index``, ``parents``, ``locus``,
    ``bits``, ``distance`` (inf when the chromosome's path collides) and ``fitness`` [%].
    ``show_edges`` adds the legend of the candidate edges (bit k = edge e<k>).
    """
    if isinstance(record, Mapping):
        g = record.get("generation", position)
        rows = list(record.get("rows", []))
        edges = list(record.get("candidate_edges", []) or [])
    else:
        g, rows, edges = position, list(record), []
    i, j = pair
    lines = [f"pair {i}-{j}: generation {g}"
             + (f" ({len(edges)} candidate edges)" if edges else "")]
    if edges and show_edges:
        lines.append("  edges (bit order): " + ", ".join(
            f"e{k + 1}={lab}" for k, lab in enumerate(str(e) for e in edges)))
    table: list[tuple[str, ...]] = [("#", "parents", "loc.", "edges", "distance", "fitness")]
    for r, row in enumerate(rows, start=1):
        get = row.get if isinstance(row, Mapping) else (lambda k, d=None: d)
        parents = get("parents", (0, 0))
        try:
            pa = f"({int(parents[0])}, {int(parents[1])})"
        except (TypeError, ValueError, IndexError):
            pa = str(parents)
        bits = get("bits", "")
        if not isinstance(bits, str):
            bits = "".join("1" if b else "0" for b in bits)
        table.append((str(get("index", r)), pa, str(get("locus", 0)), bits,
                      _fmt_distance(get("distance")), _fmt_fitness(get("fitness"))))
    widths = [max(len(t[k]) for t in table) for k in range(6)]
    right = (True, False, True, False, True, True)
    for t in table:
        cells = [c.rjust(w) if rj else c.ljust(w) for c, w, rj in zip(t, widths, right)]
        lines.append("  " + "  ".join(cells).rstrip())
    return "\n".join(lines)


def format_mga_trace(pair: tuple[int, int], records: Sequence[Any]) -> str:
    """All recorded generations of one pair (or a note saying why there are none)."""
    i, j = pair
    if not records:
        return (f"pair {i}-{j}: no MGA generations recorded (the goals see each other, "
                f"or the pair was solved without the MGA)")
    # the candidate-edge legend once, and again only if a generation's edges differ
    blocks, last_edges = [], None
    for k, rec in enumerate(records):
        edges = rec.get("candidate_edges") if isinstance(rec, Mapping) else None
        blocks.append(format_mga_generation(pair, rec, k, show_edges=edges != last_edges))
        last_edges = edges
    return "\n\n".join(blocks)


# ----------------------------------------------------------------------------- commands


def _cmd_params(args: argparse.Namespace, out: TextIO) -> int:
    text = format_params_yaml() if args.yaml else format_params_table(include_node_only=args.all)
    print(text, file=out)
    return 0


def _apply_scene_overrides(scene: Any, values: Mapping[str, Any]) -> Any:
    """Let ``--set robot_radius=`` / ``--set frame_id=`` override the scene file's values.

    The scene file is otherwise the authority for both. An override rebuilds the scene
    through :func:`~pathcoord_ros.core.world.scene.scene_from_parts`, so that goals and the
    start are validated again against the obstacles grown by the new radius.
    """
    changes = {k: values[k] for k in ("robot_radius", "frame_id") if k in values}
    if not changes or all(getattr(scene, k, None) == v for k, v in changes.items()):
        return scene
    from .core.world.scene import scene_from_parts

    new = scene_from_parts(frame_id=changes.get("frame_id", scene.frame_id),
                           robot_radius=float(changes.get("robot_radius", scene.robot_radius)),
                           obstacles=list(scene.obstacles), goals=scene.goals, start=scene.start,
                           meshes=getattr(scene, "meshes", None))
    for w in getattr(scene, "warnings", []) or []:
        if w not in new.warnings:
            new.warnings.append(w)
    if getattr(scene, "source", None) is not None and getattr(new, "source", None) is None:
        try:
            new.source = scene.source
        except AttributeError:  # pragma: no cover - a frozen scene type
            pass
    return new


def _cmd_plan(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """``pathcoord plan``: the scene and parameters from the arguments, the plan, its outputs."""
    scene, params, pairs, cache, fleet = _plan_inputs(args)
    if fleet is not None:
        return _plan_fleet(args, scene, fleet, params, out, err)
    from .core.coordinator.planner import plan
    from .core.coordinator.warmup import load_kernels

    trace: dict[tuple[int, int], list] | None = {p: [] for p in pairs} if pairs else None
    t_kernels = load_kernels()   # start-up work of the process, timed apart from the plan
    result = plan(scene, params, trace=trace, cache=cache)

    # Where the human-readable text goes: stdout, unless stdout carries the JSON.
    text_out = err if args.json_out == "-" else out
    if trace:
        for p in pairs:
            print(format_mga_trace(p, trace.get(p, [])), file=text_out)
            print(file=text_out)
    _write_outputs(args, result, scene, params, t_kernels, out)
    if not args.quiet:
        print(result.summary(), file=text_out)
        if args.json_out and args.json_out != "-":
            print(f"wrote {args.json_out}", file=text_out)
        if args.plot_out:
            print(f"wrote {args.plot_out}", file=text_out)
    return 0


def _plan_inputs(args: argparse.Namespace) -> tuple[Any, Params, list[tuple[int, int]], Any, Any]:
    """The scene, the parameters (``--set`` over the scene file's), the ``--trace-mga``
    pairs, the ``--reuse`` leg cache and the fleet (a scene with ``robots:``, else None)
    of ``pathcoord plan``'s arguments, every bad one refused before any planning."""
    # "pathcoord plan --set a=1 scene.yaml": --set swallowed the scene; give it back.
    if args.scene is None and args.set_items and "=" not in args.set_items[-1]:
        args.scene = args.set_items.pop()
    if args.scene is None:
        raise UsageError("plan: the following arguments are required: SCENE.yaml "
                         f"(see '{PROG} plan --help')")
    if not os.path.exists(args.scene):
        raise InputError(f"scene file {args.scene!r} does not exist")
    if os.path.isdir(args.scene):
        raise InputError(f"scene file {args.scene!r} is a directory")
    _check_output_path(args.json_out, "--json")
    _check_output_path(args.plot_out, "--plot")
    cache = _load_reuse(args.reuse) if args.reuse is not None else None
    if args.plot_out == "-":
        raise UsageError("--plot needs a file name, not '-'")
    values = parse_set_options(args.set_items)
    if args.all_pairs:
        values["planning.pairs"] = "all"
    unknown_node = [k for k in values if SPECS[k].node_only]
    if unknown_node:
        raise ParameterError(f"parameter {unknown_node[0]!r} is node-only; it has no meaning in "
                             f"'{PROG} plan'")
    pairs = [_parse_pair(t) for t in args.trace_pairs]
    scene, fleet = _read_scene(args.scene, values)
    if fleet is not None and (pairs or cache is not None):
        raise UsageError("--trace-mga and --reuse apply to one robot's plan, not to a scene with robots")
    # Parameter values the scene file carries (e.g. a scene the node saved after a failed
    # verification) apply unless --set gives the same name.
    values = {**getattr(scene, "params", {}), **values}
    # The scene file gives frame_id and robot_radius unless --set overrides them.
    scene = _apply_scene_overrides(scene, values)
    if "frame_id" not in values and getattr(scene, "frame_id", None):
        values["frame_id"] = scene.frame_id
    if "robot_radius" not in values and getattr(scene, "robot_radius", None) is not None:
        values["robot_radius"] = float(scene.robot_radius)
    params = Params(values)
    n = len(scene.goals)
    top = n if getattr(scene, "start", None) is not None else n - 1
    for i, j in pairs:
        if j > top:
            what = f"goals 0..{n - 1}" + (f" and the start {n}" if top == n else "")
            raise UsageError(f"--trace-mga {i}-{j}: the scene has {what}")
    return scene, params, pairs, cache, fleet


def _read_scene(path: str, values: dict[str, Any]) -> tuple[Any, Any]:
    """The scene file (``--set mesh.*`` decides how meshes split) and its fleet (None
    unless it names ``robots:``); malformed YAML is bad input, whoever reports it."""
    try:
        import yaml  # only to recognise a parse error that escaped the scene loader
        yaml_error: tuple[type[BaseException], ...] = (yaml.YAMLError,)
    except ImportError:  # pragma: no cover
        yaml_error = ()
    from .core.world.scene import load_scene

    try:
        scene = load_scene(path, options=values)
        return scene, scene.fleet
    except yaml_error as exc:
        raise InputError(f"scene file {path!r} is not valid YAML: {' '.join(str(exc).split())}") from exc


def _write_outputs(args: argparse.Namespace, result: Any, scene: Any, params: Params, t_kernels: float,
                   out: TextIO) -> None:
    """``--json`` (a file or stdout) and ``--plot``; the result is serialised only for
    them (written straight from its arrays by ``PlanResult.write_json``)."""
    from .core.coordinator.result import jsonable

    extra = {"scene_file": os.path.abspath(args.scene), "params": jsonable(dict(params))}
    if args.json_out == "-":
        result.write_json(out, extra=extra, timing={"kernels": t_kernels})
        out.write("\n")
        out.flush()
    elif args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as fh:
            result.write_json(fh, extra=extra, timing={"kernels": t_kernels})
            fh.write("\n")
    if args.plot_out:
        from .plot import plot_plan

        plot_plan(result.to_json(), scene, args.plot_out, title=args.title)


def _plan_fleet(args: argparse.Namespace, scene: Any, fleet: Any, params: Params, out: TextIO,
                err: TextIO) -> int:
    """``pathcoord plan`` on a scene with robots: the fleet plan, its JSON (``robot_tours``,
    ``makespan``, ``total_length``) and its plot (one colour per robot)."""
    from .core.base.termination import Termination
    from .core.coordinator.fleet import plan_fleet
    from .core.coordinator.warmup import load_kernels

    t_kernels = load_kernels()
    budget = params["planning.time_budget"]
    result = plan_fleet(scene, fleet, params, Termination.after(budget if budget > 0 else None))
    _write_outputs(args, result, scene, params, t_kernels, out)
    if not args.quiet:
        text_out = err if args.json_out == "-" else out
        lines = [f"fleet of {len(result.tours)} robots, {len(scene.goals)} goals, objective "
                 f"{result.objective}: makespan {result.makespan:.6f}, total {result.total_length:.6f}"]
        lines += [f"  {t.robot}: {len(t.order)} goals, length {t.length:.6f}, order {t.order}"
                  for t in result.tours]
        print("\n".join(lines), file=text_out)
    return 0


def _load_reuse(path: str) -> Any:
    """The :class:`~pathcoord_ros.core.legs.cache.LegCache` of an earlier ``--json`` result
    (``--reuse``); InputError (exit 2) when the file is missing or not such a result."""
    if path == "-" or not os.path.isfile(path):
        raise InputError(f"--reuse {path!r}: no such file")
    try:
        with open(path, encoding="utf-8") as fh:
            obj = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"--reuse {path!r} is not a readable JSON file: {e}") from None
    from .core.legs.cache import LegCache

    return LegCache.from_plan_json(obj, what=f"--reuse {path!r}")


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return msg or type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pathcoord`` console script; returns the exit status."""
    out, err = sys.stdout, sys.stderr
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        try:
            args = _build_parser().parse_args(argv)
        except SystemExit as exc:  # --help / --version: argparse already printed
            return int(exc.code or 0) if not isinstance(exc.code, str) else 2
        if args.command == "params":
            return _cmd_params(args, out)
        return _cmd_plan(args, out, err)
    except InputError as exc:
        if debug:
            traceback.print_exc(file=err)
        print(f"{PROG}: error: {_one_line(exc)}", file=err)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: error: interrupted", file=err)
        return 130
    except BrokenPipeError:  # "pathcoord plan ... | head": the reader went away
        try:
            sys.stdout = open(os.devnull, "w")  # silence the flush at exit
        except OSError:
            pass
        return 1
    except PathcoordError as exc:  # planning failed on purpose (unreachable, budget, ...)
        if debug:
            traceback.print_exc(file=err)
        print(f"{PROG}: error: {_one_line(exc)}", file=err)
        return 1
    except Exception as exc:  # the CLI's promise: one line, exit 1
        if debug:
            traceback.print_exc(file=err)
        print(f"{PROG}: error: {type(exc).__name__}: {_one_line(exc)} (unexpected; rerun with --debug "
              f"for a traceback)", file=err)
        return 1

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

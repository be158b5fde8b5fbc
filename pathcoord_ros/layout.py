"""The package's layout read from its own source: rooms, import arrows, cycles, long functions.

``python -m pathcoord_ros.layout`` (or ``scripts/layout.sh``) prints the rooms of the core
with their modules, the import arrows between rooms, every import cycle between modules
(none is allowed), every arrow from a lower room to a higher one (none is allowed) and the
longest functions that are not compiled kernels. ``test/test_layout.py`` fails on what this
reports as a violation, so the layout stays what docs/ARCHITECTURE.md says.

Imports are read with :mod:`ast`, not by importing: every ``import`` and ``from ... import``
statement counts, also those inside functions and under ``if TYPE_CHECKING:`` (a type
that comes from a higher room is a dependency on it too).
"""

from __future__ import annotations

import argparse
import ast
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "pathcoord_ros"
ROOT = Path(__file__).resolve().parent

#: The rooms of the core, lowest first: a module may import its own room and lower ones.
#: ``tour`` does not need the world or the legs (it works on a length matrix), so it
#: ranks with them, not above: the order below is the only one lower rooms must respect.
CORE_ROOMS: tuple[str, ...] = ("base", "datastructures", "world", "legs", "tour", "coordinator")
#: Rooms that may not import each other although neither is higher (independent strategies).
INDEPENDENT: frozenset[frozenset[str]] = frozenset({frozenset({"tour", "world"}), frozenset({"tour", "legs"})})
#: The layers around the core: the core never imports them.
OUTER: tuple[str, ...] = ("ros", "cli", "plot", "layout")


@dataclass(frozen=True)
class Function:
    """A function (or method) and its length in source lines."""

    module: str
    name: str
    lines: int
    compiled: bool


def module_name(path: Path, root: Path = ROOT) -> str:
    """``pathcoord_ros/core/legs/mga.py`` -> ``pathcoord_ros.core.legs.mga``."""
    rel = path.relative_to(root.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the package by dotted name."""
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def _resolve(current: str, is_package: bool, level: int, target: str | None) -> str:
    base = current.split(".")
    if not is_package:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def imports_of(name: str, path: Path, known: Iterable[str]) -> set[str]:
    """The package's modules that module ``name`` imports (its own package excluded)."""
    known = set(known)
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = _resolve(name, is_pkg, node.level, node.module) if node.level else (node.module or "")
            targets = [f"{mod}.{a.name}" for a in node.names] + [mod]
        else:
            continue
        for t in targets:  # the longest known module the name refers to
            parts = t.split(".")
            for k in range(len(parts), 0, -1):
                cand = ".".join(parts[:k])
                if cand in known:
                    found.add(cand)
                    break
    found.discard(name)
    # the packages above a module are imported with it anyway: not arrows of their own
    return {m for m in found if not name.startswith(m + ".")}


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the package's modules it imports."""
    mods = modules(root)
    return {m: imports_of(m, p, mods) for m, p in mods.items()}


def room_of(module: str) -> str:
    """The room of a module: ``core.<room>`` for the core, else its top-level name."""
    parts = module.split(".")
    if len(parts) >= 3 and parts[1] == "core":
        return parts[2]
    if len(parts) >= 2:
        return parts[1]
    return ""


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected set of more than one module (Tarjan), each as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def violations(graph: dict[str, set[str]]) -> list[str]:
    """Arrows the layout forbids: a lower core room importing a higher one, two independent
    rooms importing each other, the core importing the outer layers or ROS."""
    rank = {r: k for k, r in enumerate(CORE_ROOMS)}
    bad: list[str] = []
    for a, targets in sorted(graph.items()):
        ra = room_of(a)
        in_core = a.startswith(f"{PACKAGE}.core.") or a == f"{PACKAGE}.core"
        for b in sorted(targets):
            rb = room_of(b)
            b_core = b.startswith(f"{PACKAGE}.core.")
            if in_core and not b_core and b != f"{PACKAGE}.core":
                bad.append(f"{a} -> {b}: the core imports an outer layer")
            elif in_core and b_core and ra in rank and rb in rank:
                if frozenset({ra, rb}) in INDEPENDENT:
                    bad.append(f"{a} -> {b}: rooms {ra!r} and {rb!r} are independent")
                elif rank[rb] > rank[ra]:
                    bad.append(f"{a} -> {b}: room {ra!r} imports the higher room {rb!r}")
    return bad


def ros_imports_in_core(root: Path = ROOT) -> list[str]:
    """Core modules that import rclpy or any ROS message package (the core knows no ROS)."""
    ros = ("rclpy", "rosidl", "builtin_interfaces", "geometry_msgs", "nav_msgs", "visualization_msgs",
           "std_msgs", "pathcoord_interfaces", "tf2_ros", "bondpy")
    bad = []
    for m, p in modules(root).items():
        if not m.startswith(f"{PACKAGE}.core"):
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            bad += [f"{m} imports {n}" for n in names if n.split(".")[0] in ros]
    return bad


def functions(root: Path = ROOT) -> list[Function]:
    """Every function and method of the package with its length; ``compiled`` for numba
    kernels (decorated with ``njit`` / ``jit`` / ``vectorize``)."""
    out = []
    for m, p in modules(root).items():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                deco = " ".join(ast.unparse(d) for d in node.decorator_list)
                compiled = any(k in deco for k in ("njit", "jit", "vectorize"))
                out.append(Function(m, node.name, node.end_lineno - node.lineno + 1, compiled))
    return sorted(out, key=lambda f: -f.lines)


def report(root: Path = ROOT, longest: int = 12) -> str:
    """The text ``python -m pathcoord_ros.layout`` prints."""
    graph = import_graph(root)
    mods = modules(root)
    lines = ["Rooms of pathcoord_ros.core (lowest first) and their modules:"]
    for r in CORE_ROOMS:
        ms = sorted(m.rsplit(".", 1)[-1] for m in mods if m.startswith(f"{PACKAGE}.core.{r}."))
        n_lines = sum(len(mods[m].read_text().splitlines()) for m in mods if m.startswith(f"{PACKAGE}.core.{r}"))
        lines.append(f"  {r:<15} {n_lines:>6} lines  {' '.join(ms)}")
    lines.append("Outer layers: " + ", ".join(sorted({room_of(m) for m in mods if not m.startswith(
        f"{PACKAGE}.core") and room_of(m)})))
    arrows: dict[tuple[str, str], int] = {}
    for a, targets in graph.items():
        for b in targets:
            ra, rb = room_of(a), room_of(b)
            if ra != rb:
                arrows[(ra, rb)] = arrows.get((ra, rb), 0) + 1
    lines.append("Import arrows between rooms (count of module imports):")
    for (ra, rb), k in sorted(arrows.items()):
        lines.append(f"  {ra:>13} -> {rb:<13} {k}")
    n_arrows = sum(len(t) for t in graph.values())
    cyc = cycles(graph)
    bad = violations(graph) + ros_imports_in_core(root)
    lines.append(f"Modules: {len(mods)}, import arrows: {n_arrows}, cycles: {len(cyc)}, violations: {len(bad)}")
    lines += [f"  cycle: {' <-> '.join(c)}" for c in cyc]
    lines += [f"  violation: {v}" for v in bad]
    fs = [f for f in functions(root) if not f.compiled][:longest]
    lines.append(f"Longest functions that are not compiled kernels (top {longest}):")
    lines += [f"  {f.lines:>4}  {f.module}.{f.name}" for f in fs]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the report; exit 1 when there is a cycle or a forbidden arrow."""
    ap = argparse.ArgumentParser(prog="python -m pathcoord_ros.layout", description=__doc__.split("\n\n")[0])
    ap.add_argument("--longest", type=int, default=12, help="how many of the longest functions to list")
    args = ap.parse_args(argv)
    print(report(longest=args.longest))
    graph = import_graph()
    return 1 if cycles(graph) or violations(graph) or ros_imports_in_core() else 0


if __name__ == "__main__":
    raise SystemExit(main())

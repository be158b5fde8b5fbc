"""A picture of a plan: obstacles, numbered goals, the closed tour and the other paths.

:func:`plot_plan` draws the ``pathcoord plan --json`` object (or the ``to_json()`` dict
of a :class:`~pathcoord_ros.core.coordinator.planner.PlanResult`) into a PNG with two panels:

- left, a 3D view: obstacles as translucent triangle meshes with dark edges, goals
  labelled ``index`` with their visit number, the start, the closed tour as a thick line
  and the pairwise paths that are not on the tour as thin faint lines;
- right, the top view (x-y) of the same, which survives being printed on paper: obstacle
  footprints (convex hulls of the projected vertices), the tour with direction arrows.

A fleet plan (``robot_tours`` in the result) is drawn with one colour per robot: its
tour, its start (a star with the robot's name) and the labels of the goals it visits.

Matplotlib is imported inside the function and drawn on an Agg canvas
(``matplotlib.figure.Figure`` + ``FigureCanvasAgg``): headless, no global backend switch,
nothing at import time, so the planning core and the node never pull in matplotlib.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

_OBSTACLE_COLOURS = ("#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3", "#937860",
                     "#DA8BC3", "#8C8C8C", "#CCB974", "#64B5CD")
_TOUR_COLOUR = "#D62728"
_GOAL_COLOUR = "#1F1F1F"
_START_COLOUR = "#2CA02C"
_OTHER_COLOUR = "#7F7F7F"
_ROBOT_COLOURS = ("#D62728", "#1F77B4", "#2CA02C", "#9467BD", "#FF7F0E", "#17BECF", "#8C564B",
                  "#E377C2", "#BCBD22", "#393B79")


def _hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2D points, counter-clockwise (Andrew's monotone chain).

    Used for an obstacle's footprint in the top view: the projection of a convex
    polyhedron is the convex hull of its projected vertices.
    """
    pts = np.unique(np.round(np.asarray(points, float), 12), axis=0)
    if len(pts) < 3:
        return pts
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _as_points(value: Any) -> np.ndarray | None:
    """``value`` as an (m, 3) float array, or None when absent/empty/malformed."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] != 3:
        return None
    return arr


def _tour_pairs(order: Sequence[int], has_start: bool, is_open: bool = False) -> set[tuple[int, int]]:
    """The goal pairs ``(i, j)``, ``i < j``, that are legs of the tour (closed unless
    ``is_open``)."""
    legs = list(zip(order[:-1], order[1:]))
    if not has_start and not is_open and len(order) > 1:
        legs.append((order[-1], order[0]))  # closing leg; with a start it runs via the start
    return {(min(a, b), max(a, b)) for a, b in legs}


def _obstacle_meshes(scene: Any) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray | None]]:
    """``(name, vertices, triangles, edge_segments)`` of every obstacle of ``scene``."""
    out = []
    for k, ob in enumerate(getattr(scene, "obstacles", None) or []):
        verts = np.asarray(ob.vertices, float)
        tris = getattr(ob, "triangles", None)
        tris = np.asarray(tris, int) if tris is not None else np.zeros((0, 3), int)
        edges = getattr(ob, "edge_segments", None)
        edges = np.asarray(edges, float) if edges is not None else None
        out.append((str(getattr(ob, "name", f"obstacle {k}")), verts, tris, edges))
    return out


def _mpl() -> dict[str, Any]:
    """The matplotlib pieces, imported on first use (headless Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    return {"Canvas": FigureCanvasAgg, "LineCollection": LineCollection, "PolyCollection": PolyCollection,
            "Figure": Figure, "Line2D": Line2D, "Patch": Patch, "MaxNLocator": MaxNLocator,
            "Line3DCollection": Line3DCollection, "Poly3DCollection": Poly3DCollection}


def _tours(result: Mapping[str, Any], start: np.ndarray | None) -> list[dict[str, Any]]:
    """What to draw per robot: name, colour, path, visiting order, start, length, label.
    One entry for a single tour; one per robot for a fleet (``robot_tours``)."""
    fleet = result.get("robot_tours")
    if fleet:
        out = []
        for k, t in enumerate(fleet):
            path = _as_points(t.get("path"))
            out.append({"name": str(t.get("robot", f"robot{k}")), "colour": _ROBOT_COLOURS[k % len(_ROBOT_COLOURS)],
                        "path": path, "order": [int(i) for i in t.get("order") or []],
                        "start": None if path is None else path[:1], "length": t.get("length")})
        return out
    kind = "open tour" if result.get("open") else "closed tour"
    return [{"name": kind, "colour": _TOUR_COLOUR, "path": _as_points(result.get("tour_path")),
             "order": [int(i) for i in (result.get("order") or [])], "start": start,
             "length": result.get("tour_length")}]


def _other_paths(result: Mapping[str, Any], order: list[int], has_start: bool) -> list[np.ndarray]:
    """The pairwise paths of the result that are no leg of the tour."""
    on_tour = _tour_pairs(order, has_start, bool(result.get("open", False)))
    out: list[np.ndarray] = []
    for key, pts in sorted((result.get("pair_paths") or {}).items()):
        try:
            i, j = (int(t) for t in str(key).split("-"))
        except ValueError:
            continue
        arr = _as_points(pts)
        if arr is not None and (min(i, j), max(i, j)) not in on_tour:
            out.append(arr)
    return out


def _draw_obstacles(mpl: dict[str, Any], ax3: Any, ax2: Any, meshes: list, legend: list) -> None:
    for k, (name, verts, tris, edges) in enumerate(meshes):
        colour = _OBSTACLE_COLOURS[k % len(_OBSTACLE_COLOURS)]
        if len(tris):
            ax3.add_collection3d(mpl["Poly3DCollection"](verts[tris], facecolors=colour, edgecolors="none",
                                                         alpha=0.16))
        if edges is not None and len(edges):
            ax3.add_collection3d(mpl["Line3DCollection"](edges, colors=colour, linewidths=0.9, alpha=0.85))
        if len(verts) >= 3:
            hull = _hull_2d(verts[:, :2])
            if len(hull) >= 3:
                ax2.add_collection(mpl["PolyCollection"]([hull], facecolors=colour, edgecolors=colour,
                                                         alpha=0.22, linewidths=1.2, zorder=1))
                c2 = hull.mean(axis=0)
                if len(meshes) <= 30:
                    ax2.text(c2[0], c2[1], name, ha="center", va="center", fontsize=7.5, color=colour,
                             alpha=0.95, zorder=2, fontstyle="italic")
    if meshes:
        legend.append(mpl["Patch"](facecolor=_OBSTACLE_COLOURS[0], alpha=0.3, label=f"obstacles ({len(meshes)})"))


def _draw_other_paths(mpl: dict[str, Any], ax3: Any, ax2: Any, paths: list[np.ndarray], legend: list) -> None:
    if not paths:
        return
    ax3.add_collection3d(mpl["Line3DCollection"](paths, colors=_OTHER_COLOUR, linewidths=0.6, alpha=0.35,
                                                 linestyles="-"))
    ax2.add_collection(mpl["LineCollection"]([p[:, :2] for p in paths], colors=_OTHER_COLOUR,
                                             linewidths=0.6, alpha=0.35, zorder=3))
    legend.append(mpl["Line2D"]([], [], color=_OTHER_COLOUR, lw=0.8, alpha=0.6,
                                label=f"other shortest pair paths ({len(paths)})"))


def _draw_tour(mpl: dict[str, Any], ax3: Any, ax2: Any, t: dict[str, Any], span: float, legend: list) -> None:
    """One tour: the thick line in both panels, direction arrows in the top view."""
    tour, colour, length = t["path"], t["colour"], t["length"]
    if tour is None or len(tour) < 2:
        if t["start"] is not None and t["name"] not in ("open tour", "closed tour"):
            legend.append(mpl["Line2D"]([], [], color=colour, lw=2.6, label=f"{t['name']}: no goals"))
        return
    ax3.plot(tour[:, 0], tour[:, 1], tour[:, 2], color=colour, lw=2.6, zorder=10, solid_capstyle="round")
    ax2.plot(tour[:, 0], tour[:, 1], color=colour, lw=2.4, zorder=5, solid_capstyle="round")
    seg = np.diff(tour[:, :2], axis=0)
    seglen = np.hypot(seg[:, 0], seg[:, 1])
    for a, d, s in zip(tour[:-1, :2], seg, seglen):  # arrows where a segment can carry one
        if s > 0.05 * span:
            mid = a + 0.5 * d
            ax2.annotate("", xy=mid + 0.02 * span * d / s, xytext=mid, zorder=6,
                         arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.2, "mutation_scale": 14})
    lab = t["name"] + (f" ({float(length):.4g} m)" if isinstance(length, int | float) else "")
    legend.append(mpl["Line2D"]([], [], color=colour, lw=2.6, label=lab))


def _draw_goals(mpl: dict[str, Any], ax3: Any, ax2: Any, goals: np.ndarray, tours: list[dict[str, Any]],
                span: float, legend: list) -> None:
    """Goals labelled ``index (#visit)``, coloured by the robot that visits them (fleets)."""
    if not len(goals):
        return
    visit: dict[int, tuple[int, str]] = {}
    fleet = len(tours) > 1 or tours[0]["name"] not in ("open tour", "closed tour")
    for t in tours:
        for k, g in enumerate(t["order"]):
            visit[g] = (k + 1, t["colour"] if fleet else _GOAL_COLOUR)
    ax3.scatter(goals[:, 0], goals[:, 1], goals[:, 2], s=34, c=_GOAL_COLOUR, depthshade=False, zorder=20)
    ax2.scatter(goals[:, 0], goals[:, 1], s=34, c=_GOAL_COLOUR, zorder=8)
    off = 0.012 * span
    for i, g in enumerate(goals):
        k, colour = visit.get(i, (None, _GOAL_COLOUR))
        text = f"{i}" + (f" (#{k})" if k is not None else "")
        ax3.text(g[0] + off, g[1] + off, g[2] + off, text, fontsize=8.5, color=colour, zorder=30,
                 fontweight="bold")
        ax2.annotate(text, (g[0], g[1]), xytext=(5, 4), textcoords="offset points", fontsize=8.5,
                     fontweight="bold", color=colour, zorder=9,
                     bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
    legend.append(mpl["Line2D"]([], [], marker="o", ls="", color=_GOAL_COLOUR, label="goal index (#visit number)"))


def _draw_starts(mpl: dict[str, Any], ax3: Any, ax2: Any, tours: list[dict[str, Any]], legend: list) -> None:
    """The start of every tour: a star (in the robot's colour for a fleet, named)."""
    fleet = len(tours) > 1 or tours[0]["name"] not in ("open tour", "closed tour")
    drawn = False
    for t in tours:
        if t["start"] is None:
            continue
        s0 = t["start"][0]
        colour = t["colour"] if fleet else _START_COLOUR
        ax3.scatter([s0[0]], [s0[1]], [s0[2]], s=170, marker="*", c=colour, edgecolors="black",
                    linewidths=0.6, depthshade=False, zorder=25)
        ax2.scatter([s0[0]], [s0[1]], s=190, marker="*", c=colour, edgecolors="black", linewidths=0.6, zorder=10)
        ax2.annotate(t["name"] if fleet else "start", (s0[0], s0[1]), xytext=(7, -11), textcoords="offset points",
                     fontsize=8.5, color=colour, fontweight="bold", zorder=10)
        drawn = True
    if drawn:
        label = "robot starts" if fleet else "start (tour begins and ends here)"
        legend.append(mpl["Line2D"]([], [], marker="*", ms=13, ls="", color=_START_COLOUR,
                                    markeredgecolor="black", label=label))


def _set_axes(mpl: dict[str, Any], ax3: Any, ax2: Any, lo: np.ndarray, hi: np.ndarray, span: float,
              legend: list) -> None:
    """Equal scaling in both panels: each axis spans its own data (at least 15 % of the
    largest span, so a flat scene keeps a readable z axis), a metre as long on every axis."""
    pad = 0.06 * span
    centre = (lo + hi) / 2.0
    half = np.maximum((hi - lo) / 2.0, 0.075 * span) + pad
    ax3.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax3.set_ylim(centre[1] - half[1], centre[1] + half[1])
    ax3.set_zlim(centre[2] - half[2], centre[2] + half[2])
    flat = float(half[2] / max(half[0], half[1]))
    ax3.set_box_aspect(tuple(float(h) for h in half))
    for axis in (ax3.xaxis, ax3.yaxis):
        axis.set_major_locator(mpl["MaxNLocator"](nbins=6))
    ax3.zaxis.set_major_locator(mpl["MaxNLocator"](nbins=5 if flat > 0.5 else 3))
    ax3.view_init(elev=24, azim=-58)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]", labelpad=2)
    ax3.set_title("3D view", fontsize=11)
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.pane.set_alpha(0.04)
    ax2.set_aspect("equal", adjustable="box")
    ax2.set_xlim(lo[0] - pad, hi[0] + pad)
    ax2.set_ylim(lo[1] - pad, hi[1] + pad)
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.set_title("top view (x-y)", fontsize=11)
    ax2.grid(True, lw=0.4, alpha=0.4)
    if legend:
        ax2.legend(handles=legend, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8.5,
                   frameon=False, borderaxespad=0.0)


def _title(result: Mapping[str, Any], n: int, tours: list[dict[str, Any]]) -> str:
    bits = [f"{n} goal{'s' if n != 1 else ''}"]
    if result.get("robot_tours"):
        bits.append(f"{len(tours)} robots")
        for key, what in (("makespan", "makespan"), ("total_length", "total")):
            if isinstance(result.get(key), int | float):
                bits.append(f"{what} {float(result[key]):.6g} m")
    else:
        length = result.get("tour_length")
        if isinstance(length, int | float) and math.isfinite(float(length)):
            bits.append(f"tour length {float(length):.6g} m")
        if tours[0]["order"]:
            bits.append("order " + " ".join(str(i) for i in tours[0]["order"]))
    scene_file = result.get("scene_file")
    head = f"{str(scene_file).rsplit('/', 1)[-1]}: " if scene_file else ""
    title = head + ", ".join(bits)
    return title[:137] + "..." if len(title) > 140 else title


def plot_plan(result: Mapping[str, Any], scene: Any, out_png: str, title: str | None = None) -> None:
    """Draw the plan ``result`` (the ``to_json()`` dict) among ``scene``'s obstacles into ``out_png``.

    ``scene`` supplies the obstacles (``.obstacles`` with ``.name``, ``.vertices``,
    ``.triangles``, ``.edge_segments``) and, when the result has none, the start; it may
    be ``None`` to draw the paths alone. Goals are labelled ``i`` (their index) and
    ``#k`` (their place in the visiting order, 1 = first visited). A fleet result
    (``robot_tours``) gets one colour per robot.
    """
    mpl = _mpl()
    goals = _as_points(result.get("goals"))
    goals = np.zeros((0, 3)) if goals is None else goals
    start = _as_points([result["start"]]) if result.get("start") is not None else None
    if start is None and scene is not None and getattr(scene, "start", None) is not None:
        start = _as_points([scene.start])
    tours = _tours(result, start)
    others = [] if result.get("robot_tours") else _other_paths(result, tours[0]["order"], start is not None)
    meshes = _obstacle_meshes(scene) if scene is not None else []
    clouds = [goals] + [c for t in tours for c in (t["start"], t["path"]) if c is not None]
    clouds += [m[1] for m in meshes if len(m[1])]
    clouds = [c for c in clouds if len(c)]
    allpts = np.vstack(clouds) if clouds else np.zeros((1, 3))
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    span = float(max(np.max(hi - lo), 1e-9))

    fig = mpl["Figure"](figsize=(15.5, 7.2), dpi=110, layout="constrained")
    fig.get_layout_engine().set(wspace=0.08)  # room between the 3D z label and the top view
    mpl["Canvas"](fig)
    gs = fig.add_gridspec(1, 2, width_ratios=(1.15, 1.0))
    ax3 = fig.add_subplot(gs[0, 0], projection="3d")
    ax2 = fig.add_subplot(gs[0, 1])
    legend: list[Any] = []
    _draw_obstacles(mpl, ax3, ax2, meshes, legend)
    _draw_other_paths(mpl, ax3, ax2, others, legend)
    for t in tours:
        _draw_tour(mpl, ax3, ax2, t, span, legend)
    _draw_goals(mpl, ax3, ax2, goals, tours, span, legend)
    _draw_starts(mpl, ax3, ax2, tours, legend)
    _set_axes(mpl, ax3, ax2, lo, hi, span, legend)
    fig.suptitle(title if title is not None else _title(result, len(goals), tours), fontsize=12.5)
    fig.savefig(out_png, dpi=110)

"""``pathcoord_demo``: drive a running ``path_coordinator`` node through one round trip.

What it does, with nothing but ROS messages (so it shows how a robot stack talks to
the node):

1. loads a scene file (default: the installed ``share/pathcoord_ros/config/demo_scene.yaml``,
   else the repository's ``config/demo_scene.yaml``);
2. waits for the node's ``compute_tour`` action (or, with ``--service``, its
   ``plan_tour`` service) and reads (never sets: the node may be serving a robot) its
   ``frame_id`` and ``robot_radius``; a scene in another frame is refused (start the node
   with ``-p frame_id:=...``), another radius is reported;
3. publishes the obstacles on ``obstacles`` in its own marker namespace (``--ns``,
   default ``pathcoord_demo``: a DELETEALL of that namespace only, then one CUBE or
   TRIANGLE_LIST marker per obstacle, ids 0..m-1; latched);
4. sends the goals, the start and the obstacles' stamp (``min_obstacles_stamp``) IN the
   action goal (or the service request: no publish-then-call race, and the node plans
   among exactly these obstacles, waiting for them if they are still on their way),
   prints the action's progress (stage, legs done / total, best tour so far, elapsed)
   and then the tour: order, length, legs, timing (``--open``: an open tour, no return
   leg);
5. waits for the latched ``tour`` Path, checks it against the answer, calls
   ``plan_path`` from the start to the first goal of the tour, and with ``--png``
   draws the tour into a PNG (with :mod:`pathcoord_ros.plot` when it is there, else a
   minimal matplotlib view of its own);
6. deletes its obstacles again (a DELETEALL of its namespace; ``--keep-obstacles``
   leaves them), so the node's world is as it found it, other publishers' obstacles
   untouched. (Its goals and start replace the node's, as any goals message does.)

Exit status: 0 on success, 2 on a bad scene or option, 1 when the node is not found or
planning fails.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import rclpy
from nav_msgs.msg import Path
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from pathcoord_interfaces.srv import PlanTour

from ..core.base.errors import InputError
from . import conversions as conv
from .client import NODE_NAME, PathCoordinatorClient, tour_goal, tour_request
from .tour_answer import CODE_NAMES, seconds

PACKAGE = "pathcoord_ros"


def default_scene_path() -> str:
    """The demo scene: installed share directory first, then the source tree's config/."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = os.path.join(get_package_share_directory(PACKAGE), "config", "demo_scene.yaml")
        if os.path.isfile(p):
            return p
    except Exception:  # noqa: BLE001 - no ament index (plain venv): fall back to the repo
        pass
    return str(FsPath(__file__).resolve().parents[2] / "config" / "demo_scene.yaml")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pathcoord_demo", description=__doc__.split("\n\n")[0],
                                epilog="ROS arguments go after --ros-args (e.g. -r __ns:=/robot1).")
    p.add_argument("scene", nargs="?", help="scene YAML (default: the demo scene)")
    p.add_argument("--png", metavar="OUT.png", help="draw the planned tour into this PNG")
    p.add_argument("--json", metavar="OUT.json", dest="json_out", help="write the node's answer here")
    p.add_argument("--service", action="store_true",
                   help="call the plan_tour service instead of the compute_tour action (no progress)")
    p.add_argument("--open", action="store_true", dest="open_tour",
                   help="an open tour: no return leg (from the start, when the scene has one)")
    p.add_argument("--node", default=NODE_NAME,
                   help="name of the path_coordinator node (default: %(default)s)")
    p.add_argument("--timeout", type=float, default=120.0,
                   help="seconds to wait for the node and for each answer (default: %(default)s)")
    p.add_argument("--ns", default="pathcoord_demo",
                   help="marker namespace of the demo's obstacles; only it is ever deleted (default: %(default)s)")
    p.add_argument("--keep-obstacles", action="store_true",
                   help="leave the demo's obstacles in the node at the end (default: delete them)")
    return p


def _fallback_plot(result: dict[str, Any], scene: Any, out_png: str) -> None:
    """A minimal 3D picture (used only when pathcoord_ros.plot is not available)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    for o in scene.obstacles:
        tri = np.asarray(o.vertices)[np.asarray(o.triangles)]
        ax.add_collection3d(Poly3DCollection(tri, facecolor=(0.55, 0.55, 0.62, 0.35),
                                             edgecolor=(0.3, 0.3, 0.35, 0.4), linewidths=0.3))
    path = np.asarray(result["tour_path"], dtype=float).reshape(-1, 3)
    goals = np.asarray(result["goals"], dtype=float).reshape(-1, 3)
    ax.plot(path[:, 0], path[:, 1], path[:, 2], color="tab:green", lw=2, label="tour")
    ax.scatter(goals[:, 0], goals[:, 1], goals[:, 2], color="tab:orange", s=30, label="goals")
    for k, g in enumerate(result["order"]):
        ax.text(*goals[g], f" {k + 1}", fontsize=9)
    if result.get("start") is not None:
        s = np.asarray(result["start"], dtype=float)
        ax.scatter(*s, color="tab:blue", s=50, marker="s", label="start")
    allp = np.vstack([path, goals] + [np.asarray(o.vertices) for o in scene.obstacles])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(max(lo[2], c[2] - r), c[2] + r)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"tour length {result['tour_length']:.3f} m, {len(goals)} goals")
    ax.legend(loc="upper left")
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def write_png(result: dict[str, Any], scene: Any, out_png: str) -> str:
    """Draw ``result`` (INTERFACE.md plan keys) with pathcoord_ros.plot, else the fallback.
    Returns which plotter was used."""
    try:
        from .. import plot  # written separately; optional for the demo
    except ImportError:
        plot = None
    fn = None if plot is None else (getattr(plot, "plot_plan", None) or getattr(plot, "plot_tour", None))
    if fn is not None:
        try:
            fn(result, scene, out_png)
            return f"pathcoord_ros.plot.{fn.__name__}"
        except Exception as e:  # noqa: BLE001 - fall back to the minimal plot, saying why
            print(f"pathcoord_demo: pathcoord_ros.plot failed ({type(e).__name__}: {e}); "
                  f"using the minimal plot", file=sys.stderr)
    _fallback_plot(result, scene, out_png)
    return "minimal built-in plot"


def _polyline_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def log(text: str) -> None:
    print(f"pathcoord_demo: {text}", flush=True)


def fail(text: str) -> int:
    """Say why the demo failed (stderr); exit status 1."""
    print(f"pathcoord_demo: {text}", file=sys.stderr, flush=True)
    return 1


def _progress_printer() -> Callable[[Any], None]:
    """A feedback callback printing each new (stage, legs done) once."""
    shown: list[tuple[str, int]] = []

    def on_feedback(f: Any) -> None:
        if shown and shown[-1] == (f.stage, f.legs_done):
            return
        shown.append((f.stage, f.legs_done))
        best = f" best tour {f.best_length:.6g} m" if f.best_length > 0 else ""
        log(f"progress: {f.stage:<19} legs {f.legs_done}/{f.legs_total}{best}  {f.elapsed:.2f} s")

    return on_feedback


def _check_node(client: PathCoordinatorClient, frame: str, radius: float) -> str | None:
    """Read (never set: the node may be serving a robot) the node's frame and radius; why
    the demo cannot run against it, or None."""
    values = client.get_parameters(["frame_id", "robot_radius"])
    node_frame, node_radius = values[0].string_value, values[1].double_value
    if conv.normalize_frame(node_frame) != conv.normalize_frame(frame):
        return (f"the node's frame_id is {node_frame!r} but the scene is in {frame!r}; start the node with "
                f"-p frame_id:={frame} (the demo never changes a running node's parameters)")
    if not math.isclose(node_radius, radius, rel_tol=0, abs_tol=1e-12):
        log(f"note: the node plans with robot_radius {node_radius:g} (the scene's is {radius:g}); not changed")
    return None


def _plan(client: PathCoordinatorClient, opts: argparse.Namespace, scene: Any) -> Any:
    """Publish the scene's obstacles (stamped now) and plan the tour among them: the
    request carries the goals, the start and ``min_obstacles_stamp``, so the node plans in
    this world, never in the one before. The answer (None: the goal was rejected)."""
    frame = scene.frame_id or "map"
    stamp = client.node.get_clock().now().to_msg()
    # A DELETEALL of the demo's namespace only, then its obstacles (ids 0..m-1).
    client.publish_obstacles(conv.obstacles_to_marker_array(scene.obstacles, opts.ns, frame, stamp))
    request = tour_request(scene.goals, scene.start, open_tour=opts.open_tour, frame=frame,
                           min_obstacles_stamp=stamp, stamp=stamp)
    if opts.service:
        return client.plan_tour(request)
    handle = client.send_goal(tour_goal(request), feedback=_progress_printer())
    if not handle.accepted:
        return None
    return client.goal_result(handle)[1]


def _report(res: Any, details: dict[str, Any]) -> None:
    """Print the tour: order, length, time, timing per stage, the TSP's stages, warnings."""
    log(f"tour over {len(res.order)} goals ({'open' if details.get('open') else 'closed'}): order {list(res.order)}")
    log(f"tour length {res.length:.6g} m in {len(res.leg_lengths)} legs, planned in "
        f"{seconds(res.planning_time):.3f} s among {details.get('obstacles')} obstacles stamped "
        f"{res.obstacles_stamp.sec}.{res.obstacles_stamp.nanosec:09d} (verified with python-fcl: "
        f"{details.get('verified')})")
    log("timing: " + ", ".join(f"{k} {v:.3f}s" for k, v in details.get("timing", {}).items()
                              if isinstance(v, int | float)))
    tsp = details.get("tsp") or {}
    if tsp:
        parts = [f"solver {tsp.get('solver')}"]
        if "raw_valid" in tsp:
            parts.append(f"raw Hopfield tour {'valid' if tsp['raw_valid'] else 'invalid'}")
        parts += [f"{k.removesuffix('_length')} {tsp[k]:.6g}" for k in ("raw_length", "repaired_length",
                                                                        "polished_length")
                  if isinstance(tsp.get(k), int | float)]
        log("tsp: " + ", ".join(parts))
    for w in res.warnings:
        log(f"warning: {w}")


def _answer_json(res: Any, details: dict[str, Any]) -> dict[str, Any]:
    return {"error_code": int(res.error_code), "order": [int(i) for i in res.order], "length": float(res.length),
            "leg_lengths": [float(x) for x in res.leg_lengths], "planning_time": seconds(res.planning_time),
            "budget_hit": bool(res.budget_hit), "warnings": list(res.warnings), "details": details}


def _check_outputs(client: PathCoordinatorClient, res: Any, scene: Any, opts: argparse.Namespace) -> str | None:
    """The latched ``tour`` matches the answer, ``plan_path`` answers, the PNG is drawn;
    why not, or None."""
    frame = scene.frame_id or "map"
    received = client.subscribe(Path, "tour")
    try:
        client.spin_until(lambda: bool(received), "the latched tour", min(opts.timeout, 15.0))
    except TimeoutError:
        return "no latched tour Path received"
    pts = conv.path_to_points(received[-1])
    tour_len = _polyline_length(pts)
    log(f"received {client.node.resolve_topic_name('tour')}: {len(pts)} poses in frame "
        f"{received[-1].header.frame_id!r}, length {tour_len:.6g} m")
    if not math.isclose(tour_len, float(res.length), rel_tol=1e-6, abs_tol=1e-9):
        return f"the tour Path ({tour_len:.9g} m) does not match the answer ({res.length:.9g} m)"
    goals = np.asarray(scene.goals, dtype=float).reshape(-1, 3)
    first = goals[int(res.order[0])]
    src = np.asarray(scene.start, float) if scene.start is not None else goals[int(res.order[-1])]
    src = first + 1e-3 if np.allclose(src, first) else src  # a single goal and no start
    plan = client.plan_path(src, first, frame)
    if not plan.poses:
        return "plan_path returned an empty plan (see the node's log)"
    log(f"plan_path {src.tolist()} -> {first.tolist()}: {len(plan.poses)} poses, length "
        f"{_polyline_length(conv.path_to_points(plan)):.6g} m")
    if opts.png:
        details = json.loads(res.details_json)
        result = {"goals": goals.tolist(), "order": [int(i) for i in res.order], "tour_length": float(res.length),
                  "tour_path": pts.tolist(), "timing": details.get("timing", {}), "tsp": details.get("tsp"),
                  "start": None if scene.start is None else np.asarray(scene.start, float).tolist(),
                  "open": bool(details.get("open")), "frame_id": frame}
        log(f"wrote {opts.png} ({write_png(result, scene, opts.png)})")
    return None


def _round_trip(client: PathCoordinatorClient, opts: argparse.Namespace, scene: Any) -> int:
    """Steps 2-5 of the module docstring; the exit status."""
    what = client.node.resolve_service_name("plan_tour" if opts.service else "compute_tour")
    log(f"waiting for {what} ...")
    try:
        client.wait_for_node(action=not opts.service)
    except TimeoutError:
        return fail(f"no {what} within {opts.timeout:g} s; is path_coordinator running (same ROS_DOMAIN_ID)?")
    problem = _check_node(client, scene.frame_id or "map", float(getattr(scene, "robot_radius", 0.0) or 0.0))
    if problem:
        return fail(problem)
    res = _plan(client, opts, scene)
    if res is None:
        return fail("the node did not accept the compute_tour goal (a plan is running, or it is not active)")
    if res.error_code != PlanTour.Response.NONE:
        return fail(f"{what} failed ({CODE_NAMES.get(res.error_code, res.error_code)}): {res.error_msg}")
    details = json.loads(res.details_json)
    if details.get("obstacles", 0) < len(scene.obstacles):  # other publishers' obstacles count too
        return fail(f"the tour was planned among {details.get('obstacles')} obstacles, fewer than the scene's "
                    f"{len(scene.obstacles)}")
    _report(res, details)
    if opts.json_out:
        with open(opts.json_out, "w") as f:
            json.dump(_answer_json(res, details), f, indent=1)
    problem = _check_outputs(client, res, scene, opts)
    return fail(problem) if problem else 0


def run(opts: argparse.Namespace, ros_args: list[str]) -> int:
    """The round trip of the module docstring; returns the exit status."""
    from ..core.world.scene import load_scene

    scene_path = opts.scene or default_scene_path()
    try:
        scene = load_scene(scene_path)
    except (InputError, OSError) as e:
        print(f"pathcoord_demo: bad scene {scene_path!r}: {e}", file=sys.stderr)
        return 2
    rclpy.init(args=ros_args)
    node = Node("pathcoord_demo")
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    client = PathCoordinatorClient(node, executor, timeout=opts.timeout, node_name=opts.node)
    try:
        log(f"scene {scene_path}: {len(scene.obstacles)} obstacles, {len(scene.goals)} goals"
            + ("" if scene.start is None else f", start {np.asarray(scene.start).tolist()}")
            + f", frame {scene.frame_id or 'map'!r}")
        return _round_trip(client, opts, scene)
    except TimeoutError as e:
        return fail(str(e))
    except KeyboardInterrupt:
        return 130
    finally:
        pub = client._pubs.get("obstacles")
        if pub is not None and not opts.keep_obstacles and node.context.ok():
            # Leave the node's world as found: delete the demo's namespace, nothing else.
            pub.publish(conv.obstacles_to_marker_array([], opts.ns, scene.frame_id or "map",
                                                       node.get_clock().now().to_msg()))
            pub.wait_for_all_acked(Duration(seconds=min(opts.timeout, 5.0)))
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``pathcoord_demo`` (``argv`` defaults to ``sys.argv``)."""
    argv = list(sys.argv if argv is None else argv)
    opts = _parser().parse_args(remove_ros_args(argv)[1:])
    return run(opts, argv)


if __name__ == "__main__":
    raise SystemExit(main())

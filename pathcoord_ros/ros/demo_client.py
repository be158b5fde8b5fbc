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
4. sends the goals and the start IN the action goal (or the service request: no
   publish-then-call race), prints the action's progress (stage, legs done / total,
   best tour so far, elapsed) and then the tour: order, length, legs, timing
   (``--open``: an open tour, no return leg);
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
import time
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import rclpy
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rclpy.action import ActionClient
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from visualization_msgs.msg import MarkerArray

from pathcoord_interfaces.action import ComputeTour
from pathcoord_interfaces.srv import PlanTour

from ..core.base.errors import InputError
from . import conversions as conv
from .node import LATCHED_QOS, NODE_NAME
from .tour_answer import CODE_NAMES

PACKAGE = "pathcoord_ros"
OBSTACLES_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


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


class _Demo:
    """The client side of the round trip (a small node with its own executor)."""

    def __init__(self, node: Node, timeout: float) -> None:
        self.node = node
        self.timeout = timeout
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)

    def log(self, text: str) -> None:
        print(f"pathcoord_demo: {text}", flush=True)

    def spin_until(self, cond: Callable[[], bool], timeout: float | None = None) -> bool:
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not cond():
            if time.monotonic() > end or not self.node.context.ok():
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def wait_future(self, fut: Any, what: str) -> Any:
        if not self.spin_until(fut.done):
            raise TimeoutError(f"no answer from {what} within {self.timeout:g} s")
        return fut.result()

    def call(self, client: Any, request: Any, what: str) -> Any:
        return self.wait_future(client.call_async(request), what)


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


def _compute_tour(demo: _Demo, action: ActionClient, request: PlanTour.Request) -> Any:
    """Run the compute_tour action with ``request``'s fields, printing its progress; the
    result (None if the goal was not accepted)."""
    goal = ComputeTour.Goal(goals=request.goals, use_start=request.use_start, start=request.start,
                            time_budget=request.time_budget, open_tour=request.open_tour)
    shown: list[tuple[str, int]] = []

    def on_feedback(msg: Any) -> None:
        f = msg.feedback
        if shown and shown[-1] == (f.stage, f.legs_done):
            return
        shown.append((f.stage, f.legs_done))
        best = f" best tour {f.best_length:.6g} m" if f.best_length > 0 else ""
        demo.log(f"progress: {f.stage:<19} legs {f.legs_done}/{f.legs_total}{best}  {f.elapsed:.2f} s")

    handle = demo.wait_future(action.send_goal_async(goal, feedback_callback=on_feedback), "compute_tour")
    if not handle.accepted:
        print("pathcoord_demo: the node did not accept the compute_tour goal", file=sys.stderr)
        return None
    return demo.wait_future(handle.get_result_async(), "compute_tour").result


def run(opts: argparse.Namespace, ros_args: list[str]) -> int:
    """The round trip of the module docstring; returns the exit status."""
    from ..core.world.scene import load_scene

    scene_path = opts.scene or default_scene_path()
    try:
        scene = load_scene(scene_path)
    except (InputError, OSError) as e:
        print(f"pathcoord_demo: bad scene {scene_path!r}: {e}", file=sys.stderr)
        return 2
    frame = scene.frame_id or "map"
    goals = np.asarray(scene.goals, dtype=float).reshape(-1, 3)
    start = None if scene.start is None else np.asarray(scene.start, dtype=float).reshape(3)
    radius = float(getattr(scene, "robot_radius", 0.0) or 0.0)

    rclpy.init(args=ros_args)
    node = Node("pathcoord_demo")
    demo = _Demo(node, opts.timeout)
    obstacles_pub = None
    try:
        demo.log(f"scene {scene_path}: {len(scene.obstacles)} obstacles, {len(goals)} goals"
                 + ("" if start is None else f", start {start.tolist()}") + f", frame {frame!r}")
        tour_cli = node.create_client(PlanTour, "plan_tour")
        action = ActionClient(node, ComputeTour, "compute_tour")
        path_cli = node.create_client(GetPlan, "plan_path")
        what = node.resolve_service_name("plan_tour" if opts.service else "compute_tour")
        demo.log(f"waiting for {what} ...")
        if not demo.spin_until(tour_cli.service_is_ready if opts.service else action.server_is_ready):
            print(f"pathcoord_demo: no {what} within {opts.timeout:g} s; is path_coordinator "
                  f"running (same ROS_DOMAIN_ID)?", file=sys.stderr)
            return 1

        # Read, never set, the node's parameters: it may be serving a robot.
        pc = AsyncParameterClient(node, opts.node)
        if not demo.spin_until(pc.services_are_ready):
            print(f"pathcoord_demo: parameter services of {opts.node!r} not found", file=sys.stderr)
            return 1
        values = demo.wait_future(pc.get_parameters(["frame_id", "robot_radius"]), "get_parameters").values
        node_frame, node_radius = values[0].string_value, values[1].double_value
        if conv.normalize_frame(node_frame) != conv.normalize_frame(frame):
            print(f"pathcoord_demo: the node's frame_id is {node_frame!r} but the scene is in {frame!r}; "
                  f"start the node with -p frame_id:={frame} (the demo never changes a running node's "
                  f"parameters)", file=sys.stderr)
            return 1
        if not math.isclose(node_radius, radius, rel_tol=0, abs_tol=1e-12):
            demo.log(f"note: the node plans with robot_radius {node_radius:g} (the scene's is {radius:g}); "
                     f"not changed")

        obstacles_pub = node.create_publisher(MarkerArray, "obstacles", OBSTACLES_QOS)
        if not demo.spin_until(lambda: obstacles_pub.get_subscription_count() > 0):
            print("pathcoord_demo: the node does not subscribe to obstacles", file=sys.stderr)
            return 1
        stamp = node.get_clock().now().to_msg()
        # A DELETEALL of the demo's namespace only, then its obstacles (ids 0..m-1).
        obstacles_pub.publish(conv.obstacles_to_marker_array(scene.obstacles, opts.ns, frame, stamp))

        request = PlanTour.Request(goals=conv.goals_to_pose_array(goals, frame, stamp), open_tour=opts.open_tour)
        if start is not None:
            request.use_start, request.start = True, conv.point_to_pose_stamped(start, frame, stamp)
        # The goals travel in the request; only the (latched) obstacles come by topic, so
        # ask again while the answer shows fewer obstacles than were published.
        res: Any = None
        for attempt in range(6):
            res = (demo.call(tour_cli, request, "plan_tour") if opts.service
                   else _compute_tour(demo, action, request))
            if res is None:
                return 1
            if res.error_code != PlanTour.Response.NONE:
                print(f"pathcoord_demo: {what} failed ({CODE_NAMES.get(res.error_code, res.error_code)}): "
                      f"{res.error_msg}", file=sys.stderr)
                return 1
            # Other publishers' obstacles count too: at least the scene's must be there.
            if json.loads(res.details_json).get("obstacles", 0) >= len(scene.obstacles):
                break
            demo.spin_until(lambda: False, timeout=0.3 * (attempt + 1))
            res = None
        if res is None:
            print("pathcoord_demo: the node did not take in the published obstacles", file=sys.stderr)
            return 1
        details = json.loads(res.details_json)
        answer: dict[str, Any] = {"error_code": int(res.error_code), "order": [int(i) for i in res.order],
                                  "length": float(res.length), "leg_lengths": [float(x) for x in res.leg_lengths],
                                  "planning_time": float(res.planning_time), "budget_hit": bool(res.budget_hit),
                                  "warnings": list(res.warnings), "details": details}

        demo.log(f"tour over {len(answer['order'])} goals ({'open' if details.get('open') else 'closed'}): "
                 f"order {answer['order']}")
        demo.log(f"tour length {answer['length']:.6g} m in {len(answer['leg_lengths'])} legs, planned in "
                 f"{answer['planning_time']:.3f} s (verified with python-fcl: {details.get('verified')})")
        demo.log("timing: " + ", ".join(f"{k} {v:.3f}s" for k, v in details.get("timing", {}).items()
                                        if isinstance(v, int | float)))
        tsp = details.get("tsp") or {}
        if tsp:
            parts = [f"solver {tsp.get('solver')}"]
            if "raw_valid" in tsp:
                parts.append(f"raw Hopfield tour {'valid' if tsp['raw_valid'] else 'invalid'}")
            parts += [f"{k.removesuffix('_length')} {tsp[k]:.6g}" for k in ("raw_length", "repaired_length",
                                                                            "polished_length")
                      if isinstance(tsp.get(k), int | float)]
            demo.log("tsp: " + ", ".join(parts))
        for w in answer["warnings"]:
            demo.log(f"warning: {w}")
        if opts.json_out:
            with open(opts.json_out, "w") as f:
                json.dump(answer, f, indent=1)

        received: list[Path] = []
        node.create_subscription(Path, "tour", received.append, LATCHED_QOS)
        if not demo.spin_until(lambda: bool(received), timeout=min(opts.timeout, 15.0)):
            print("pathcoord_demo: no latched tour Path received", file=sys.stderr)
            return 1
        tour_points = conv.path_to_points(received[-1])
        tour_len = _polyline_length(tour_points)
        demo.log(f"received {node.resolve_topic_name('tour')}: {len(tour_points)} poses in frame "
                 f"{received[-1].header.frame_id!r}, length {tour_len:.6g} m")
        if not math.isclose(tour_len, float(answer["length"]), rel_tol=1e-6, abs_tol=1e-9):
            print(f"pathcoord_demo: the tour Path ({tour_len:.9g} m) does not match the answer "
                  f"({answer['length']:.9g} m)", file=sys.stderr)
            return 1

        first = goals[int(answer["order"][0])]
        src = start if start is not None else goals[int(answer["order"][-1])]
        if np.allclose(src, first):  # a single goal and no start
            src = first + 1e-3
        req = GetPlan.Request()
        req.start = conv.point_to_pose_stamped(src, frame)
        req.goal = conv.point_to_pose_stamped(first, frame)
        plan = demo.call(path_cli, req, "plan_path").plan
        if not plan.poses:
            print("pathcoord_demo: plan_path returned an empty plan (see the node's log)", file=sys.stderr)
            return 1
        demo.log(f"plan_path {src.tolist()} -> {first.tolist()}: {len(plan.poses)} poses, length "
                 f"{_polyline_length(conv.path_to_points(plan)):.6g} m")

        if opts.png:
            result = {"goals": goals.tolist(), "order": answer["order"], "tour_length": answer["length"],
                      "tour_path": tour_points.tolist(), "timing": details.get("timing", {}),
                      "start": None if start is None else start.tolist(), "tsp": details.get("tsp"),
                      "open": bool(details.get("open")), "frame_id": frame}
            used = write_png(result, scene, opts.png)
            demo.log(f"wrote {opts.png} ({used})")
        return 0
    except TimeoutError as e:
        print(f"pathcoord_demo: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        if obstacles_pub is not None and not opts.keep_obstacles and node.context.ok():
            # Leave the node's world as found: delete the demo's namespace, nothing else.
            obstacles_pub.publish(conv.obstacles_to_marker_array([], opts.ns, frame))
            obstacles_pub.wait_for_all_acked(Duration(seconds=min(opts.timeout, 5.0)))
        demo.executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``pathcoord_demo`` (``argv`` defaults to ``sys.argv``)."""
    argv = list(sys.argv if argv is None else argv)
    opts = _parser().parse_args(remove_ros_args(argv)[1:])
    return run(opts, argv)


if __name__ == "__main__":
    raise SystemExit(main())

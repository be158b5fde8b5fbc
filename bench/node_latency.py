"""plan_tour latency of the path_coordinator node against the planner alone (run by hand).

For each scene: the node runs as its console script in a separate process (a private
ROS_DOMAIN_ID); a client in this process publishes the scene's obstacles, then calls the
typed ``plan_tour`` with the goals and the start in the request ``--repeats`` times.
Side by side, in the same run: the core pipeline in-process (``planner.plan``) and the
``pathcoord plan`` command line as a subprocess. The node's overhead is its client-side
latency minus its own planning time. Then the ``compute_tour`` action's cancel latency:
a goal over a slow scene (data/scenes/dense_shelves.yaml, about 10 s of leg planning),
canceled once its ``legs`` feedback has come, timed from the cancel request to the
CANCELED result (the issue's target: 0.5 s).

    .venv/bin/python bench/node_latency.py [--repeats 5] [--out bench/results/node_latency.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bench.common import machine_stamp, stamp_line  # noqa: E402

SCENES = {
    "demo_scene": os.path.join(ROOT, "config", "demo_scene.yaml"),
    "columns": os.path.join(ROOT, "data", "scenes", "columns.yaml"),
}


def _stop(ex: Any, node: Any, ctx: Any, node_proc: subprocess.Popen) -> None:
    """Tear down a measurement's client (executor, node, context), then the node process
    (SIGINT, killed if it has not exited after 10 s)."""
    ex.shutdown()
    node.destroy_node()
    ctx.try_shutdown()
    node_proc.send_signal(2)
    try:
        node_proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        node_proc.kill()


def _node_latency(scene_path: str, repeats: int, domain: int) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from visualization_msgs.msg import Marker, MarkerArray

    from pathcoord_interfaces.srv import PlanTour
    from pathcoord_ros.core.world.scene import load_scene
    from pathcoord_ros.ros import conversions as conv
    from pathcoord_ros.ros.node import obstacles_qos

    scene = load_scene(scene_path)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    node_proc = subprocess.Popen(
        [os.path.join(ROOT, ".venv", "bin", "path_coordinator"), "--ros-args", "--params-file",
         os.path.join(ROOT, "config", "path_coordinator.yaml"), "-p", f"frame_id:={scene.frame_id or 'map'}",
         "-p", f"robot_radius:={float(scene.robot_radius)}"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("latency_client", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        frame = scene.frame_id or "map"
        cli = node.create_client(PlanTour, "plan_tour")
        t_end = time.monotonic() + 30
        while not cli.service_is_ready() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
        obs_pub = node.create_publisher(MarkerArray, "obstacles", obstacles_qos(True))
        while obs_pub.get_subscription_count() == 0 and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
        arr = MarkerArray(markers=[Marker(action=Marker.DELETEALL)])
        arr.markers[0].header.frame_id = frame
        arr.markers.extend(conv.obstacle_to_marker(o, o.name, 0, frame, None) for o in scene.obstacles)
        goals = np.asarray(scene.goals, float)
        req = PlanTour.Request(goals=conv.goals_to_pose_array(goals, frame, None))
        if scene.start is not None:
            req.use_start, req.start = True, conv.point_to_pose_stamped(np.asarray(scene.start, float), frame, None)
        lat, plan_s, answer = [], [], None
        obs_pub.publish(arr)  # latched; the goals travel in the request
        for _attempt in range(20):  # until the node holds the obstacles
            t_w = time.monotonic() + 0.5
            while time.monotonic() < t_w:
                ex.spin_once(timeout_sec=0.05)
            fut = cli.call_async(req)
            ex.spin_until_future_complete(fut, timeout_sec=120)
            r = fut.result()
            if r is not None and r.error_code == PlanTour.Response.NONE:
                if json.loads(r.details_json).get("obstacles") == len(scene.obstacles):
                    answer = r
                    break
        if answer is None:
            raise RuntimeError(f"the node never planned {scene_path}")
        for _ in range(repeats):
            t0 = time.perf_counter()
            fut = cli.call_async(req)
            ex.spin_until_future_complete(fut, timeout_sec=120)
            lat.append(time.perf_counter() - t0)
            plan_s.append(float(fut.result().planning_time))
        return {"latency_s": lat, "planning_time_s": plan_s, "length": float(answer.length)}
    finally:
        _stop(ex, node, ctx, node_proc)


def _cancel_latency(repeats: int, domain: int) -> dict:
    """Seconds from a compute_tour cancel request to its CANCELED result, ``repeats`` times,
    each cancel sent once the goal's ``legs`` feedback has arrived (plus 0.3 s)."""
    import rclpy
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from visualization_msgs.msg import MarkerArray

    from pathcoord_interfaces.action import ComputeTour
    from pathcoord_ros.core.world.scene import load_scene
    from pathcoord_ros.ros import conversions as conv
    from pathcoord_ros.ros.node import obstacles_qos

    scene = load_scene(os.path.join(ROOT, "data", "scenes", "dense_shelves.yaml"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    node_proc = subprocess.Popen(
        [os.path.join(ROOT, ".venv", "bin", "path_coordinator"), "--ros-args", "--params-file",
         os.path.join(ROOT, "config", "path_coordinator.yaml")],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("cancel_client", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_until(cond, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise RuntimeError("timed out waiting for the node")
            ex.spin_once(timeout_sec=0.01)

    try:
        action = ActionClient(node, ComputeTour, "compute_tour")
        obs_pub = node.create_publisher(MarkerArray, "obstacles", obstacles_qos(True))
        spin_until(lambda: action.server_is_ready() and obs_pub.get_subscription_count() > 0, 60)
        obs_pub.publish(MarkerArray(markers=[conv.obstacle_to_marker(o, "scene", i, "map")
                                             for i, o in enumerate(scene.obstacles)]))
        t_w = time.monotonic() + 1.0
        spin_until(lambda: time.monotonic() > t_w, 5)
        out, statuses = [], []
        for _ in range(repeats):
            feedback: list = []
            sent = action.send_goal_async(ComputeTour.Goal(goals=conv.goals_to_pose_array(scene.goals, "map")),
                                          feedback_callback=lambda m, fb=feedback: fb.append(m.feedback))
            spin_until(sent.done, 60)
            handle = sent.result()
            spin_until(lambda fb=feedback: any(f.stage == "legs" for f in fb), 60)
            t_w = time.monotonic() + 0.3
            spin_until(lambda t=t_w: time.monotonic() > t, 5)
            t0 = time.perf_counter()
            handle.cancel_goal_async()
            res = handle.get_result_async()
            spin_until(res.done, 60)
            out.append(time.perf_counter() - t0)
            statuses.append("CANCELED" if res.result().status == GoalStatus.STATUS_CANCELED
                            else str(res.result().status))
        return {"cancel_latency_s": out, "statuses": statuses}
    finally:
        _stop(ex, node, ctx, node_proc)


def _core(scene_path: str, repeats: int) -> dict:
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.planner import plan
    from pathcoord_ros.core.world.scene import load_scene

    out = []
    length = None
    for _ in range(repeats):
        scene = load_scene(scene_path)          # fresh scene: no cached world
        t0 = time.perf_counter()
        res = plan(scene, Params())
        out.append(time.perf_counter() - t0)
        length = res.tour_length
    return {"time_s": out, "length": length}


def _cli(scene_path: str, repeats: int) -> dict:
    exe = os.path.join(ROOT, ".venv", "bin", "pathcoord")
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([exe, "plan", scene_path, "-q"], check=True, stdout=subprocess.DEVNULL)
        out.append(time.perf_counter() - t0)
    return {"wall_s": out}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=os.path.join(ROOT, "bench", "results", "node_latency.json"))
    args = ap.parse_args(argv)
    results = {"machine": machine_stamp(), "repeats": args.repeats, "scenes": {}}
    for k, (name, path) in enumerate(SCENES.items()):
        node = _node_latency(path, args.repeats, 20 + (os.getpid() + k) % 80)  # ROS domain 20..99 (safe: 0..101)
        core = _core(path, args.repeats)
        cli = _cli(path, max(1, args.repeats // 2))
        results["scenes"][name] = {"node": node, "core": core, "cli": cli}
        med = statistics.median
        print(f"{name}: node plan_tour {med(node['latency_s']):.3f} s (its planning {med(node['planning_time_s']):.3f}"
              f" s), core plan() {med(core['time_s']):.3f} s, pathcoord CLI {med(cli['wall_s']):.3f} s wall")
    results["cancel"] = _cancel_latency(args.repeats, 150 + (os.getpid() + len(SCENES)) % 80)
    c = results["cancel"]["cancel_latency_s"]
    print(f"compute_tour cancel: median {statistics.median(c):.3f} s, max {max(c):.3f} s "
          f"({results['cancel']['statuses']})")
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(results, f, indent=1)
    with open(args.out.replace(".json", ".md"), "w") as f:
        f.write(markdown(results))
    print(markdown(results))
    return 0


def markdown(results: dict) -> str:
    """The BENCHMARKS.md section of these results."""
    med = statistics.median
    lines = [stamp_line(results["machine"]) + f" Median of {results['repeats']} calls.", "",
             "| scene | node `plan_tour` latency (client side) | node's own planning time | node overhead "
             "| core `plan()` in-process | `pathcoord plan` wall (incl. start-up) | tour length |",
             "|---|---|---|---|---|---|---|"]
    for name, r in results["scenes"].items():
        lat, pl = med(r["node"]["latency_s"]), med(r["node"]["planning_time_s"])
        lines.append(f"| {name} | {lat:.3f} s | {pl:.3f} s | {lat - pl:.3f} s ({(lat - pl) / lat:.0%}) | "
                     f"{med(r['core']['time_s']):.3f} s | {med(r['cli']['wall_s']):.3f} s | "
                     f"{r['node']['length']:.4f} |")
    c = results.get("cancel")
    if c:
        lat = c["cancel_latency_s"]
        lines += ["", f"`compute_tour` cancel (dense_shelves, canceled during leg planning; target 0.5 s): "
                      f"median {med(lat):.3f} s, max {max(lat):.3f} s over {len(lat)} cancels, "
                      f"results {', '.join(sorted(set(c['statuses'])))}."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())

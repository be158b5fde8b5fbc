"""plan_tour latency of the path_coordinator node against the planner alone, its cancel and
its shutdown (run by hand).

For each scene: the node runs as its console script in a separate process (a private
ROS_DOMAIN_ID); a client in this process (pathcoord_ros.ros.client) publishes the scene's
obstacles, then calls the typed ``plan_tour`` with the goals, the start and the obstacles'
stamp in the request ``--repeats`` times. Side by side, in the same run: the core pipeline
in-process (``planner.plan``) and the ``pathcoord plan`` command line as a subprocess. The
node's overhead is its client-side latency minus its own planning time.

Then the ``compute_tour`` action's cancel latency: a goal whose leg planning takes seconds
on any machine (:func:`slow_goals`: 50 goals among 50 shelves, every pair planned, other
goals each repeat so that the node's leg cache has none of their legs), canceled once its
``legs`` feedback has come (plus 0.3 s), timed from the cancel request to the CANCELED
result (target 0.5 s).

Then the shutdown (issue 20, point 6; target 0.5 s): SIGINT or SIGTERM to an idle node,
timed from the signal to the process's exit, alternated between the console script (the
ordered ROS shutdown, then ``os._exit``) and the same node and shutdown ended by the
interpreter's own teardown (what the node did before), with the node's own breakdown of
the ROS steps; and, apart, a bare interpreter that has loaded the compiled kernels, ended
by its teardown or by ``os._exit``.

    .venv/bin/python bench/node_latency.py [--repeats 5] [--out bench/results/node_latency.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bench.common import machine_stamp, stamp_line  # noqa: E402

SCENES = {
    "demo_scene": os.path.join(ROOT, "config", "demo_scene.yaml"),
    "columns": os.path.join(ROOT, "data", "scenes", "columns.yaml"),
}
NODE_EXE = os.path.join(ROOT, ".venv", "bin", "path_coordinator")
PARAMS = os.path.join(ROOT, "config", "path_coordinator.yaml")
#: The node with the same ordered shutdown, ended by the interpreter's teardown (the node before).
TEARDOWN_NODE = ("import sys\nfrom pathcoord_ros.ros.node import PathCoordinator\n"
                 "from pathcoord_ros.ros.process import run_node\n"
                 "sys.exit(run_node(PathCoordinator, sys.argv, exit_process=False))\n")
#: A bare interpreter with the compiled kernels loaded; argv[1] "exit": os._exit, else teardown.
BARE = ("import os, sys, time\nfrom pathcoord_ros.core.coordinator.warmup import load_kernels\n"
        "import rclpy\nload_kernels()\nprint('loaded', flush=True)\nsys.stdin.readline()\n"
        "t = time.monotonic()\nif sys.argv[1] == 'exit':\n    os._exit(0)\n")


def _env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


def _client(domain: int, name: str) -> Any:
    from pathcoord_ros.ros.client import PathCoordinatorClient

    return PathCoordinatorClient.standalone(name, domain_id=domain, timeout=120.0)


def _start_node(domain: int, *params: str, argv: list[str] | None = None) -> subprocess.Popen:
    cmd = argv or [NODE_EXE]
    extra = [a for p in params for a in ("-p", p)]
    return subprocess.Popen([*cmd, "--ros-args", "--params-file", PARAMS, *extra], env=_env(domain), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _drain(proc: subprocess.Popen, lines: list[str]) -> threading.Thread:
    """Collect the process's output lines in a thread (so the pipe never fills)."""

    def read() -> None:
        assert proc.stdout is not None
        for ln in proc.stdout:
            lines.append(ln.rstrip("\n"))

    th = threading.Thread(target=read, daemon=True)
    th.start()
    return th


def _node_latency(scene_path: str, repeats: int, domain: int) -> dict:
    from pathcoord_interfaces.srv import PlanTour
    from pathcoord_ros.core.world.scene import load_scene
    from pathcoord_ros.ros import conversions as conv
    from pathcoord_ros.ros.client import tour_request
    from pathcoord_ros.ros.tour_answer import seconds

    scene = load_scene(scene_path)
    frame = scene.frame_id or "map"
    proc = _start_node(domain, f"frame_id:={frame}", f"robot_radius:={float(scene.robot_radius)}")
    lines: list[str] = []
    _drain(proc, lines)
    client = _client(domain, "latency_client")
    try:
        client.wait_for_node(action=False)
        stamp = client.node.get_clock().now().to_msg()
        client.publish_obstacles(conv.obstacles_to_marker_array(scene.obstacles, "bench", frame, stamp))
        req = tour_request(scene.goals, scene.start, frame=frame, min_obstacles_stamp=stamp)
        first = client.plan_tour(req)  # waits for its obstacles, if need be
        if first.error_code != PlanTour.Response.NONE or json.loads(first.details_json)["obstacles"] != \
                len(scene.obstacles):
            raise RuntimeError(f"the node did not plan {scene_path}: {first.error_msg}")
        lat, plan_s = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = client.plan_tour(req)
            lat.append(time.perf_counter() - t0)
            plan_s.append(seconds(r.planning_time))
        return {"latency_s": lat, "planning_time_s": plan_s, "length": float(first.length)}
    finally:
        client.close()
        _stop(proc)


#: The node parameter of the cancel measurements: every pair planned (seconds of legs).
SLOW_PARAMS = ("planning.pairs:=all",)


def slow_goals(repeats: int) -> tuple[list, list[Any]]:
    """The cancel measurements' scene: 50 shelves (bench/scenegen.py, seed 1) and, per repeat,
    50 goals of its own (a node with ``SLOW_PARAMS`` plans all their 1 225 legs: about 10 s
    on an idle 2-core machine, and none is in the leg cache of an earlier repeat)."""
    import numpy as np

    from bench.scenegen import generate_scene
    from pathcoord_ros.core.world.scene import scene_from_dict

    scene = scene_from_dict(generate_scene(50 * repeats, 50, "shelf", seed=1))
    goals = np.asarray(scene.goals, dtype=float)
    return list(scene.obstacles), [goals[k::repeats] for k in range(repeats)]


def cancel_latencies(client: Any, send: Any, repeats: int) -> dict:
    """Seconds from a cancel request to the goal's result, ``repeats`` times: goal ``k``
    sent by ``send(k, feedback_callback)`` (returning its handle), canceled once its
    ``legs`` feedback has arrived (plus 0.3 s); with the results' statuses."""
    from action_msgs.msg import GoalStatus

    out, statuses = [], []
    for k in range(repeats):
        feedback: list = []
        handle = send(k, feedback.append)
        client.spin_until(lambda fb=feedback: any(f.stage == "legs" for f in fb), "the legs stage")
        client.pause(0.3)
        t0 = time.perf_counter()
        handle.cancel_goal_async()
        status, _ = client.goal_result(handle)
        out.append(time.perf_counter() - t0)
        statuses.append("CANCELED" if status == GoalStatus.STATUS_CANCELED else str(status))
    return {"cancel_latency_s": out, "statuses": statuses}


def slow_cancel_latencies(repeats: int, domain: int, name: str, send: Any) -> dict:
    """:func:`cancel_latencies` against a node of its own (``SLOW_PARAMS``) over the
    :func:`slow_goals` scene: goal ``k`` is ``send(client, obstacles, goals_k, feedback_callback)``."""
    from pathcoord_ros.ros import conversions as conv

    obstacles, goals = slow_goals(repeats)
    proc = _start_node(domain, *SLOW_PARAMS)
    _drain(proc, [])
    client = _client(domain, name)
    try:
        client.wait_for_node()
        client.publish_obstacles([conv.obstacle_to_marker(o, "scene", i, "map") for i, o in enumerate(obstacles)])
        client.pause(1.0)
        return cancel_latencies(client, lambda k, fb: send(client, obstacles, goals[k], fb), repeats)
    finally:
        client.close()
        _stop(proc)


def _cancel_latency(repeats: int, domain: int) -> dict:
    """Seconds from a compute_tour cancel request to its CANCELED result, ``repeats`` times,
    each cancel sent once the goal's ``legs`` feedback has arrived (plus 0.3 s)."""
    return slow_cancel_latencies(repeats, domain, "cancel_client",
                                 lambda client, _obstacles, goals, fb: client.send_goal(goals=goals, feedback=fb))


def _shutdown_once(domain: int, sig: int, argv: list[str] | None) -> dict:
    """Start an idle node, wait for ``ready``, send ``sig``: seconds to its exit, and the
    node's own breakdown of the ROS steps (ms)."""
    proc = _start_node(domain, argv=argv)
    lines: list[str] = []
    reader = _drain(proc, lines)
    end = time.monotonic() + 120
    while not any("ready:" in ln for ln in lines):
        if proc.poll() is not None or time.monotonic() > end:
            raise RuntimeError("the node did not start:\n" + "\n".join(lines))
        time.sleep(0.02)
    time.sleep(0.5)
    t0 = time.monotonic()
    proc.send_signal(sig)
    proc.wait(60)
    took = time.monotonic() - t0
    reader.join(5)
    line = next((ln for ln in reversed(lines) if "shutdown after" in ln), "")
    steps = {k: float(v) for k, v in re.findall(r"(answers|node|context) (\d+) ms", line)}
    return {"exit_s": took, "status": proc.returncode, "steps_ms": steps, "last_line_flushed": bool(line)}


def _bare_teardown(mode: str) -> float:
    """Seconds from the go signal to the exit of an interpreter with the kernels loaded."""
    p = subprocess.Popen([sys.executable, "-c", BARE, mode], cwd=ROOT, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdin is not None
    p.stdout.readline()
    t0 = time.monotonic()
    p.stdin.write("\n")
    p.stdin.flush()
    p.wait(60)
    return time.monotonic() - t0


def _shutdown(repeats: int, domain: int) -> dict:
    """The shutdown measurements of the module docstring, alternated."""
    teardown_argv = [sys.executable, "-c", TEARDOWN_NODE]
    out: dict[str, Any] = {"os_exit": {"SIGINT": [], "SIGTERM": []}, "teardown": {"SIGINT": [], "SIGTERM": []},
                           "bare_os_exit_s": [], "bare_teardown_s": []}
    for _ in range(repeats):
        for sig in (signal.SIGINT, signal.SIGTERM):
            out["os_exit"][sig.name].append(_shutdown_once(domain, sig, None))
            out["teardown"][sig.name].append(_shutdown_once(domain, sig, teardown_argv))
        out["bare_os_exit_s"].append(_bare_teardown("exit"))
        out["bare_teardown_s"].append(_bare_teardown("teardown"))
    return out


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
    results: dict[str, Any] = {"machine": machine_stamp(), "repeats": args.repeats, "scenes": {},
                               "load_at_start": os.getloadavg()[0]}
    base = 20 + os.getpid() % 70  # ROS domains base .. base + 3, within the safe 0..101
    for k, (name, path) in enumerate(SCENES.items()):
        node = _node_latency(path, args.repeats, base + k)
        core = _core(path, args.repeats)
        cli = _cli(path, max(1, args.repeats // 2))
        results["scenes"][name] = {"node": node, "core": core, "cli": cli}
        med = statistics.median
        print(f"{name}: node plan_tour {med(node['latency_s']):.3f} s (its planning {med(node['planning_time_s']):.3f}"
              f" s), core plan() {med(core['time_s']):.3f} s, pathcoord CLI {med(cli['wall_s']):.3f} s wall")
    results["cancel"] = _cancel_latency(args.repeats, base + len(SCENES))
    c = results["cancel"]["cancel_latency_s"]
    print(f"compute_tour cancel: median {statistics.median(c):.3f} s, max {max(c):.3f} s "
          f"({results['cancel']['statuses']})")
    results["shutdown"] = _shutdown(max(3, args.repeats), base + len(SCENES) + 1)
    results["load_at_end"] = os.getloadavg()[0]
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(results, f, indent=1)
    with open(args.out.replace(".json", ".md"), "w") as f:
        f.write(markdown(results))
    print(markdown(results))
    return 0


def _shutdown_lines(s: dict) -> list[str]:
    med = statistics.median
    lines = ["", "Shutdown of an idle node, from the signal to the process's exit (target 0.5 s; median, "
                 "max over the runs, alternated; the node's own breakdown of the ROS steps in ms):", "",
             "| exit | signal | exit after the signal | answers / node destroyed / context shut down | "
             "last log line flushed |", "|---|---|---|---|---|"]
    for mode, label in (("os_exit", "ordered ROS shutdown, then `os._exit` (now)"),
                        ("teardown", "the same, then the interpreter's teardown (before)")):
        for sig, runs in s[mode].items():
            t = [r["exit_s"] for r in runs]
            steps = {k: med([r["steps_ms"].get(k, float("nan")) for r in runs]) for k in ("answers", "node", "context")}
            lines.append(f"| {label} | {sig} | {med(t):.3f} s (max {max(t):.3f} s) | "
                         f"{steps['answers']:.0f} / {steps['node']:.0f} / {steps['context']:.0f} ms | "
                         f"{sum(r['last_line_flushed'] for r in runs)} of {len(runs)} |")
    lines += ["", f"A bare interpreter with the compiled kernels loaded (rclpy imported): its teardown "
                  f"{med(s['bare_teardown_s']):.3f} s, `os._exit` {med(s['bare_os_exit_s']):.3f} s (medians of "
                  f"{len(s['bare_teardown_s'])})."]
    return lines


def markdown(results: dict) -> str:
    """The BENCHMARKS.md section of these results."""
    med = statistics.median
    lines = [stamp_line(results["machine"]) + f" Median of {results['repeats']} calls; load average "
             f"{results.get('load_at_start', float('nan')):.1f} at the start, "
             f"{results.get('load_at_end', float('nan')):.1f} at the end.", "",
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
        lines += ["", f"`compute_tour` cancel (50 goals among 50 shelves, every pair planned, canceled during leg "
                      f"planning; target 0.5 s): "
                      f"median {med(lat):.3f} s, max {max(lat):.3f} s over {len(lat)} cancels, "
                      f"results {', '.join(sorted(set(c['statuses'])))}."]
    if results.get("shutdown"):
        lines += _shutdown_lines(results["shutdown"])
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())

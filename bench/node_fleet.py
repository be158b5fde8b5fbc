"""compute_fleet_tour of the path_coordinator node against plan_fleet alone, and its cancel
(run by hand).

The node runs as its console script in a separate process (a private ROS_DOMAIN_ID); a
client in this process (pathcoord_ros.ros.client) publishes the fleet scene's obstacles
(data/fleet/shelves_fleet.yaml: 3 robots, 12 goals, 6 shelves), then sends the
``compute_fleet_tour`` goal (goals, robot starts and names, the obstacles' stamp)
``--repeats`` times per objective. Side by side, alternated in the same run: the core's
``plan_fleet`` in-process on the same scene under the same time budget (with a budget the
fleet search is anytime and searches longer). The node's overhead is its client-side
latency minus its own planning time.

Then the cancel latency of a fleet goal: 3 robots over the goals of
``node_latency.slow_goals`` (50 goals among 50 shelves, every pair planned: seconds of
legs on any machine, other goals each repeat), canceled once its ``legs`` feedback has come
(plus 0.3 s), timed from the cancel request to the CANCELED result (target 0.5 s, as
compute_tour's).

    .venv/bin/python bench/node_fleet.py [--repeats 3] [--out bench/results/node_fleet.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bench.common import machine_stamp, stamp_line  # noqa: E402
from bench.node_latency import _client, _drain, _start_node, _stop, slow_cancel_latencies  # noqa: E402

FLEET_SCENE = os.path.join(ROOT, "data", "fleet", "shelves_fleet.yaml")
OBJECTIVES = ("makespan", "total")


def _core(objective: str) -> dict[str, float]:
    """plan_fleet in-process on a freshly loaded scene (no cached world), under the same
    ``planning.time_budget`` as the node's plan (a budget makes the fleet search anytime:
    it searches longer than without one): seconds, value."""
    from dataclasses import replace

    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.base.termination import Termination
    from pathcoord_ros.core.coordinator.fleet import plan_fleet
    from pathcoord_ros.core.world.scene import load_scene

    scene = load_scene(FLEET_SCENE)
    spec = replace(scene.fleet, objective=objective)
    params = Params()
    t0, c0 = time.perf_counter(), time.process_time()
    plan = plan_fleet(scene, spec, params, Termination.after(params["planning.time_budget"]))
    return {"time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "makespan": plan.makespan, "total": plan.total_length}


def _node_and_core(repeats: int, domain: int) -> dict[str, Any]:
    """The node's compute_fleet_tour and the core's plan_fleet, alternated, per objective."""
    from pathcoord_interfaces.action import ComputeFleetTour
    from pathcoord_ros.core.world.scene import load_scene
    from pathcoord_ros.ros import conversions as conv
    from pathcoord_ros.ros.client import fleet_goal
    from pathcoord_ros.ros.tour_answer import seconds

    scene = load_scene(FLEET_SCENE)
    spec = scene.fleet
    proc = _start_node(domain, f"frame_id:={scene.frame_id}", f"robot_radius:={float(scene.robot_radius)}")
    _drain(proc, [])
    client = _client(domain, "fleet_client")
    out: dict[str, Any] = {o: {"latency_s": [], "planning_time_s": [], "core": []} for o in OBJECTIVES}
    try:
        client.wait_for_node()
        stamp = client.node.get_clock().now().to_msg()
        client.publish_obstacles(conv.obstacles_to_marker_array(scene.obstacles, "bench", scene.frame_id, stamp))
        for _ in range(repeats):
            for objective in OBJECTIVES:
                goal = fleet_goal(scene.goals, spec.starts, spec.names, objective, spec.return_to_start,
                                  frame=scene.frame_id, min_obstacles_stamp=stamp)
                t0 = time.perf_counter()
                status, r = client.compute_fleet_tour(goal)
                lat = time.perf_counter() - t0
                if r is None or r.error_code != ComputeFleetTour.Result.NONE:
                    raise RuntimeError(f"the node did not plan the fleet: {status} {r and r.error_msg}")
                row = out[objective]
                row["latency_s"].append(lat)
                row["planning_time_s"].append(seconds(r.planning_time))
                row.update(makespan=r.makespan, total=r.total_length,
                           goals_per_robot=[len(t.order) for t in r.tours])
                row["core"].append(_core(objective))
        return out
    finally:
        client.close()
        _stop(proc)


def _cancel_latency(repeats: int, domain: int) -> dict[str, Any]:
    """Seconds from a compute_fleet_tour cancel request to its CANCELED result (3 robots
    starting beside the shelves)."""
    import numpy as np

    def send(client: Any, obstacles: list, goals: Any, fb: Any) -> Any:
        lo = np.min([o.vertices.min(axis=0) for o in obstacles], axis=0)
        starts = lo - 1.0 + np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
        return client.send_fleet_goal(feedback=fb, goals=goals, robot_starts=starts)

    return slow_cancel_latencies(repeats, domain, "fleet_cancel_client", send)


def markdown(results: dict[str, Any]) -> str:
    """The BENCHMARKS.md section of these results."""
    med = statistics.median
    lines = [stamp_line(results["machine"]) + f" Median of {results['repeats']} goals per objective, node and "
             f"core alternated; load average {results['load_at_start']:.1f} at the start, "
             f"{results['load_at_end']:.1f} at the end.", "",
             "shelves_fleet (3 robots, 12 goals, 6 shelves), exact legs (lazy), every path fcl-verified:", "",
             "| objective | node `compute_fleet_tour` latency (client side) | node's own planning time | "
             "node overhead | core `plan_fleet` in-process, same budget (CPU) | makespan / total (node) | "
             "makespan / total (core) | goals per robot |", "|---|---|---|---|---|---|---|---|"]
    for objective, r in results["fleet"].items():
        lat, pl = med(r["latency_s"]), med(r["planning_time_s"])
        core = r["core"]
        c = core[-1]
        lines.append(f"| {objective} | {lat:.3f} s | {pl:.3f} s | {lat - pl:.3f} s | "
                     f"{med(x['time_s'] for x in core):.3f} s ({med(x['cpu_s'] for x in core):.3f} s) | "
                     f"{r['makespan']:.4f} / {r['total']:.4f} | {c['makespan']:.4f} / {c['total']:.4f} | "
                     f"{', '.join(map(str, r['goals_per_robot']))} |")
    c = results["cancel"]
    lat = c["cancel_latency_s"]
    lines += ["", f"`compute_fleet_tour` cancel (3 robots, 50 goals among 50 shelves, every pair planned, "
                  f"canceled during leg planning; "
                  f"target 0.5 s): median {med(lat):.3f} s, max {max(lat):.3f} s over {len(lat)} cancels, "
                  f"results {', '.join(sorted(set(c['statuses'])))}."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(ROOT, "bench", "results", "node_fleet.json"))
    args = ap.parse_args(argv)
    results: dict[str, Any] = {"machine": machine_stamp(), "repeats": args.repeats,
                               "load_at_start": os.getloadavg()[0]}
    base = 20 + os.getpid() % 70  # ROS domains base, base + 1, within the safe 0..101
    results["fleet"] = _node_and_core(args.repeats, base)
    results["cancel"] = _cancel_latency(args.repeats, base + 1)
    results["load_at_end"] = os.getloadavg()[0]
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(results, f, indent=1)
    with open(args.out.replace(".json", ".md"), "w") as f:
        f.write(markdown(results))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

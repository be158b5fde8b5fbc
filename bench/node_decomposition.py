"""How long a big mesh blocks the node: the obstacles callback decomposing in the node
(before) against the decomposition in a worker process (after), side by side (run by hand).

The node (PathCoordinator, in this process, in a MultiThreadedExecutor with the console
script's thread count) gets one MESH_RESOURCE marker of ``data/scenes/meshes/rack_200k.stl``
(215 040 triangles; test/meshgen.py writes it) with an empty mesh cache directory each
time, so every run decomposes. A probe node in the same executor runs a 20 ms timer in its
own callback group, and the bench thread calls the node's ``list_parameters`` service every
0.25 s: the longest gap between two timer callbacks and the slowest service answer, from
the publish until the obstacle is held, say how long the executor was held up. *before*
is today's conversion path forced in the callback (``defer=False``: the decomposition in
the obstacles callback, as the node did); *after* is the node as it is (the worker
process). Runs alternate before/after, ``--repeats`` times each.

    ROS_DOMAIN_ID=41 .venv/bin/python bench/node_decomposition.py [--repeats 2] [--mesh PATH]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from bench.common import machine_stamp, md_table, results_path, save_json, stamp_line  # noqa: E402

PERIOD = 0.02


def _marker(path: Path) -> Any:
    from visualization_msgs.msg import Marker

    m = Marker(ns="meshes", id=0, type=Marker.MESH_RESOURCE, action=Marker.ADD)
    m.header.frame_id = "map"
    m.mesh_resource = path.as_uri()
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    return m


def _one_run(mode: str, mesh: Path, domain: int) -> dict[str, Any]:
    """One node, one marker: the timer gaps and service answers until the obstacle is held."""
    import rclpy
    from rcl_interfaces.srv import ListParameters
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from visualization_msgs.msg import MarkerArray

    from pathcoord_ros.ros import conversions as conv
    from pathcoord_ros.ros import inputs
    from pathcoord_ros.ros.node import PathCoordinator
    from pathcoord_ros.ros.process import EXECUTOR_THREADS
    from pathcoord_ros.ros.qos import LATCHED_QOS

    real = conv.markers_to_updates

    def in_callback(*args: Any, **kw: Any) -> Any:
        kw["defer"] = False  # the decomposition in the obstacles callback, as before
        return real(*args, **kw)

    if mode == "before":
        inputs.conv.markers_to_updates = in_callback  # type: ignore[attr-defined]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    cache = tempfile.mkdtemp(prefix="pathcoord_bench_cache_")
    node = PathCoordinator(context=ctx, parameter_overrides=[Parameter("mesh.cache_dir", value=cache)])
    callback: list[float] = []
    take = node.store.take_obstacles

    def timed(*a: Any) -> None:
        s = time.monotonic()
        take(*a)
        callback.append(time.monotonic() - s)

    node.store.take_obstacles = timed  # type: ignore[method-assign]
    probe = Node("decomposition_probe", context=ctx)
    ticks: list[float] = []
    probe.create_timer(PERIOD, lambda: ticks.append(time.monotonic()), callback_group=MutuallyExclusiveCallbackGroup())
    pub = probe.create_publisher(MarkerArray, "obstacles", LATCHED_QOS)
    cli = probe.create_client(ListParameters, f"/{node.get_name()}/list_parameters")
    ex = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS, context=ctx)
    ex.add_node(node)
    ex.add_node(probe)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    answers: list[float] = []
    try:
        while pub.get_subscription_count() == 0 or not cli.service_is_ready():
            time.sleep(0.01)
        time.sleep(0.5)
        t0, c0 = time.monotonic(), time.process_time()
        pub.publish(MarkerArray(markers=[_marker(mesh)]))
        while node.inputs()["obstacles"] != ["meshes/0"]:
            if node.inputs()["rejected"]:
                raise RuntimeError(f"the mesh was rejected: {node.snapshot().rejected}")
            s = time.monotonic()
            fut = cli.call_async(ListParameters.Request())
            while not fut.done() and time.monotonic() - s < 60.0:
                time.sleep(0.002)
            if fut.done():
                answers.append(time.monotonic() - s)
            time.sleep(0.25)
        t1, c1 = time.monotonic(), time.process_time()
    finally:
        inputs.conv.markers_to_updates = real  # type: ignore[attr-defined]
        ex.shutdown()
        spin.join(timeout=10)
        node.destroy_node()
        probe.destroy_node()
        ctx.try_shutdown()
    during = [b - a for a, b in zip(ticks, ticks[1:]) if b > t0 and a < t1]
    return {"mode": mode, "held_after_s": t1 - t0, "process_cpu_s": c1 - c0, "obstacles_callback_s": sum(callback),
            "max_timer_gap_s": max(during, default=float("nan")),
            "max_service_answer_s": max(answers, default=float("nan")), "service_calls": len(answers)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--mesh", default="")
    ap.add_argument("--out", default=str(results_path("node_decomposition.json")))
    args = ap.parse_args(argv)
    from meshgen import ensure_big_meshes

    from pathcoord_ros.ros.process import EXECUTOR_THREADS

    mesh = Path(args.mesh) if args.mesh else ensure_big_meshes()
    domain = int(os.environ.get("ROS_DOMAIN_ID", "41"))
    stamp = machine_stamp()
    runs = []
    for _ in range(args.repeats):
        for mode in ("before", "after"):
            r = _one_run(mode, mesh, domain)
            print(r, flush=True)
            runs.append(r)
    save_json(Path(args.out).name, {"stamp": stamp, "mesh": str(mesh.relative_to(ROOT)), "runs": runs})

    def med(mode: str, key: str) -> float:
        return statistics.median(r[key] for r in runs if r["mode"] == mode)

    rows = [[mode, f"{med(mode, 'obstacles_callback_s'):.3f}", f"{med(mode, 'max_timer_gap_s'):.3f}",
             f"{med(mode, 'max_service_answer_s'):.3f}", f"{med(mode, 'held_after_s'):.1f}",
             f"{med(mode, 'process_cpu_s'):.1f}"]
            for mode in ("before", "after")]
    md = ["# The node: a 200k-triangle mesh marker, decomposed in the callback or in a worker (issue 19, item 5)", "",
          stamp_line(stamp), "",
          f"One MESH_RESOURCE marker of `{mesh.relative_to(ROOT)}` (empty mesh cache each run), medians of "
          f"{args.repeats} alternated runs, in the node's MultiThreadedExecutor "
          f"({EXECUTOR_THREADS} threads). *obstacles callback*: how long the obstacles subscription's callback ran "
          f"(its callback group, and a single-threaded executor, are held that long: later obstacles messages "
          f"wait); *max timer gap*: longest gap between two callbacks of a 20 ms timer in the same executor; *max "
          f"service answer*: slowest `list_parameters` answer, one call every 0.25 s; *held after*: from the "
          f"publish until the node holds the obstacle; *process CPU*: this process (node, probe and the bench's "
          f"polling; the worker's own CPU is not in it).", "",
          md_table(["decomposition", "obstacles callback [s]", "max timer gap [s]", "max service answer [s]",
                    "held after [s]", "process CPU [s]"], rows), ""]
    results_path("node_decomposition.md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

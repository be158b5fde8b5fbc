"""Soak test of the path_coordinator node: many typed plan_tour cycles with changing input.

Runs the node as its own process (``.venv/bin/path_coordinator`` with
config/path_coordinator.yaml, on a private ROS domain) and, from this process, for each
cycle:

1. publishes a MarkerArray that changes the obstacle set: 3-5 boxes with ids 0..4, each
   ADD/MODIFY (moved and resized) or DELETE, and every 50th cycle a DELETEALL first;
2. draws 4-8 new goals (in free space) and sends them IN the ``plan_tour`` request (the
   typed PlanTour service: no publish-then-call race for the goals) at once, with the
   obstacles' stamp as ``min_obstacles_stamp`` (the node waits for this cycle's
   obstacles, which still travel on their topic); with ``--no-stamp``, as before the
   stamp existed: no stamp, 50 ms after the obstacles;
3. checks the answer against this cycle's input: error code NONE, the answer's tour
   (and the latched ``tour``) through every goal of this cycle, and ``tour_markers``
   showing exactly this cycle's boxes. A GOAL_IN_OBSTACLE answer (impossible with this
   cycle's boxes, which keep the goals 0.25 m away) or markers of other boxes mean the
   node planned in an earlier cycle's world ("stale"): the call is repeated (after 50 ms,
   100 ms, ...) and counted as a stale retry, never as a loss;
4. reads the node's resident memory (VmRSS of /proc/PID/status).

Beside the plans, as a robot stack would (issue 14): a ``start`` PoseStamped at
``--start-hz`` (30 Hz; a pose outside the workspace, jittering by a millimetre) and a
second obstacle publisher at ``--obstacles-hz`` (5 Hz) re-publishing the same two
markers (namespace ``periodic``, away from the goals): a box with a 1 s ``lifetime``
(kept alive by the re-publishing) and a MESH_RESOURCE marker (a 32-triangle cylinder,
which the node converts once and then only moves). The node runs at the default log
level; its log lines per minute (by level) are reported.

Reported: requests sent / answered / lost (no answer within the timeout), successes and
failures by reason, stale retries, planning time percentiles, and VmRSS over the first
and the last 100 cycles (flat memory: the two windows agree to a few MiB).

    .venv/bin/python bench/soak.py [--cycles 1000] [--seed 0] [--start-hz 30] [--obstacles-hz 5]
        [--out bench/results/soak.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

ROOT = FsPath(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rclpy  # noqa: E402
from builtin_interfaces.msg import Duration  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from pathcoord_interfaces.srv import PlanTour  # noqa: E402
from pathcoord_ros.core.world.geometry import ConvexPolyhedron  # noqa: E402
from pathcoord_ros.ros import conversions as conv  # noqa: E402
from pathcoord_ros.ros.client import PathCoordinatorClient, tour_request  # noqa: E402
from pathcoord_ros.ros.node import LATCHED_QOS  # noqa: E402
from pathcoord_ros.ros.tour_answer import CODE_NAMES, seconds  # noqa: E402

FRAME = "map"
NS = "soak"
PERIODIC_NS = "periodic"
#: The robot's start: outside the workspace (and so outside every soak box).
START = np.array([-1.0, -1.0, -1.0])
MAX_BOXES = 5
WORKSPACE = np.array([[0.0, 0.0, 0.0], [10.0, 10.0, 3.0]])


def rss_kib(pid: int) -> int:
    """Resident set size of process ``pid`` in KiB (VmRSS)."""
    return memory_kib(pid)["VmRSS"]


def memory_kib(pid: int) -> dict[str, int]:
    """VmRSS and its parts RssAnon (heap: what grows in a leak), RssFile, RssShmem of process
    ``pid``, in KiB (/proc/PID/status)."""
    out: dict[str, int] = {}
    with open(f"/proc/{pid}/status", encoding="ascii") as f:
        for line in f:
            key = line.split(":", 1)[0]
            if key in ("VmRSS", "RssAnon", "RssFile", "RssShmem"):
                out[key] = int(line.split()[1])
    if "VmRSS" not in out:
        raise RuntimeError(f"no VmRSS for pid {pid}")
    return out


def random_boxes(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` boxes in the workspace, pairwise apart by at least 0.5 m (so goals fit between)."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    while len(out) < n:
        size = rng.uniform([0.4, 0.4, 0.5], [2.0, 2.0, 2.5])
        lo = rng.uniform(WORKSPACE[0], WORKSPACE[1] - size)
        hi = lo + size
        if all(np.any(lo > h + 0.5) or np.any(hi < lo2 - 0.5) for lo2, h in out):
            out.append((lo, hi))
    return out


def random_goals(rng: np.random.Generator, n: int, boxes: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    goals: list[np.ndarray] = []
    while len(goals) < n:
        g = rng.uniform(WORKSPACE[0] - 0.5, WORKSPACE[1] + 0.5)
        if all(np.any(g < lo - 0.25) or np.any(g > hi + 0.25) for lo, hi in boxes) and \
                all(np.linalg.norm(g - h) > 0.3 for h in goals):
            goals.append(g)
    return np.array(goals)


def obstacle_message(rng: np.random.Generator, cycle: int, stamp: Any = None) -> tuple[MarkerArray, list]:
    """This cycle's change of the obstacle set: ADD/MODIFY the ids in use, DELETE the rest
    (every marker stamped ``stamp``, when given)."""
    n = int(rng.integers(3, MAX_BOXES + 1))
    boxes = random_boxes(rng, n)
    msg = MarkerArray()
    if cycle % 50 == 49:
        msg.markers.append(Marker(ns=NS, action=Marker.DELETEALL))
    used = sorted(rng.choice(MAX_BOXES, size=n, replace=False).tolist())
    for k in range(MAX_BOXES):
        if k in used:
            lo, hi = boxes[used.index(k)]
            msg.markers.append(conv.obstacle_to_marker(ConvexPolyhedron.box(lo, hi, "b"), NS, k, FRAME))
        else:
            msg.markers.append(Marker(ns=NS, id=k, action=Marker.DELETE))
    if stamp is not None:
        for m in msg.markers:
            m.header.stamp = stamp
    return msg, boxes


def periodic_markers(mesh_path: str) -> MarkerArray:
    """The 5 Hz publisher's message: a box with a 1 s lifetime and a mesh, above the workspace."""
    box = conv.obstacle_to_marker(ConvexPolyhedron.box([2.0, 2.0, 8.0], [3.0, 3.0, 9.0], "b"), PERIODIC_NS, 0, FRAME)
    box.lifetime = Duration(sec=1)
    mesh = Marker(ns=PERIODIC_NS, id=1, type=Marker.MESH_RESOURCE, action=Marker.ADD)
    mesh.header.frame_id = FRAME
    mesh.mesh_resource = "file://" + mesh_path
    mesh.pose.position.x, mesh.pose.position.y, mesh.pose.position.z = 7.0, 7.0, 10.0
    mesh.pose.orientation.w = 1.0
    mesh.scale.x = mesh.scale.y = mesh.scale.z = 1.0
    return MarkerArray(markers=[box, mesh])


@dataclass
class NodeCommand:
    """How the node under test is started: ``root`` a checkout with its own ``.venv`` (None:
    this tree's node, from this interpreter's venv), ``prefix`` a command it runs under (a
    memory profiler: ``heaptrack -o FILE``), ``env`` added variables (an rmw profile),
    ``ros_args`` more ``--ros-args`` (``-p name:=value``)."""

    root: FsPath | None = None
    prefix: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    ros_args: list[str] = field(default_factory=list)


def node_pid(proc: subprocess.Popen) -> int:
    """The pid of the node's own process: ``proc`` itself, or, under a wrapper that forks
    (heaptrack), its descendant that runs ``path_coordinator``."""
    todo, seen = [proc.pid], []
    while todo:
        pid = todo.pop()
        seen.append(pid)
        try:
            todo += [int(c) for c in FsPath(f"/proc/{pid}/task/{pid}/children").read_text().split()]
        except OSError:
            pass
    for pid in reversed(seen):
        try:
            cmd = FsPath(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(a.endswith(b"path_coordinator") for a in cmd[:3]) and b"heaptrack" not in cmd[0]:
            return pid
    return proc.pid


class Soak:
    def __init__(self, domain: int, budget: float, failure_dir: str, start_hz: float = 0.0,
                 obstacles_hz: float = 0.0, log_level: str = "info", node: NodeCommand | None = None) -> None:
        node = node or NodeCommand()
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1",
                   ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
        env.update(node.env)
        root = node.root or ROOT
        exe = root / ".venv" / "bin" / "path_coordinator" if node.root else FsPath(sys.executable).parent / \
            "path_coordinator"
        self.log_path = FsPath(failure_dir) / "node.log"
        self.log = open(self.log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen(
            [*node.prefix, str(exe), "--ros-args", "--params-file", str(root / "config" / "path_coordinator.yaml"),
             "-p", f"planning.time_budget:={budget!r}", "-p", f"failure_dir:={failure_dir}",
             "--log-level", log_level, *node.ros_args],
            cwd=root, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("soak_client", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.api = PathCoordinatorClient(self.node, self.executor)
        self.obstacles_pub = self.api.publisher("obstacles")
        self.tour_cli = self.api.tour_cli
        self.tours: list[Path] = []
        self.markers: list[MarkerArray] = []
        self.node.create_subscription(Path, "tour", self.tours.append, LATCHED_QOS)
        self.node.create_subscription(MarkerArray, "tour_markers", self.markers.append, LATCHED_QOS)
        self.published = {"start": 0, "obstacles": 0}
        if start_hz > 0:
            self.start_pub = self.node.create_publisher(PoseStamped, "start", 10)
            rng = np.random.default_rng(1)

            def start() -> None:
                self.start_pub.publish(conv.point_to_pose_stamped(START + rng.uniform(-1e-3, 1e-3, 3), FRAME))
                self.published["start"] += 1

            self.node.create_timer(1.0 / start_hz, start)
        if obstacles_hz > 0:
            import trimesh

            mesh_path = str(FsPath(failure_dir) / "periodic_cylinder.stl")
            # A low-poly mesh (32 triangles): the point is the re-published MESH_RESOURCE path
            # (converted once, then only moved), not the planner's cost of many facets.
            trimesh.creation.cylinder(radius=0.5, height=1.0, sections=8).export(mesh_path)
            periodic = periodic_markers(mesh_path)
            self.periodic_pub = self.node.create_publisher(MarkerArray, "obstacles", LATCHED_QOS)

            def obstacles() -> None:
                self.periodic_pub.publish(periodic)
                self.published["obstacles"] += 1

            self.node.create_timer(1.0 / obstacles_hz, obstacles)

    def spin_until(self, cond: Any, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                return False
            if self.proc.poll() is not None:
                raise RuntimeError(f"the node exited with status {self.proc.returncode}; see {self.log_path}")
            self.executor.spin_once(timeout_sec=0.005)
        return True

    def ready(self) -> None:
        if not self.spin_until(lambda: self.tour_cli.service_is_ready()
                               and self.obstacles_pub.get_subscription_count() > 0, 1200.0):
            raise RuntimeError(f"the node did not come up; see {self.log_path}")

    def close(self) -> None:
        node = node_pid(self.proc) if self.proc.poll() is None else self.proc.pid
        if node != self.proc.pid:  # under a wrapper (heaptrack) that does not pass signals on
            with contextlib.suppress(ProcessLookupError):
                os.kill(node, signal.SIGINT)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()
        self.log.close()


def tour_has(path: Path, goals: np.ndarray) -> bool:
    pts = conv.path_to_points(path)
    return len(pts) > 0 and all(np.linalg.norm(pts - g, axis=1).min() < 1e-9 for g in goals)


def shows_boxes(markers: MarkerArray, boxes: list[tuple[np.ndarray, np.ndarray]]) -> bool:
    """The obstacles drawn in ``tour_markers`` are exactly ``boxes`` (by their bounds)."""
    drawn = []
    for m in markers.markers:
        if m.ns == "obstacles" and m.text.startswith(NS + "/"):  # the periodic publisher's aside
            p = np.array([[q.x, q.y, q.z] for q in m.points])
            drawn.append(np.concatenate([p.min(axis=0), p.max(axis=0)]))
    want = [np.concatenate([lo, hi]) for lo, hi in boxes]
    if len(drawn) != len(want):
        return False
    key = lambda a: tuple(np.round(a, 6))  # noqa: E731
    return sorted(map(key, drawn)) == sorted(map(key, want))


def window(values: list[int]) -> dict[str, float]:
    a = np.asarray(values, dtype=float) / 1024.0
    return {"mean_mib": round(float(a.mean()), 2), "min_mib": round(float(a.min()), 2),
            "max_mib": round(float(a.max()), 2)}


def machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "system": f"{platform.system()} {platform.release()}",
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def log_rates(log_path: FsPath, minutes: float) -> dict[str, Any]:
    """The node's log lines per minute, in total and by level ([INFO], [WARN], ...)."""
    levels: Counter[str] = Counter()
    total = 0
    with open(log_path, encoding="utf-8", errors="replace") as f:
        for line in f:
            total += 1
            if line.startswith("[") and "]" in line:
                levels[line[1:line.index("]")]] += 1
    per_min = max(minutes, 1e-9)
    return {"lines": total, "lines_per_minute": round(total / per_min, 1),
            "by_level_per_minute": {k: round(v / per_min, 1) for k, v in sorted(levels.items())},
            "by_level": dict(sorted(levels.items()))}


def run(cycles: int, seed: int, domain: int, budget: float, timeout: float, start_hz: float = 30.0,
        obstacles_hz: float = 5.0, log_level: str = "info", use_stamp: bool = True,
        node: NodeCommand | None = None) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    failure_dir = tempfile.mkdtemp(prefix="pathcoord_soak_")
    soak = Soak(domain, budget, failure_dir, start_hz, obstacles_hz, log_level, node)
    sent = answered = stale = 0
    outcomes: Counter[str] = Counter()
    stale_why: Counter[str] = Counter()
    rss: list[int] = []
    parts: dict[str, list[int]] = {"RssAnon": [], "RssFile": [], "RssShmem": []}
    plan_times: list[float] = []
    cycle_times: list[float] = []
    t_all = time.monotonic()
    try:
        soak.ready()
        pid = node_pid(soak.proc)
        rss_start = rss_kib(pid)
        for c in range(cycles):
            t_c = time.monotonic()
            stamp = soak.node.get_clock().now().to_msg() if use_stamp else None
            msg, boxes = obstacle_message(rng, c, stamp)
            goals = random_goals(rng, int(rng.integers(4, 9)), boxes)
            soak.obstacles_pub.publish(msg)
            request = tour_request(goals, frame=FRAME, min_obstacles_stamp=stamp)
            for attempt in range(20):
                if attempt or not use_stamp:  # with the stamp, the first call goes at once
                    soak.spin_until(lambda: False, 0.05 * (attempt + 1))  # let the obstacles land
                n_tours, n_markers = len(soak.tours), len(soak.markers)
                fut = soak.tour_cli.call_async(request)
                sent += 1
                if not soak.spin_until(fut.done, timeout):
                    outcomes["lost (no answer)"] += 1
                    break
                answered += 1
                resp = fut.result()
                if resp.error_code != PlanTour.Response.NONE:
                    if resp.error_code == PlanTour.Response.GOAL_IN_OBSTACLE:
                        stale += 1  # this cycle's obstacles had not arrived yet: ask again
                        stale_why["goal inside an obstacle of an earlier cycle"] += 1
                        continue
                    outcomes[f"failed: {CODE_NAMES.get(resp.error_code)} {resp.error_msg[:80]}"] += 1
                    break
                if not tour_has(resp.tour, goals):
                    outcomes["failed: the answer's tour misses a goal of the request"] += 1
                    break
                # This plan's tour_markers: the ones stamped as the answer's tour (a failed plan's
                # clearing message may still be on its way).
                stamp = (resp.tour.header.stamp.sec, resp.tour.header.stamp.nanosec)
                mine = lambda k=n_markers, st=stamp: [m for m in soak.markers[k:]  # noqa: E731
                                                      if m.markers and (m.markers[0].header.stamp.sec,
                                                                        m.markers[0].header.stamp.nanosec) == st]
                soak.spin_until(lambda n=n_tours, f=mine: len(soak.tours) > n and f(), timeout)
                if not (len(soak.tours) > n_tours and tour_has(soak.tours[-1], goals) and mine()):
                    outcomes["failed: no latched tour / tour_markers of the plan"] += 1
                    break
                if shows_boxes(mine()[-1], boxes):
                    outcomes["success"] += 1
                    plan_times.append(seconds(resp.planning_time))
                    break
                stale += 1  # planned with the previous cycle's obstacles: ask again
                stale_why["planned with an earlier cycle's obstacles"] += 1
            else:
                outcomes["stale 20 times"] += 1
            mem = memory_kib(pid)
            rss.append(mem["VmRSS"])
            for k, v in parts.items():
                v.append(mem.get(k, 0))
            cycle_times.append(time.monotonic() - t_c)
            if (c + 1) % 100 == 0:
                print(f"cycle {c + 1}/{cycles}: RSS {rss[-1] / 1024:.1f} MiB, {dict(outcomes)}, "
                      f"plans in an earlier cycle's world {stale}", flush=True)
        alive = soak.proc.poll() is None
        t_loop = time.monotonic() - t_all
    finally:
        soak.close()
    logs = log_rates(soak.log_path, t_loop / 60.0)
    saved = sorted(str(p) for p in FsPath(failure_dir).glob("*.yaml"))
    first, last = rss[:100], rss[-100:]
    pt = np.asarray(plan_times) if plan_times else np.zeros(1)
    return {
        "cycles": cycles, "seed": seed, "time_budget_s": budget, "min_obstacles_stamp": use_stamp,
        "plans_in_an_old_world": stale,
        "requests_sent": sent, "requests_answered": answered, "requests_lost": sent - answered,
        "stale_retries": stale, "stale_retries_by_reason": dict(stale_why), "outcomes": dict(outcomes),
        "node_alive_at_end": alive,
        "verification_failures_saved": saved,
        "rss_start_mib": round(rss_start / 1024.0, 2),
        "rss_first_100": window(first), "rss_last_100": window(last),
        "rss_growth_mib": round((np.mean(last) - np.mean(first)) / 1024.0, 2),
        "rss_second_100": window(rss[100:200]) if len(rss) >= 200 else None,
        # least-squares slope after the warm-up (cycles 101..N): a leak shows as a steady rise
        "rss_slope_kib_per_100_cycles": (round(float(np.polyfit(np.arange(100, len(rss)), rss[100:], 1)[0]) * 100, 1)
                                         if len(rss) >= 200 else None),
        "planning_time_s": {"median": round(float(np.median(pt)), 4), "p95": round(float(np.percentile(pt, 95)), 4),
                            "max": round(float(pt.max()), 4)},
        "cycle_time_s": {"median": round(float(np.median(cycle_times)), 4),
                         "max": round(float(np.max(cycle_times)), 4)},
        "wall_time_s": round(time.monotonic() - t_all, 1),
        "start_hz": start_hz, "obstacles_hz": obstacles_hz, "node_log_level": log_level,
        "published_beside": dict(soak.published), "node_log": logs,
        "rss_kib_per_cycle": rss,
        **memory_summary(rss, parts),
        "node_command": {"root": str(node.root) if node and node.root else None,
                         "prefix": node.prefix if node else [], "env": node.env if node else {},
                         "ros_args": node.ros_args if node else []},
        "machine": machine(),
    }


def memory_summary(rss: list[int], parts: dict[str, list[int]]) -> dict[str, Any]:
    """The growth the memory target is about: VmRSS (and its anonymous part, the heap) at the
    end against after the first 100 cycles (the warm-up: kernels, pools, caches filled),
    both as the mean of 10 cycles, and the growth of every further 100 cycles."""
    def at(values: list[int], end: int) -> float:
        return float(np.mean(values[max(0, end - 10):end])) / 1024.0

    out: dict[str, Any] = {f"{k.lower()}_kib_per_cycle": v for k, v in parts.items()}
    if len(rss) >= 110:
        out["rss_growth_after_100_mib"] = round(at(rss, len(rss)) - at(rss, 100), 2)
        out["rss_anon_growth_after_100_mib"] = round(at(parts["RssAnon"], len(rss)) - at(parts["RssAnon"], 100), 2)
        out["rss_growth_per_100_mib"] = [round(at(rss, e + 100) - at(rss, e), 2)
                                         for e in range(100, len(rss) - 99, 100)]
    return out


def markdown(r: dict[str, Any]) -> str:
    m = r["machine"]
    f, la = r["rss_first_100"], r["rss_last_100"]
    rows = [
        ("plan_tour cycles (typed service, goals in the request)",
         f"{r['cycles']} (seed {r['seed']}, 3-5 boxes ADD/MODIFY/DELETE and 4-8 new goals each cycle)"),
        ("requests sent / answered / lost", f"{r['requests_sent']} / {r['requests_answered']} / "
                                            f"{r['requests_lost']}"),
        ("outcomes", ", ".join(f"{k}: {v}" for k, v in sorted(r["outcomes"].items()))),
        ("obstacles' stamp in the request (min_obstacles_stamp)",
         "yes: called at once" if r.get("min_obstacles_stamp") else "no: called 50 ms after the obstacles"),
        ("plans in an earlier cycle's world (stale retries: asked again)",
         f"{r['stale_retries']}" + (" (" + ", ".join(f"{k}: {v}" for k, v in
                                                      sorted(r.get("stale_retries_by_reason", {}).items())) + ")"
                                    if r.get("stale_retries_by_reason") else "")),
        ("node alive at the end", "yes" if r["node_alive_at_end"] else "NO"),
        ("scenes saved after a failed verification", str(len(r["verification_failures_saved"]))),
        ("node VmRSS after start-up", f"{r['rss_start_mib']:.1f} MiB"),
        ("node VmRSS, cycles 1-100 (mean / min / max)", f"{f['mean_mib']:.1f} / {f['min_mib']:.1f} / "
                                                        f"{f['max_mib']:.1f} MiB"),
        (f"node VmRSS, cycles {r['cycles'] - 99}-{r['cycles']} (mean / min / max)",
         f"{la['mean_mib']:.1f} / {la['min_mib']:.1f} / {la['max_mib']:.1f} MiB"),
        ("growth, last 100 vs first 100 (means)", f"{r['rss_growth_mib']:+.2f} MiB"),
        ("growth after the first 100 cycles: VmRSS / RssAnon (means of 10 cycles)",
         "-" if "rss_growth_after_100_mib" not in r else f"{r['rss_growth_after_100_mib']:+.2f} / "
         f"{r['rss_anon_growth_after_100_mib']:+.2f} MiB (per 100 cycles: "
         + ", ".join(f"{v:+.1f}" for v in r["rss_growth_per_100_mib"]) + ")"),
        ("node VmRSS, cycles 101-200 (mean / min / max; after the warm-up)",
         "-" if not r["rss_second_100"] else f"{r['rss_second_100']['mean_mib']:.1f} / "
         f"{r['rss_second_100']['min_mib']:.1f} / {r['rss_second_100']['max_mib']:.1f} MiB"),
        ("VmRSS trend after the warm-up (least squares, cycles 101-N)",
         "-" if r["rss_slope_kib_per_100_cycles"] is None else f"{r['rss_slope_kib_per_100_cycles']:+.1f} KiB "
                                                              f"per 100 cycles"),
        ("planning time per plan (median / p95 / max)", f"{r['planning_time_s']['median']:.3f} / "
                                                        f"{r['planning_time_s']['p95']:.3f} / "
                                                        f"{r['planning_time_s']['max']:.3f} s"),
        ("beside the plans", f"start at {r.get('start_hz', 0):g} Hz ({r.get('published_beside', {}).get('start', 0)} "
                             f"messages), obstacles at {r.get('obstacles_hz', 0):g} Hz "
                             f"({r.get('published_beside', {}).get('obstacles', 0)} messages: a box with a 1 s "
                             f"lifetime and a 32-triangle mesh)"),
        (f"node log lines per minute (level {r.get('node_log_level', 'warn')})",
         "-" if "node_log" not in r else f"{r['node_log']['lines_per_minute']:.1f} ("
         + ", ".join(f"{k} {v:.1f}" for k, v in r["node_log"]["by_level_per_minute"].items()) + ")"),
        ("wall time", f"{r['wall_time_s']:.0f} s"),
    ]
    out = ["# Soak test of the path_coordinator node (bench/soak.py)", "",
           f"Machine: {m['cpu']}, {m['cores']} cores; {m['system']}; Python {m['python']}, numpy {m['numpy']}. "
           f"Date: {m['date']}.", "", "| quantity | value |", "|---|---|"]
    out += [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "58")),
                    help="ROS domain id, within the safe 0..101 (default: ROS_DOMAIN_ID, else 58)")
    ap.add_argument("--budget", type=float, default=30.0, help="the node's planning.time_budget [s]")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for one answer")
    ap.add_argument("--start-hz", type=float, default=30.0, help="rate of the start publisher (0: none)")
    ap.add_argument("--obstacles-hz", type=float, default=5.0,
                    help="rate of the second, periodic obstacles publisher (0: none)")
    ap.add_argument("--log-level", default="info", help="the node's --log-level (default %(default)s)")
    ap.add_argument("--no-stamp", action="store_true",
                    help="no min_obstacles_stamp: call 50 ms after the obstacles, as before the stamp existed")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "soak.json"))
    ap.add_argument("--md", default=None, help="markdown table (default: --out with .md)")
    ap.add_argument("--node-root", default=None,
                    help="run the node of another checkout (its .venv and config), e.g. the previous commit's")
    ap.add_argument("--node-prefix", default="", help="a command the node runs under, e.g. 'heaptrack -o FILE'")
    ap.add_argument("--node-env", action="append", default=[], metavar="NAME=VALUE",
                    help="an environment variable for the node only (repeatable)")
    ap.add_argument("--node-arg", action="append", default=[], metavar="ARG",
                    help="one more --ros-args argument for the node (repeatable: --node-arg=-p --node-arg=x:=1)")
    a = ap.parse_args(argv)
    if a.cycles < 1:
        ap.error("--cycles must be >= 1")
    node = NodeCommand(root=FsPath(a.node_root).resolve() if a.node_root else None,
                       prefix=shlex.split(a.node_prefix), env=dict(e.split("=", 1) for e in a.node_env),
                       ros_args=a.node_arg)
    r = run(a.cycles, a.seed, a.domain, a.budget, a.timeout, a.start_hz, a.obstacles_hz, a.log_level,
            use_stamp=not a.no_stamp, node=node)
    out = FsPath(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(r, indent=1) + "\n")
    md = FsPath(a.md) if a.md else out.with_suffix(".md")
    md.write_text(markdown(r))
    print(markdown(r))
    ok = r["requests_lost"] == 0 and r["node_alive_at_end"] and not r["verification_failures_saved"]
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The path_coordinator console script as a separate process, driven over ROS 2.

The node runs as ``.venv/bin/path_coordinator --ros-args --params-file
config/path_coordinator.yaml`` on a private ROS domain; the client side is in-process
(its own rclpy Context), and the demo client runs as a second process.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from common import PROCESS_DISCOVERY, init_context, process_env, ros_domain
from nav_msgs.msg import Path
from visualization_msgs.msg import MarkerArray

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.world import World
from pathcoord_ros.ros import conversions as conv
from pathcoord_ros.ros.client import PathCoordinatorClient

DOMAIN = ros_domain(1)

ROOT = FsPath(__file__).resolve().parents[1]
BIN = FsPath(sys.executable).parent
NODE_EXE = BIN / "path_coordinator"
DEMO_EXE = BIN / "pathcoord_demo"
LIFECYCLE_EXE = BIN / "path_coordinator_lifecycle"
TIMEOUT = 40.0
FRAME = "map"

BOXES = [("racks", 1, [2.0, -1.0, -1.0], [3.0, 1.0, 1.0]), ("racks", 2, [5.0, 1.0, -1.0], [6.0, 3.0, 1.0])]
GOALS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.0, 0.0], [7.0, 2.0, 0.2], [1.0, 3.0, 0.5]])
START = np.array([-1.0, -1.0, 0.0])

pytestmark = pytest.mark.skipif(not NODE_EXE.exists(),
                                reason=f"{NODE_EXE} not installed (run scripts/venv.sh)")


def box_markers(stamp: Any = None) -> MarkerArray:
    return MarkerArray(markers=[conv.obstacle_to_marker(ConvexPolyhedron.box(lo, hi, "b"), ns, i, FRAME, stamp)
                                for ns, i, lo, hi in BOXES])


def child_env() -> dict[str, str]:
    return process_env(DOMAIN, MPLBACKEND="Agg")


class NodeProcess:
    """The node as a child process, its output collected line by line."""

    def __init__(self, *params: str, namespace: str | None = None, exe: FsPath = NODE_EXE) -> None:
        extra = [a for p in params for a in ("-p", p)]
        if namespace:
            extra += ["-r", f"__ns:={namespace}"]
        self.proc = subprocess.Popen(
            [str(exe), "--ros-args", "--params-file", str(ROOT / "config" / "path_coordinator.yaml"),
             "-p", "planning.time_budget:=30.0", *extra],
            cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_line(self, text: str, timeout: float = TIMEOUT) -> None:
        end = time.monotonic() + timeout
        while not any(text in ln for ln in self.lines):
            if self.proc.poll() is not None:
                raise AssertionError(f"node exited with {self.proc.returncode}:\n{self.output()}")
            if time.monotonic() > end:
                raise AssertionError(f"node did not log {text!r} within {timeout:g} s:\n{self.output()}")
            time.sleep(0.02)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
                raise AssertionError(f"node did not exit within {timeout:g} s of signal {sig}:\n"
                                     f"{self.output()}") from None
        self.reader.join(5)
        return self.proc.returncode


@pytest.fixture(scope="module")
def node_process() -> Iterator[NodeProcess]:
    p = NodeProcess()
    try:
        p.wait_line("ready:")
        yield p
    finally:
        p.stop()


@pytest.fixture
def client() -> Iterator[PathCoordinatorClient]:
    """The project's client class in its own context (spinning itself), on the test domain."""
    c = PathCoordinatorClient.standalone("process_test_client", context=init_context(DOMAIN, PROCESS_DISCOVERY),
                                         timeout=TIMEOUT)
    try:
        yield c
    finally:
        c.close()


def at(client: PathCoordinatorClient, prefix: str) -> PathCoordinatorClient:
    """A client of the node in namespace ``prefix``, on the same client node and executor."""
    return PathCoordinatorClient(client.node, client.executor, prefix=prefix, timeout=TIMEOUT)


def test_console_script_round_trip(node_process, client):
    client.wait_for_node()
    stamp = client.node.get_clock().now().to_msg()
    client.publish_obstacles(box_markers(stamp))
    # Goals, start and the obstacles' stamp in the request: one call, no publish-then-call
    # race (the node waits for this obstacle set if it is still on its way).
    resp = client.plan_tour(goals=GOALS, start=START, min_obstacles_stamp=stamp)
    assert resp.error_code == PlanTour.Response.NONE, f"{resp.error_msg}\n{node_process.output()}"
    assert (resp.obstacles_stamp.sec, resp.obstacles_stamp.nanosec) == (stamp.sec, stamp.nanosec)
    answer = json.loads(resp.details_json)
    assert answer["goals"] == len(GOALS) and answer["obstacles"] == len(BOXES) and answer["start"] == START.tolist()
    assert sorted(resp.order) == list(range(len(GOALS)))
    paths = client.subscribe(Path, "tour")  # created after the plan
    client.spin_until(lambda: paths, "the latched tour")
    pts = conv.path_to_points(paths[-1])
    assert np.allclose(pts, conv.path_to_points(resp.tour))
    assert np.allclose(pts[0], pts[-1]) and np.allclose(pts[0], START)
    for i, g in enumerate(GOALS):
        assert np.linalg.norm(pts - g, axis=1).min() < 1e-9, f"goal {i} is not on the tour"
    world = World([ConvexPolyhedron.box(lo, hi, f"{ns}/{i}") for ns, i, lo, hi in BOXES])
    assert not world.segments_blocked(pts[:-1], pts[1:]).any()
    assert np.isclose(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum(), resp.length, rtol=1e-9)

    # Fed by the goals topic (an empty request): the topic's goals, no start.
    client.publish("goals", conv.goals_to_pose_array(GOALS[:3], FRAME))
    node_process.wait_line("goals: 3 poses accepted")
    resp = client.plan_tour()
    assert resp.error_code == PlanTour.Response.NONE, resp.error_msg
    assert sorted(resp.order) == [0, 1, 2] and json.loads(resp.details_json)["start"] is None
    # A bad pose refuses the whole request by its index.
    bad = GOALS.copy()
    bad[2, 1] = float("nan")
    resp = client.plan_tour(goals=bad)
    assert resp.error_code == PlanTour.Response.INVALID_GOAL and "goal 2" in resp.error_msg, resp.error_msg

    plan = conv.path_to_points(client.plan_path(GOALS[0], GOALS[1]))
    assert len(plan) >= 3 and np.allclose(plan[[0, -1]], GOALS[:2])
    assert not world.segments_blocked(plan[:-1], plan[1:]).any()


def test_a_new_clients_first_call_waits_for_that_service_not_only_for_the_node(node_process):
    """A client that calls ``plan_path`` and ``plan_tour`` the moment it exists gets
    both answers: each call waits until its own service is discovered (a request sent
    before that is lost without an error; the demo's ``plan_path`` once timed out so)."""
    c = PathCoordinatorClient.standalone("first_call_client", context=init_context(DOMAIN, PROCESS_DISCOVERY),
                                         timeout=20.0)
    try:
        plan = conv.path_to_points(c.plan_path([-1.0, -1.0, 0.0], [0.0, 5.0, 0.0]))
        assert len(plan) >= 2 and np.allclose(plan[[0, -1]], [[-1.0, -1.0, 0.0], [0.0, 5.0, 0.0]])
        assert c.plan_tour(goals=[[0.0, 5.0, 0.0], [1.0, 6.0, 0.0]]).error_code == PlanTour.Response.NONE
    finally:
        c.close()


def _malloc_arenas(pid: int) -> int:
    """glibc's non-main malloc arenas of a process: each a heap at a 64 MiB boundary, its
    read-write start followed at once by the unused rest of its reservation (no access)."""
    maps = [ln.split() for ln in FsPath(f"/proc/{pid}/maps").read_text().splitlines()]
    n = 0
    for a, b in zip(maps, maps[1:]):
        lo, hi = (int(x, 16) for x in a[0].split("-"))
        if (lo % (64 << 20) == 0 and a[1] == "rw-p" and len(a) == 5 and len(b) == 5 and b[1] == "---p"
                and int(b[0].split("-")[0], 16) == hi):
            n += 1
    return n


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's arenas")
def test_the_node_process_allocates_from_one_malloc_arena(node_process, client):
    """The console script limits malloc to one arena before the node's module is imported
    (ros/entry.py): threads started by the import (numpy's OpenBLAS, rclpy's) used to make
    arenas of their own, which kept freed memory (the soak's RSS creep, issue 20)."""
    client.wait_for_node(action=False)
    assert client.plan_tour(goals=GOALS).error_code == PlanTour.Response.NONE
    assert len(os.listdir(f"/proc/{node_process.proc.pid}/task")) > 4  # the node's threads are there
    assert _malloc_arenas(node_process.proc.pid) == 0


def test_compute_tour_across_processes_feedback_cancel_busy(client):
    """The action from another process: feedback, a second goal rejected at goal time and
    plan_tour BUSY while it runs, then cancel (CANCELED, nothing published, the node
    ready), then an open tour."""
    p = NodeProcess("mga.generations:=100000", "mga.population:=100", namespace="/act")
    try:
        p.wait_line("ready:")
        act = at(client, "/act")
        act.wait_for_node()
        tours = act.subscribe(Path, "tour")
        act.publish_obstacles(box_markers())
        p.wait_line("2 obstacles now")
        feedback: list[Any] = []
        handle = act.send_goal(goals=GOALS, feedback=feedback.append)
        assert handle.accepted
        act.spin_until(lambda: any(f.stage == "legs" for f in feedback), "feedback of the legs stage")
        busy = act.plan_tour(goals=GOALS)
        assert busy.error_code == PlanTour.Response.BUSY, busy.error_msg
        assert not act.send_goal(goals=GOALS).accepted  # rejected at goal time, as Nav2's servers do
        t0 = time.monotonic()
        act.cancel(handle)
        status, result = act.goal_result(handle)
        print(f"cancel across processes answered after {time.monotonic() - t0:.3f} s")
        assert status == GoalStatus.STATUS_CANCELED and result.error_code == PlanTour.Response.CANCELED
        act.pause(0.3)
        assert tours == [], "a canceled plan published a tour"
        assert [f.legs_done for f in feedback] == sorted(f.legs_done for f in feedback)
        # The node is ready: an open tour over two visible goals, through the action.
        status, res = act.compute_tour(goals=[[0.0, 5.0, 0.0], [1.0, 6.0, 0.0]], open_tour=True)
        assert status == GoalStatus.STATUS_SUCCEEDED and res.error_code == PlanTour.Response.NONE, res.error_msg
        assert len(res.leg_lengths) == 1 and np.isclose(res.length, math.sqrt(2))
        assert "Traceback" not in p.output(), p.output()
    finally:
        p.stop(signal.SIGINT)


def test_demo_client_process(node_process, tmp_path):
    png = tmp_path / "tour.png"
    res = subprocess.run([str(DEMO_EXE), "--png", str(png), "--timeout", "30"], cwd=ROOT, env=child_env(),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, (f"pathcoord_demo failed:\n{res.stdout}\n{res.stderr}\n"
                                 f"node:\n{node_process.output()}")
    assert "tour length" in res.stdout and "order" in res.stdout
    # the action's progress, stage by stage, with the legs counted up
    assert "progress: legs" in res.stdout and "progress: done" in res.stdout, res.stdout
    assert "(closed)" in res.stdout
    # the typed service, an open tour
    res2 = subprocess.run([str(DEMO_EXE), "--service", "--open", "--timeout", "30"], cwd=ROOT, env=child_env(),
                          capture_output=True, text=True, timeout=120)
    assert res2.returncode == 0, f"{res2.stdout}\n{res2.stderr}\nnode:\n{node_process.output()}"
    assert "(open)" in res2.stdout and "progress:" not in res2.stdout, res2.stdout
    assert png.exists() and png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The demo sends its obstacles' stamp: its first tour is planned among its obstacles
    # (issue 20: it used to plan among 0 and publish a tour through the shelves).
    plans = [ln for ln in node_process.lines if "compute_tour: planning" in ln]
    assert plans and "among 0 obstacles" not in plans[0], plans


def test_demo_leaves_the_nodes_parameters_and_other_obstacles_alone(client, tmp_path):
    # Issue 14, point 4: a robot's node in /robot, with its own obstacle and a non-default
    # robot_radius; the demo runs against it and must leave both as they were.
    p = NodeProcess("robot_radius:=0.05", namespace="/robot")
    try:
        p.wait_line("ready:")
        robot = at(client, "/robot")
        robot.wait_for_node(action=False)
        own = conv.obstacle_to_marker(ConvexPolyhedron.box([40, 40, 0], [41, 41, 1], "b"), "robot_world", 1, FRAME)
        robot.publish_obstacles([own])
        p.wait_line("1 obstacles now")
        res = subprocess.run([str(DEMO_EXE), "--timeout", "30", "--ros-args", "-r", "__ns:=/robot"], cwd=ROOT,
                             env=child_env(), capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, f"{res.stdout}\n{res.stderr}\nnode:\n{p.output()}"
        assert "set the node's" not in res.stdout
        values = robot.get_parameters(["frame_id", "robot_radius"])
        assert (values[0].string_value, values[1].double_value) == (FRAME, 0.05)
        # The node's world: the robot's obstacle only (the demo deleted just its own namespace).
        deadline = time.monotonic() + TIMEOUT
        while True:
            robot.pause(0.3)
            resp = robot.plan_tour(goals=[[0.0, 0.0, 0.5], [1.0, -1.0, 0.5]])
            if resp.error_code == PlanTour.Response.NONE and json.loads(resp.details_json)["obstacles"] == 1:
                break
            assert time.monotonic() < deadline, f"last answer {resp.error_msg}\nnode:\n{p.output()}"
    finally:
        p.stop()


def _stacks(pid: int) -> str:
    """What a process that does not end is doing: each thread's kernel wait channel and
    state (``/proc``), for the failure message."""
    out = []
    for task in sorted(os.listdir(f"/proc/{pid}/task")):
        try:
            stat = open(f"/proc/{pid}/task/{task}/stat").read().split(") ")[-1].split()[0]
            wchan = open(f"/proc/{pid}/task/{task}/wchan").read().strip() or "-"
            comm = open(f"/proc/{pid}/task/{task}/comm").read().strip()
        except OSError:
            continue
        out.append(f"  {task} {comm}: state {stat}, waiting in {wchan}")
    return "\n".join(out)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_node_by_itself_with_its_log_flushed(sig):
    # Issue 20, point 6: the process ends by itself (no SIGKILL), status 0, and its last
    # line (the shutdown's timing) is in the log. How long it takes is measured by
    # bench/node_latency.py (no timing assertions in tests).
    p = NodeProcess()
    try:
        p.wait_line("ready:")
        t0 = time.monotonic()
        p.proc.send_signal(sig)
        try:
            rc = p.proc.wait(30)
        except subprocess.TimeoutExpired:
            stacks = _stacks(p.proc.pid)
            p.proc.send_signal(signal.SIGUSR1)      # the node writes its Python stacks
            time.sleep(2.0)
            pytest.fail(f"still running 30 s after {signal.Signals(sig).name}; its threads:\n{stacks}\n"
                        f"node (its stacks last):\n{p.output()}")
        took = time.monotonic() - t0
        p.reader.join(5)
    finally:
        p.stop(signal.SIGKILL)
    print(f"{signal.Signals(sig).name}: the node exited after {took:.3f} s")
    assert rc == 0, p.output()
    out = p.output()
    assert "Traceback" not in out, out
    assert f"shutdown after {signal.Signals(sig).name}:" in p.lines[-1] and "exiting" in p.lines[-1], out


def test_sigusr1_writes_the_nodes_stacks_and_it_goes_on():
    # what a node that does not answer or end is doing: every thread's Python stack on
    # stderr (faulthandler), and the node still serves and shuts down in order after it
    p = NodeProcess()
    try:
        p.wait_line("ready:")
        p.proc.send_signal(signal.SIGUSR1)
        p.wait_line("most recent call first")
        p.wait_line("spin_until_stopped")          # the main thread, spinning
        assert p.proc.poll() is None
        assert p.stop() == 0
        assert "shutdown after SIGINT:" in p.lines[-1], p.output()
    finally:
        p.stop(signal.SIGKILL)


@pytest.mark.parametrize("exe", [NODE_EXE, LIFECYCLE_EXE], ids=["node", "lifecycle"])
def test_sigint_during_a_long_plan_answers_the_caller_and_exits_cleanly(client, exe):
    # A deliberately slow plan (100000 MGA generations per blocked goal pair, bounded only
    # by the 30 s budget); Ctrl-C must not wait for it, but the caller gets an answer
    # before the node is destroyed (issue 14, point 8), and nothing is left unretrieved.
    # In its own namespace, apart from the module's node (all the node's names are relative).
    p = NodeProcess("mga.generations:=100000", "mga.population:=100", namespace="/slow", exe=exe)
    try:
        slow = at(client, "/slow")
        if exe == LIFECYCLE_EXE:
            slow.lifecycle_up()
        p.wait_line("ready:")
        assert "/slow/plan_tour" in p.output()
        slow.wait_for_node(action=False)
        slow.publish_obstacles(box_markers())
        slow.publish("goals", conv.goals_to_pose_array(GOALS, FRAME))
        p.wait_line("goals: 5 poses accepted")
        p.wait_line("2 obstacles now")
        fut = slow.tour_cli.call_async(PlanTour.Request())  # the topic's goals
        slow.spin_until(lambda: any("plan_tour: planning" in ln for ln in p.lines), "the plan to start")
        slow.pause(0.5)
        assert not fut.done(), "the plan was not slow enough for this test"
        rc = p.stop(signal.SIGINT, timeout=10.0)
        assert rc == 0, p.output()
        resp = slow.wait(fut, "the answer of the interrupted plan_tour", timeout=10.0)
        assert resp.error_code == PlanTour.Response.SHUTTING_DOWN and "shutting down" in resp.error_msg, \
            resp.error_msg
        out = p.output()
        assert "Traceback" not in out and "never retrieved" not in out and "Destroyable" not in out, out
    finally:
        p.stop(signal.SIGKILL)


def test_demo_fallback_plot(tmp_path):
    # The demo's own minimal plot (used when pathcoord_ros.plot is missing or fails).
    from pathcoord_ros.core.world.scene import load_scene
    from pathcoord_ros.ros.demo_client import _fallback_plot, default_scene_path

    scene = load_scene(default_scene_path())
    n = len(scene.goals)
    order = list(range(n))
    path = np.vstack([scene.start, scene.goals, scene.start])
    out = tmp_path / "fallback.png"
    _fallback_plot({"goals": scene.goals.tolist(), "order": order, "tour_path": path.tolist(),
                    "tour_length": 1.0, "start": scene.start.tolist()}, scene, str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


@pytest.mark.parametrize("param, words", [("mga.population:=1", "mga.population"),
                                          ("hopfield.A:=50", "double"),
                                          ("tsp.solver:=annealing", "tsp.solver")])
def test_bad_start_up_parameter_exits_2_with_the_reason(param, words):
    res = subprocess.run([str(NODE_EXE), "--ros-args", "-p", param], cwd=ROOT, env=child_env(),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "bad parameter" in res.stderr and words in res.stderr, res.stderr
    assert "Traceback" not in res.stderr, res.stderr

"""A colcon workspace holding both packages builds, and the node runs the way ``ros2 run``
finds it (README, "In a colcon workspace").

The workspace is a clone-like copy of this repository under ``src/pathcoord_ros`` with
the symlink ``src/pathcoord_interfaces -> pathcoord_ros/pathcoord_interfaces`` (colcon
does not look for packages inside a package's folder). The virtual environment's prefix
is the underlay, as a sourced ``/opt/ros/jazzy`` would be on a Jazzy system. After
``colcon build``, with ``install/setup.bash`` sourced, ament_index resolves both packages
into ``install/``, the typed interfaces import from there, and the executable
``lib/pathcoord_ros/path_coordinator`` answers a ``plan_tour`` request from this process.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from common import FRESH_INSTALL_START, PROCESS_DISCOVERY, REPO, init_context, process_env, ros_domain
from rclpy.executors import SingleThreadedExecutor

from pathcoord_interfaces.srv import PlanTour
from pathcoord_ros.ros import conversions as conv

VENV = Path(sys.prefix)
COLCON = VENV / "bin" / "colcon"
DOMAIN = ros_domain(3)
TIMEOUT = 60.0
_IGNORE = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "*.egg-info", "__pycache__",
                                 ".pytest_cache", ".ruff_cache", ".hypothesis", "*.png")

pytestmark = pytest.mark.skipif(not COLCON.exists() or shutil.which("cmake") is None,
                                reason="colcon (requirements-dev.txt) or cmake not installed")


def underlay_env() -> dict[str, str]:
    """The environment of a shell with the ROS underlay (here: the venv) sourced."""
    env = {k: v for k, v in process_env(DOMAIN).items()
           if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH")}
    env.update(PATH=f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}", AMENT_PREFIX_PATH=str(VENV),
               CMAKE_PREFIX_PATH=str(VENV))
    return env


def sourced(ws: Path, command: str) -> list[str]:
    return ["bash", "-c", f"source {ws / 'install' / 'setup.bash'} && {command}"]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("colcon_ws")
    src = ws / "src"
    shutil.copytree(REPO, src / "pathcoord_ros", ignore=_IGNORE)
    (src / "pathcoord_interfaces").symlink_to(Path("pathcoord_ros") / "pathcoord_interfaces")
    listed = subprocess.run([str(COLCON), "list", "--names-only"], cwd=ws, env=underlay_env(),
                            capture_output=True, text=True, timeout=120)
    assert sorted(listed.stdout.split()) == ["pathcoord_interfaces", "pathcoord_ros"], listed
    res = subprocess.run([str(COLCON), "build", "--event-handlers", "console_direct-",
                          "--cmake-args", "-DBUILD_TESTING=OFF"],
                         cwd=ws, env=underlay_env(), capture_output=True, text=True, timeout=1200)
    assert res.returncode == 0, f"colcon build failed:\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}"
    return ws


def test_colcon_workspace_packages_resolve_to_the_install_space(workspace, tmp_path):
    code = ("from ament_index_python.packages import get_package_prefix as p; "
            "import pathcoord_interfaces.srv as s, pathcoord_ros.ros.node as n; "
            "print(p('pathcoord_ros'), p('pathcoord_interfaces'), s.__file__, n.__file__)")
    res = subprocess.run(sourced(workspace, f"{VENV / 'bin' / 'python'} -c \"{code}\""), cwd=tmp_path,
                         env=underlay_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    ros_prefix, if_prefix, if_file, node_file = res.stdout.split()
    install = workspace / "install"
    assert Path(ros_prefix) == install / "pathcoord_ros" and Path(if_prefix) == install / "pathcoord_interfaces"
    assert Path(if_file).is_relative_to(install / "pathcoord_interfaces"), if_file
    assert Path(node_file).is_relative_to(install / "pathcoord_ros"), node_file
    for f in ("path_coordinator.yaml", "path_coordinator.rviz", "demo_scene.yaml"):
        assert (install / "pathcoord_ros" / "share" / "pathcoord_ros" / "config" / f).is_file(), f
    assert (install / "pathcoord_interfaces" / "share" / "pathcoord_interfaces" / "srv" / "PlanTour.srv").is_file()


def test_colcon_installed_node_runs_and_answers_plan_tour(workspace, tmp_path):
    # What `ros2 run pathcoord_ros path_coordinator` executes: <prefix>/lib/<package>/<executable>.
    exe = workspace / "install" / "pathcoord_ros" / "lib" / "pathcoord_ros" / "path_coordinator"
    params = workspace / "install" / "pathcoord_ros" / "share" / "pathcoord_ros" / "config" / "path_coordinator.yaml"
    proc = subprocess.Popen(sourced(workspace, f"exec {exe} --ros-args --params-file {params}"), cwd=tmp_path,
                            env=underlay_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(ln.rstrip("\n") for ln in proc.stdout), daemon=True)
    reader.start()
    ctx = init_context(DOMAIN, PROCESS_DISCOVERY)
    node = rclpy.create_node("colcon_test_client", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        cli = node.create_client(PlanTour, "plan_tour")
        end = time.monotonic() + FRESH_INSTALL_START
        while not cli.service_is_ready():
            assert proc.poll() is None, "node exited:\n" + "\n".join(lines)
            assert time.monotonic() < end, "no plan_tour service:\n" + "\n".join(lines)
            executor.spin_once(timeout_sec=0.05)
        goals = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
        fut = cli.call_async(PlanTour.Request(goals=conv.goals_to_pose_array(goals, "map")))
        end = time.monotonic() + TIMEOUT
        while not fut.done():
            assert time.monotonic() < end, "no answer:\n" + "\n".join(lines)
            executor.spin_once(timeout_sec=0.05)
        resp = fut.result()
        assert resp.error_code == PlanTour.Response.NONE, resp.error_msg
        assert sorted(resp.order) == [0, 1, 2] and np.isclose(resp.length, 2.0 + np.sqrt(2.0))
    finally:
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            raise AssertionError("node did not exit within 20 s of SIGINT:\n" + "\n".join(lines)) from None
        reader.join(5)
    out = "\n".join(lines)
    assert rc == 0 and "Traceback" not in out, out
    assert "[path_coordinator]" in out

"""The package installs the ament way and runs the way ``ros2 run`` finds it.

Installs a copy of the source tree into a temporary prefix exactly as colcon's
ament_python build does (``setup.py install --prefix P --single-version-externally-managed
--record ...``), then, with ``AMENT_PREFIX_PATH=P``, resolves the package and its
executable through ament_index_python as ``ros2 run pathcoord_ros path_coordinator``
does, and runs that executable from the installed files only.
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

import pytest
import yaml
from common import FRESH_INSTALL_START, process_env, ros_domain

ROOT = Path(__file__).resolve().parents[1]
PKG = "pathcoord_ros"
DOMAIN = ros_domain(2)
TIMEOUT = FRESH_INSTALL_START

_IGNORE = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "*.egg-info", "__pycache__",
                                 ".pytest_cache", ".ruff_cache", ".hypothesis", "bench", "test", "*.png")


@pytest.fixture(scope="module")
def prefix(tmp_path_factory) -> Path:
    """The temporary install prefix, with the package installed into it."""
    tmp = tmp_path_factory.mktemp("ament")
    src, pre = tmp / "src", tmp / "install"
    shutil.copytree(ROOT, src, ignore=_IGNORE)
    res = subprocess.run(
        [sys.executable, "setup.py", "-q", "build", "--build-base", str(tmp / "build"), "install",
         "--prefix", str(pre), "--single-version-externally-managed", "--record", str(tmp / "rec.txt")],
        cwd=src, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f"setup.py install failed:\n{res.stdout}\n{res.stderr}"
    return pre


def site_packages(pre: Path) -> Path:
    sp = pre / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    assert (sp / PKG / "__init__.py").is_file(), f"package not installed under {sp}"
    return sp


def installed_env(pre: Path) -> dict[str, str]:
    """The environment a sourced install space gives: its prefix and its site-packages only."""
    return process_env(DOMAIN, AMENT_PREFIX_PATH=str(pre), PYTHONPATH=str(site_packages(pre)))


def test_ament_layout(prefix, monkeypatch):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    assert Path(get_package_prefix(PKG)) == prefix
    share = Path(get_package_share_directory(PKG))
    assert share == prefix / "share" / PKG
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PKG).is_file()
    assert (share / "package.xml").is_file()
    for f in ("path_coordinator.yaml", "demo_scene.yaml", "path_coordinator.rviz"):
        assert (share / "config" / f).is_file(), f
    # The RViz view: fixed frame, the latched tour, tour_markers and the obstacles.
    rviz = yaml.safe_load((share / "config" / "path_coordinator.rviz").read_text())
    manager = rviz["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "map"
    topics = {d["Class"].split("/")[-1] + " " + d["Topic"]["Value"] for d in manager["Displays"] if "Topic" in d}
    assert topics == {"Path /tour", "MarkerArray /tour_markers", "MarkerArray /obstacles"}, topics
    assert all(d["Topic"]["Durability Policy"] == "Transient Local" for d in manager["Displays"] if "Topic" in d)
    # What ros2 run executes: <prefix>/lib/<package>/<executable>, executable.
    # `ros2 launch pathcoord_ros path_coordinator.launch.py` finds the launch file in share/.
    assert (share / "launch" / "path_coordinator.launch.py").is_file()
    for exe in ("path_coordinator", "path_coordinator_lifecycle", "pathcoord_demo", "pathcoord"):
        p = Path(get_package_prefix(PKG)) / "lib" / PKG / exe
        assert p.is_file() and os.access(p, os.X_OK), f"{p} missing or not executable"


def test_installed_copy_is_the_one_imported(prefix, tmp_path):
    code = ("import pathcoord_ros, pathcoord_ros.ros.node as n; from pathcoord_ros.ros.demo_client import "
            "default_scene_path as d; print(pathcoord_ros.__file__); print(d())")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=installed_env(prefix),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    module_file, scene = res.stdout.split()
    assert Path(module_file).is_relative_to(site_packages(prefix)), module_file
    assert Path(scene) == prefix / "share" / PKG / "config" / "demo_scene.yaml"


def test_installed_executable_runs_and_stops_on_sigint(prefix, tmp_path):
    exe = prefix / "lib" / PKG / "path_coordinator"
    params = prefix / "share" / PKG / "config" / "path_coordinator.yaml"
    proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(params)], cwd=tmp_path,
                            env=installed_env(prefix), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(ln.rstrip("\n") for ln in proc.stdout), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + TIMEOUT
        while not any("ready:" in ln for ln in lines):
            assert proc.poll() is None, f"node exited with {proc.returncode}:\n" + "\n".join(lines)
            assert time.monotonic() < end, "node did not log its ready line:\n" + "\n".join(lines)
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            raise AssertionError("node did not exit within 15 s of SIGINT:\n" + "\n".join(lines)) from None
        reader.join(5)
    out = "\n".join(lines)
    assert rc == 0, out
    assert "Traceback" not in out, out
    assert "[path_coordinator]" in out and "/plan_tour" in out

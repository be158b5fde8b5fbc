"""The package as a ROS 2 stack sees it, without running anything (issue 14, points 5 and 11,
and the launch file): rosdep keys in package.xml, the test domains, the launch file.
"""

from __future__ import annotations

import ast
import importlib.util
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from common import MAX_SAFE_DOMAIN_ID, REPO, ros_domain

#: Python modules the code may import that are not ROS packages -> their rosdep keys
#: (rosdistro's rosdep/python.yaml; pip-only packages have a ``-pip`` key, and python-fcl's
#: is ``python-fcl-pip``).
PYTHON_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "mpl_toolkits": "python3-matplotlib",
    "trimesh": "python3-trimesh-pip",
    "fcl": "python-fcl-pip",
    "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",
    "numba": "python3-numba",
    "platformdirs": "python3-platformdirs",
    "shapely": "python3-shapely",
    "domain_coordinator": "domain_coordinator",  # a ROS package (ament_cmake_ros)
}
#: Imported modules that rosdistro has no key for: pip-only, pinned in requirements.txt
#: (the README says to pip-install them on a Jazzy system); never declared in package.xml.
PIP_ONLY = {"coacd", "manifold3d"}
#: Keys that rosdep does not know (checked: not in rosdistro's rosdep/*.yaml).
NOT_ROSDEP_KEYS = {"python3-fcl-pip", "python3-fcl", "python3-trimesh"}
#: Optional benchmark-only modules (requirements-bench.txt), never imported by the product.
OPTIONAL = {"ompl", "elkai", "ortools", "psutil"}
#: Optional product dependencies, imported only when asked for (``planning.executor: ray``).
OPTIONAL_PRODUCT = {"ray"}


def _imports(paths: list[Path]) -> set[str]:
    """Top-level module names imported anywhere in ``paths`` (absolute imports only)."""
    out: set[str] = set()
    for p in paths:
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, ast.Import):
                out.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add(node.module.split(".")[0])
    return out


def _third_party(names: set[str]) -> set[str]:
    # the repository's own modules (pathcoord_interfaces is a ROS package, declared as one)
    local = {"pathcoord_ros", "bench"} | {p.stem for p in (REPO / "test").glob("*.py")}
    return {n for n in names if n not in sys.stdlib_module_names and n not in local and not n.startswith("test_")}


def _is_ros_package(name: str) -> bool:
    """A ROS package (its rosdep key is its own name): message/service packages, rclpy,
    ament_index_python, launch, launch_ros, tf2_ros and bondpy."""
    return (name.endswith(("_msgs", "_srvs", "_interfaces")) or name.startswith("rcl")
            or name in {"ament_index_python", "launch", "launch_ros", "tf2_ros", "bondpy"})


def _depends() -> dict[str, set[str]]:
    root = ET.parse(REPO / "package.xml").getroot()
    out: dict[str, set[str]] = {}
    for tag in ("depend", "exec_depend", "test_depend", "build_depend"):
        out[tag] = {e.text.strip() for e in root.iter(tag) if e.text}
    return out


def test_package_xml_declares_every_import_by_its_rosdep_key():
    deps = _depends()
    run = deps["exec_depend"] | deps["depend"]
    product = sorted((REPO / "pathcoord_ros").rglob("*.py")) + sorted((REPO / "launch").glob("*.py"))
    missing = []
    requirements = (REPO / "requirements.txt").read_text()
    for name in sorted(_third_party(_imports(product)) - OPTIONAL_PRODUCT):
        if name in PIP_ONLY:
            assert re.search(rf"^{name}==", requirements, re.M), f"{name!r} is pip-only: pin it in requirements.txt"
            continue
        key = name if _is_ros_package(name) else PYTHON_KEYS.get(name)
        assert key is not None, f"{name!r} is imported by the package: add its rosdep key to PYTHON_KEYS"
        if key not in run:
            missing.append(f"{name} -> exec_depend {key}")
    # rclpy.lifecycle publishes lifecycle_msgs; rclpy's parameters use rcl_interfaces.
    for implied in ("lifecycle_msgs", "rcl_interfaces"):
        if implied not in run:
            missing.append(f"(implied) exec_depend {implied}")
    assert not missing, "package.xml lacks: " + "; ".join(missing)
    tests = _third_party(_imports(sorted((REPO / "test").glob("*.py")))) - OPTIONAL
    for name in sorted(tests):
        key = name if _is_ros_package(name) else PYTHON_KEYS.get(name)
        assert key is not None, f"tests import {name!r}: add its rosdep key to PYTHON_KEYS"
        assert key in run | deps["test_depend"], f"tests import {name!r}: package.xml lacks test_depend {key}"
    root = ET.parse(REPO / "package.xml").getroot()
    listed = [e.text.strip() for tag in ("depend", "exec_depend", "test_depend") for e in root.iter(tag) if e.text]
    assert len(listed) == len(set(listed)), f"declared twice: {sorted({k for k in listed if listed.count(k) > 1})}"
    bad = (run | deps["test_depend"]) & NOT_ROSDEP_KEYS
    assert not bad, f"not rosdep keys (rosdep install fails): {sorted(bad)}"


def test_test_domains_are_the_runs_own_and_within_the_safe_range():
    # Each module's domain is handed out by domain_coordinator (test/common.py), within the
    # safe range and distinct; test/test_ros_isolation.py shows another process gets others.
    domains = [ros_domain(k) for k in range(5)]
    assert len(set(domains)) == 5 and all(1 <= d <= MAX_SAFE_DOMAIN_ID for d in domains)
    for name in ("node_harness", "test_node_process", "test_ament_install", "test_colcon"):
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None
        tree = ast.parse(Path(spec.origin).read_text())
        assigns = [n for n in tree.body if isinstance(n, ast.Assign)
                   and any(isinstance(t, ast.Name) and t.id == "DOMAIN" for t in n.targets)]
        assert len(assigns) == 1, f"{name}: one module-level DOMAIN"
        mod = __import__(name)
        assert mod.DOMAIN in domains, f"{name}.DOMAIN = {mod.DOMAIN} is not one of this run's"
    # The test command leaves the domain to the tests (a derived one could be another run's).
    assert "ROS_DOMAIN_ID" not in (REPO / "scripts" / "test.sh").read_text()


LAUNCH_FILE = REPO / "launch" / "path_coordinator.launch.py"


def test_launch_file_is_installed_and_names_the_executables_and_params_file():
    tree = ast.parse(LAUNCH_FILE.read_text())
    consts = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name) and isinstance(n.value, ast.Constant)}
    assert consts["PACKAGE"] == "pathcoord_ros" and consts["NODE_NAME"] == "path_coordinator"
    assert any(isinstance(f, ast.FunctionDef) and f.name == "generate_launch_description" for f in tree.body)
    # The executables it names are console scripts of setup.py; the params file ships.
    setup = (REPO / "setup.py").read_text()
    for exe in (consts["EXECUTABLE"], consts["LIFECYCLE_EXECUTABLE"]):
        assert re.search(rf'"{exe} = pathcoord_ros\.ros\.\w+:\w+"', setup), exe
    assert (REPO / "config" / "path_coordinator.yaml").is_file()
    assert 'os.path.join("config", "path_coordinator.yaml")' in LAUNCH_FILE.read_text()
    assert '("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py")))' in setup


@pytest.mark.skipif(importlib.util.find_spec("launch") is None or importlib.util.find_spec("launch_ros") is None,
                    reason="ROS 2 launch is not installed here")
def test_launch_description_when_launch_is_present(tmp_path, monkeypatch):  # pragma: no cover - needs launch
    from launch_ros.actions import LifecycleNode, Node

    share = tmp_path / "share" / "pathcoord_ros"
    (share / "config").mkdir(parents=True)
    index = tmp_path / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / "pathcoord_ros").write_text("")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    spec = importlib.util.spec_from_file_location("pc_launch", LAUNCH_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ld = mod.generate_launch_description()
    nodes = [e for e in ld.entities if isinstance(e, Node)]
    assert {type(n) for n in nodes} == {Node, LifecycleNode}
    args = {a.name: a.default_value for a in ld.get_launch_arguments()}
    assert set(args) >= {"namespace", "params_file", "use_lifecycle"}

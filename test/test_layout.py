"""The package's layout (pathcoord_ros/layout.py): no import cycles, lower rooms never import
higher ones, the core knows no ROS. The checks read the source, so they fail on the first
import that breaks the layout, wherever it is (inside a function or a TYPE_CHECKING block)."""

from __future__ import annotations

from pathlib import Path

from pathcoord_ros import layout


def test_no_import_cycles():
    assert layout.cycles(layout.import_graph()) == []


def test_lower_rooms_never_import_higher_ones():
    assert layout.violations(layout.import_graph()) == []


def test_the_core_imports_no_ros():
    assert layout.ros_imports_in_core() == []


def test_every_core_module_lives_in_a_room():
    core = Path(layout.ROOT, "core")
    flat = sorted(p.name for p in core.glob("*.py") if p.name != "__init__.py")
    assert flat == []
    rooms = sorted(p.name for p in core.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert rooms == sorted(layout.CORE_ROOMS)


def test_the_checks_find_what_they_forbid(tmp_path):
    """The checks themselves: a cycle and an upward arrow in a made-up package are found."""
    pkg = tmp_path / "pathcoord_ros"
    for d in ("core", "core/base", "core/legs", "core/world"):
        (pkg / d).mkdir(parents=True)
        (pkg / d / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "core/world/a.py").write_text("from ..legs.b import f\n")      # upward: world -> legs
    (pkg / "core/legs/b.py").write_text("def f():\n    from ..world import a\n")  # and back: a cycle
    (pkg / "core/base/c.py").write_text("import rclpy\n")
    graph = {m: layout.imports_of(m, p, layout.modules(pkg)) for m, p in layout.modules(pkg).items()}
    assert layout.cycles(graph) == [["pathcoord_ros.core.legs.b", "pathcoord_ros.core.world.a"]]
    assert any("room 'world' imports the higher room 'legs'" in v for v in layout.violations(graph))
    assert layout.ros_imports_in_core(pkg) == ["pathcoord_ros.core.base.c imports rclpy"]

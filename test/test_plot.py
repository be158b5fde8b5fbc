"""Tests of the plan picture (pathcoord_ros/plot.py).

From hand-made result dicts over real ConvexPolyhedron obstacles (no planning needed),
and from the real pipeline on the paper's box with and without a start.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.plot import _START_COLOUR, _TOUR_COLOUR, _hull_2d, plot_plan

REPO = Path(__file__).resolve().parents[1]
PAPER_BOX = {"frame_id": "map",
             "obstacles": [{"name": "box", "box": {"min": [2, 1, -3], "max": [8, 3, 5]}}],
             "goals": [[3, 0.5, 0.5], [3.5, 4, 3]]}


@pytest.fixture(autouse=True)
def _headless(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")


def colour_pixels(png: Path, hex_colour: str, tol: int = 14) -> int:
    """How many pixels of ``png`` are within ``tol`` (per channel, 0-255) of ``hex_colour``."""
    from matplotlib.image import imread

    img = imread(str(png))[..., :3]
    rgb = np.array([int(hex_colour[k:k + 2], 16) for k in (1, 3, 5)]) / 255.0
    return int(np.all(np.abs(img - rgb) <= tol / 255.0, axis=-1).sum())


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000  # two panels with obstacles, lines and labels, not a blank image


def hand_made(start: list[float] | None) -> tuple[dict, SimpleNamespace]:
    """A plan over two boxes: four goals, straight legs around, one bent pair path."""
    obstacles = [ConvexPolyhedron.box([2, 1, -3], [8, 3, 5], "box"),
                 ConvexPolyhedron.from_points([[10, 0, 0], [12, 0, 0], [11, 2, 0], [11, 1, 2]], "rock")]
    goals = np.array([[3, 0.5, 0.5], [3.5, 4, 3], [9, 4, 1], [9, -1, 0]], float)
    order = [0, 3, 2, 1]
    bent = [goals[0].tolist(), [2.0, 1.0, 1.068], [2.0, 3.0, 2.084], goals[1].tolist()]
    pair_paths = {f"{i}-{j}": [goals[i].tolist(), goals[j].tolist()]
                  for i in range(4) for j in range(i + 1, 4)}
    pair_paths["0-1"] = bent
    pts = ([] if start is None else [start]) + [goals[i].tolist() for i in order]
    pts.append(pts[0])
    tour = np.array(pts)
    result = {"goals": goals.tolist(), "order": order, "pair_paths": pair_paths,
              "pair_lengths": [[0.0] * 4 for _ in range(4)],
              "tour_path": tour.tolist(),
              "tour_length": float(np.linalg.norm(np.diff(tour, axis=0), axis=1).sum()),
              "timing": {}, "start": start}
    return result, SimpleNamespace(obstacles=obstacles, goals=goals, start=start)


def test_hand_made_without_start(tmp_path):
    result, scene = hand_made(None)
    out = tmp_path / "plan.png"
    plot_plan(result, scene, str(out), title="hand-made, no start")
    assert_png(out)
    assert colour_pixels(out, _TOUR_COLOUR) > 500  # the thick tour line is drawn
    assert colour_pixels(out, _START_COLOUR) == 0  # no start marker


def test_hand_made_with_start(tmp_path):
    result, scene = hand_made([5.0, -2.0, 0.0])
    out = tmp_path / "plan.png"
    plot_plan(result, scene, str(out))
    assert_png(out)
    assert colour_pixels(out, _TOUR_COLOUR) > 500
    assert colour_pixels(out, _START_COLOUR) > 50  # the start star in both panels


def test_start_taken_from_scene_when_result_has_none(tmp_path):
    result, scene = hand_made([5.0, -2.0, 0.0])
    result.pop("start")
    out = tmp_path / "plan.png"
    plot_plan(result, scene, str(out))
    assert colour_pixels(out, _START_COLOUR) > 50


def test_without_scene_and_with_unreachable_pair(tmp_path):
    result, _ = hand_made(None)
    result["pair_paths"]["2-3"] = None  # a pair without a path must not break the picture
    out = tmp_path / "plan.png"
    plot_plan(result, None, str(out))
    assert_png(out)


def test_hull_2d_matches_scipy():
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(7)
    pts = rng.normal(size=(200, 2))
    hull = _hull_2d(pts)
    ref = pts[ConvexHull(pts).vertices]
    assert {tuple(np.round(p, 9)) for p in hull} == {tuple(np.round(p, 9)) for p in ref}
    # counter-clockwise: positive shoelace area equal to scipy's
    x, y = hull[:, 0], hull[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    assert area == pytest.approx(ConvexHull(pts).volume, rel=1e-12)


def test_importing_plot_does_not_import_matplotlib():
    code = "import sys, pathcoord_ros.plot; sys.exit('matplotlib' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr or "matplotlib imported at import time"


@pytest.mark.parametrize("start", [None, [5.0, -1.5, 0.0]])
def test_real_plan_paper_box(tmp_path, start):
    from pathcoord_ros.core.base.params import Params
    from pathcoord_ros.core.coordinator.planner import plan
    from pathcoord_ros.core.world.scene import load_scene

    doc = dict(PAPER_BOX, goals=PAPER_BOX["goals"] + [[9.0, 2.0, 0.0]])
    if start is not None:
        doc["start"] = start
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(doc))
    scene = load_scene(path)
    result = plan(scene, Params()).to_json()
    out = tmp_path / "plan.png"
    plot_plan(result, scene, str(out))
    assert_png(out)
    assert colour_pixels(out, _TOUR_COLOUR) > 500
    assert (colour_pixels(out, _START_COLOUR) > 50) == (start is not None)

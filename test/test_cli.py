"""Tests of the ``pathcoord`` command line (pathcoord_ros/cli.py).

In-process through ``main([...])`` (fast, captures stdout/stderr) and once as a real
subprocess of the installed console script. The planning tests run the real pipeline on
the paper's box scene (one box, two goals; the paper's shortest path 5.519453549).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from common import SCENES

from pathcoord_ros import cli
from pathcoord_ros.core.base.params import PARAM_SPECS, Params

REPO = Path(__file__).resolve().parents[1]
SHARED_SCENES = SCENES
INTERFACE_KEYS = ("goals", "pair_lengths", "pair_paths", "order", "tour_length", "tour_path", "timing")
# The paper's example (section 3): box P1..P8 = [2, 8] x [1, 3] x [-3, 5], L_i, L_j.
PAPER_BOX_YAML = """\
frame_id: map
obstacles:
  - name: box
    box: {min: [2, 1, -3], max: [8, 3, 5]}
goals:
  - [3, 0.5, 0.5]
  - [3.5, 4, 3]
"""
PAPER_LENGTH = 5.519453540  # the paper prints 0.5519453549 x 10; the exact optimum is 5.51945353999


@pytest.fixture
def paper_box(tmp_path: Path) -> Path:
    """The paper's box scene as a file in tmp_path (a copy of shared/scenes when present)."""
    dst = tmp_path / "paper_box.yaml"
    src = SHARED_SCENES / "paper_box.yaml"
    if src.exists():
        shutil.copy(src, dst)
    else:
        dst.write_text(PAPER_BOX_YAML)
    return dst


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``main(argv)`` in-process: (exit status, stdout, stderr)."""
    rc = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(err: str, *must_contain: str) -> None:
    """stderr is exactly one line 'pathcoord: error: ...' naming the culprit, no traceback."""
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{err}"
    assert lines[0].startswith("pathcoord: error: "), lines[0]
    assert "Traceback" not in err
    for word in must_contain:
        assert word.lower() in lines[0].lower(), f"{word!r} not in {lines[0]!r}"


def strict_json(text: str) -> dict:
    """Parse JSON refusing NaN/Infinity (the CLI promises strict JSON)."""
    def bad_constant(name: str) -> None:
        raise AssertionError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=bad_constant)


def polyline_length(points: list[list[float]]) -> float:
    p = np.asarray(points, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def check_plan_object(obj: dict, n_goals: int) -> None:
    """The INTERFACE.md invariants of one ``--json`` object."""
    for key in INTERFACE_KEYS:
        assert key in obj, f"missing key {key!r}"
    assert np.asarray(obj["goals"], float).shape == (n_goals, 3)
    assert len(obj["pair_lengths"]) == n_goals
    assert all(len(row) == n_goals for row in obj["pair_lengths"])
    assert sorted(obj["order"]) == list(range(n_goals))
    path = obj["tour_path"]
    assert path[0] == path[-1], "tour_path must be closed"
    assert obj["tour_length"] == pytest.approx(polyline_length(path), rel=1e-9, abs=1e-9)
    for key, pts in obj["pair_paths"].items():
        i, j = (int(t) for t in key.split("-"))
        assert i < j
        assert obj["pair_lengths"][i][j] == pytest.approx(polyline_length(pts), rel=1e-9, abs=1e-9)
        assert np.allclose(pts[0], obj["goals"][i]) and np.allclose(pts[-1], obj["goals"][j])
    assert isinstance(obj["timing"], dict)


# ------------------------------------------------------------------ planning (real pipeline)


def test_plan_paper_box_json_file(capsys, paper_box, tmp_path):
    out_json = tmp_path / "plan.json"
    rc, out, err = run(capsys, "plan", paper_box, "--json", out_json)
    assert rc == 0, err
    obj = strict_json(out_json.read_text())
    check_plan_object(obj, 2)
    assert obj["pair_lengths"][0][1] == pytest.approx(PAPER_LENGTH, abs=1e-8)
    assert obj["pair_lengths"][1][0] == pytest.approx(PAPER_LENGTH, abs=1e-8)
    assert obj["order"][0] == 0
    # the closed tour of two goals is there and back along the shortest path
    assert obj["tour_length"] == pytest.approx(2 * PAPER_LENGTH, abs=2e-8)
    # the summary went to stdout and mentions the tour length
    assert "tour length" in out
    assert f"{obj['tour_length']:.6g}"[:5] in out
    assert err == ""


def test_plan_json_to_stdout_keeps_stdout_pure(capsys, paper_box):
    rc, out, err = run(capsys, "plan", paper_box, "--json", "-")
    assert rc == 0, err
    obj = strict_json(out)  # nothing but the JSON object on stdout
    check_plan_object(obj, 2)
    assert "tour length" in err  # the summary moved to stderr


def test_quiet_prints_nothing(capsys, paper_box):
    rc, out, err = run(capsys, "plan", paper_box, "--quiet")
    assert rc == 0, err
    assert out == "" and err == ""


def test_console_script_subprocess(paper_box, tmp_path):
    exe = Path(sys.executable).with_name("pathcoord")
    if not exe.exists():
        exe = REPO / ".venv" / "bin" / "pathcoord"
    env = dict(os.environ, MPLBACKEND="Agg")
    # the repo on the path too, in case the editable install does not map the package
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    png = tmp_path / "plan.png"
    proc = subprocess.run([str(exe), "plan", str(paper_box), "--json", "-", "--plot", str(png)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    obj = strict_json(proc.stdout)
    check_plan_object(obj, 2)
    assert obj["pair_lengths"][0][1] == pytest.approx(PAPER_LENGTH, abs=1e-8)
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    bad = subprocess.run([str(exe), "plan", str(tmp_path / "nope.yaml")], capture_output=True,
                         text=True, env=env, cwd=tmp_path, timeout=60)
    assert bad.returncode == 2
    assert_one_line_error(bad.stderr, "nope.yaml")


def test_set_seed_accepted_and_recorded(capsys, paper_box, tmp_path):
    out_json = tmp_path / "plan.json"
    rc, _, err = run(capsys, "plan", paper_box, "--set", "mga.seed=3", "mga.population=12",
                     "--set", "tsp.solver=held_karp", "--json", out_json)
    assert rc == 0, err
    obj = strict_json(out_json.read_text())
    assert obj["params"]["mga.seed"] == 3
    assert obj["params"]["mga.population"] == 12
    assert obj["params"]["tsp.solver"] == "held_karp"
    assert obj["pair_lengths"][0][1] == pytest.approx(PAPER_LENGTH, abs=1e-8)


def test_set_before_scene_still_finds_the_scene(capsys, paper_box):
    rc, out, err = run(capsys, "plan", "--set", "mga.seed=3", paper_box)
    assert rc == 0, err
    assert "tour length" in out


def test_scene_start_and_more_goals(capsys, tmp_path):
    """A start: the tour begins and ends there, the order is still a permutation of the goals."""
    scene = yaml.safe_load(PAPER_BOX_YAML)
    scene["goals"].append([9.0, 2.0, 0.0])
    scene["start"] = [5.0, -1.0, 0.0]
    path = tmp_path / "start.yaml"
    path.write_text(yaml.safe_dump(scene))
    rc, out, err = run(capsys, "plan", path, "--json", "-")
    assert rc == 0, err
    obj = strict_json(out)
    check_plan_object(obj, 3)
    assert np.allclose(obj["tour_path"][0], scene["start"])


# ------------------------------------------------------------------ --trace-mga

ROW = re.compile(r"^\s*(\d+)\s+\((\d+), (\d+)\)\s+(\d+)\s+([01]+)\s+(\S+)\s+(\d+)%\s*$")
HEADER = re.compile(r"^pair (\d+)-(\d+): generation (\d+)")


def parse_trace(text: str) -> dict[int, list[tuple]]:
    """Generation number -> rows (index, parents, locus, bits, distance, fitness)."""
    gens: dict[int, list[tuple]] = {}
    current = None
    for line in text.splitlines():
        m = HEADER.match(line)
        if m:
            current = int(m.group(3))
            assert current not in gens, f"generation {current} printed twice"
            gens[current] = []
            continue
        r = ROW.match(line)
        if r and current is not None:
            gens[current].append((int(r.group(1)), (int(r.group(2)), int(r.group(3))), int(r.group(4)),
                                  r.group(5), r.group(6), int(r.group(7))))
    return gens


def check_trace_table(gens: dict[int, list[tuple]], population: int) -> None:
    assert sorted(gens) == list(range(11)), f"generations printed: {sorted(gens)}"
    widths = {len(row[3]) for rows in gens.values() for row in rows}
    assert len(widths) == 1, "every chromosome has one bit per candidate edge"
    for g, rows in gens.items():
        assert [row[0] for row in rows] == list(range(1, population + 1)), f"generation {g}"
        for _, parents, locus, bits, dist, fit in rows:
            assert dist == "collides" or re.fullmatch(r"\d\.\d{3}E[+-]\d\d", dist), dist
            assert 0 <= fit <= 100
            assert 0 <= locus <= len(bits)
            if g == 0:
                assert parents == (0, 0) and locus == 0
            else:
                assert all(1 <= p <= population for p in parents)


def test_trace_mga_paper_parameters(capsys, paper_box):
    # the paper's run: population 20, 10 generations, p_c 0.7, p_m 0.02, all 12 box edges
    rc, out, err = run(capsys, "plan", paper_box, "--trace-mga", "0-1", "--set",
                       "mga.population=20", "mga.generations=10", "mga.crossover_probability=0.7",
                       "mga.mutation_probability=0.02", "mga.prune_ellipsoid=false",
                       "mga.d_fitness=5.519")
    assert rc == 0, err
    gens = parse_trace(out)
    check_trace_table(gens, 20)
    # the best of the last generation is the paper's optimum (Table 2: 5.519E+00, 100 %)
    last = [row for row in gens[10] if row[4] != "collides"]
    best = min(last, key=lambda row: float(row[4]))
    assert float(best[4]) == pytest.approx(5.519, abs=5e-4)
    assert best[5] == 100  # D_fitness = 5.519 (the paper's): fitness = 5.519 / 5.5195 = 100 %
    assert len(best[3]) == 12  # one bit per edge of the box, as in the paper
    assert "tour length" in out  # the summary follows the tables


def test_trace_mga_plain_random_first_generation(capsys, paper_box):
    rc, out, err = run(capsys, "plan", paper_box, "--trace-mga", "1-0", "--set",
                       "mga.seed_from_vgraph=false", "mga.population=20", "mga.generations=10")
    assert rc == 0, err
    check_trace_table(parse_trace(out), 20)


def test_trace_mga_goes_to_stderr_with_json_stdout(capsys, paper_box):
    rc, out, err = run(capsys, "plan", paper_box, "--trace-mga", "0-1", "--json", "-")
    assert rc == 0, err
    strict_json(out)
    assert len(parse_trace(err)) == 11


def test_format_mga_generation_layout():
    rec = {"generation": 3, "candidate_edges": ["P1P2", "P2P3", "P3P4"],
           "rows": [{"index": 1, "parents": (10, 9), "locus": 1, "bits": "011", "distance": 15.99,
                     "fitness": 35.4},
                    {"index": 2, "parents": (7, 15), "locus": 2, "bits": "110", "distance": math.inf,
                     "fitness": 0.0}]}
    text = cli.format_mga_generation((0, 1), rec)
    gens = parse_trace(text)
    assert gens == {3: [(1, (10, 9), 1, "011", "1.599E+01", 35), (2, (7, 15), 2, "110", "collides", 0)]}
    assert "e1=P1P2" in text and "e3=P3P4" in text
    assert "no MGA generations" in cli.format_mga_trace((2, 5), [])


# ------------------------------------------------------------------ bad input: exit 2, one line


def test_missing_scene_file(capsys, tmp_path):
    rc, out, err = run(capsys, "plan", tmp_path / "does_not_exist.yaml")
    assert rc == 2
    assert_one_line_error(err, "does_not_exist.yaml")
    assert out == ""


def test_malformed_yaml(capsys, tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("obstacles:\n  - name: box\n    box: {min: [2, 1, -3], max: [8, 3, 5]\ngoals: [[1, 2\n")
    rc, out, err = run(capsys, "plan", bad)
    assert rc == 2
    assert_one_line_error(err)
    assert out == ""


def test_goal_inside_obstacle(capsys, tmp_path):
    scene = yaml.safe_load(PAPER_BOX_YAML)
    scene["goals"].append([5.0, 2.0, 0.0])  # the centre of the box
    path = tmp_path / "inside.yaml"
    path.write_text(yaml.safe_dump(scene))
    rc, out, err = run(capsys, "plan", path)
    assert rc == 2
    assert_one_line_error(err, "box")
    assert out == ""


@pytest.mark.parametrize(("item", "culprit"), [
    ("no_such.key=1", "no_such.key"),
    ("mga.population=1", "mga.population"),          # below its minimum 2
    ("mga.crossover_probability=1.5", "mga.crossover_probability"),
    ("mga.seed=-1", "mga.seed"),
    ("mga.generations=ten", "mga.generations"),
    ("tsp.solver=simplex", "tsp.solver"),
    ("mga.seed", "mga.seed"),                        # no '='
    ("obstacles_transient_local=false", "obstacles_transient_local"),  # node-only
])
def test_bad_set_values(capsys, paper_box, item, culprit):
    rc, out, err = run(capsys, "plan", paper_box, "--set", item)
    assert rc == 2
    assert_one_line_error(err, culprit)
    assert out == ""


@pytest.mark.parametrize("argv", [
    ["plan"],                                   # no scene
    ["plan", "SCENE", "--bogus"],               # unknown option
    ["frobnicate"],                             # unknown command
    [],                                         # no command
    ["plan", "SCENE", "--trace-mga", "0_1"],    # not a pair
    ["plan", "SCENE", "--trace-mga", "1-1"],    # same goal twice
    ["plan", "SCENE", "--trace-mga", "0-7"],    # the scene has goals 0 and 1 only
    ["plan", "SCENE", "--json", "/no/such/dir/out.json"],
])
def test_usage_errors(capsys, paper_box, argv):
    rc, out, err = run(capsys, *[str(paper_box) if a == "SCENE" else a for a in argv])
    assert rc == 2
    assert_one_line_error(err)
    assert out == ""


def test_help_exits_zero(capsys):
    rc, out, _ = run(capsys, "plan", "--help")
    assert rc == 0
    assert "--trace-mga" in out and "--set" in out


# ------------------------------------------------------------------ other failures: exit 1


def test_budget_exceeded_is_exit_1(capsys, paper_box):
    rc, out, err = run(capsys, "plan", paper_box, "--set", "planning.time_budget=1e-9")
    assert rc == 1
    assert_one_line_error(err, "budget")


def test_unexpected_error_is_one_line_exit_1_and_debug_shows_traceback(capsys, paper_box, monkeypatch):
    import pathcoord_ros.core.coordinator.planner as planner

    def boom(*args, **kwargs):
        raise RuntimeError("simulated\nfailure")

    monkeypatch.setattr(planner, "plan", boom)
    rc, out, err = run(capsys, "plan", paper_box)
    assert rc == 1
    assert_one_line_error(err, "RuntimeError", "simulated failure")
    rc, out, err = run(capsys, "plan", paper_box, "--debug")
    assert rc == 1
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("pathcoord: error:")


# ------------------------------------------------------------------ pathcoord params


def test_params_table_lists_every_parameter(capsys):
    rc, out, err = run(capsys, "params", "--all")
    assert rc == 0 and err == ""
    for spec in PARAM_SPECS:
        line = next((ln for ln in out.splitlines() if ln.split(" ", 1)[0] == spec.name), None)
        assert line is not None, f"{spec.name} missing from the table"
        assert spec.type.__name__ in line.split()
    rc, out, _ = run(capsys, "params")
    node_only = [s.name for s in PARAM_SPECS if s.node_only]
    assert all(not any(ln.startswith(name + " ") for ln in out.splitlines()) for name in node_only)


def test_params_yaml_is_a_node_params_file_of_the_defaults(capsys):
    rc, out, _ = run(capsys, "params", "--yaml")
    assert rc == 0
    doc = yaml.safe_load(out)
    tree = doc["/**/path_coordinator"]["ros__parameters"]  # matches any namespace

    def flatten(node, prefix=""):
        for key, val in node.items():
            if isinstance(val, dict):
                yield from flatten(val, prefix + key + ".")
            else:
                yield prefix + key, val

    values = dict(flatten(tree))
    assert set(values) == {s.name for s in PARAM_SPECS}
    for spec in PARAM_SPECS:
        assert values[spec.name] == spec.default, spec.name
        assert type(values[spec.name]) is spec.type, spec.name  # ROS types: 0.0 stays a double
    assert dict(Params(values)) == dict(Params())


def test_set_robot_radius_overrides_the_scene(capsys, paper_box):
    """--set robot_radius grows the box: a longer path, and goals are re-validated."""
    rc, out, err = run(capsys, "plan", paper_box, "--set", "robot_radius=0.1", "--json", "-")
    assert rc == 0, err
    obj = strict_json(out)
    assert obj["params"]["robot_radius"] == 0.1
    assert obj["pair_lengths"][0][1] > PAPER_LENGTH + 0.05
    # goal 0 (3, 0.5, 0.5) is 0.5 from the box: a radius of 0.6 swallows it
    rc, out, err = run(capsys, "plan", paper_box, "--set", "robot_radius=0.6")
    assert rc == 2
    assert_one_line_error(err, "goal 0", "box")


@pytest.mark.parametrize("how", ["set", "scene"])
def test_open_tour_from_set_or_scene(capsys, tmp_path, how):
    """``--set tour.open=true`` (or ``tour: {open: true}`` in the scene): no return leg."""
    scene = yaml.safe_load(PAPER_BOX_YAML)
    scene["goals"].append([9.0, 2.0, 0.0])
    scene["start"] = [5.0, -1.0, 0.0]
    if how == "scene":
        scene["tour"] = {"open": True}
    path = tmp_path / "open.yaml"
    path.write_text(yaml.safe_dump(scene))
    argv = ["plan", path, "--json", "-"] + (["--set", "tour.open=true"] if how == "set" else [])
    rc, out, err = run(capsys, *argv)
    assert rc == 0, err
    obj = strict_json(out)
    assert obj["open"] is True and obj["params"]["tour.open"] is True
    tour = obj["tour_path"]
    assert tour[0] != tour[-1]
    assert np.allclose(tour[0], scene["start"])
    assert np.allclose(tour[-1], obj["goals"][obj["order"][-1]])
    assert obj["tour_length"] == pytest.approx(polyline_length(tour), rel=1e-9)
    assert len(obj["leg_lengths"]) == 3 and sum(obj["leg_lengths"]) == pytest.approx(obj["tour_length"])
    rc, out, err = run(capsys, "plan", path, "--json", "-", "--set", "tour.open=false")
    closed = strict_json(out)
    assert rc == 0 and closed["open"] is False and closed["tour_path"][0] == closed["tour_path"][-1]
    assert obj["tour_length"] <= closed["tour_length"] - closed["leg_lengths"][-1] + 1e-9


def test_too_many_goals_are_refused_at_once(capsys, tmp_path):
    """planning.max_goals: a clear input error naming the count and the parameter (exit 2),
    before any leg is planned; the node's path (plan_request) refuses the same way."""
    from pathcoord_ros.core.base.errors import InputError
    from pathcoord_ros.core.coordinator.planner import plan_request

    scene = yaml.safe_load(PAPER_BOX_YAML)
    scene["goals"].append([9.0, 2.0, 0.0])
    path = tmp_path / "three.yaml"
    path.write_text(yaml.safe_dump(scene))
    rc, _, err = run(capsys, "plan", path, "--set", "planning.max_goals=2")
    assert rc == 2
    assert_one_line_error(err, "3 goals", "planning.max_goals = 2")
    many = np.random.default_rng(0).random((Params()["planning.max_goals"] + 1, 3)) * 100 + 200
    with pytest.raises(InputError, match=rf"{len(many)} goals .* planning.max_goals = 3000"):
        plan_request([], many, None, Params())

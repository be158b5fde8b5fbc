"""Scenes: obstacles, goals and an optional start, loaded from the YAML format of
INTERFACE.md ("Scene files") and validated.

A ``Scene`` keeps the ORIGINAL obstacle shapes; ``Scene.world()`` gives the stacked
configuration-space obstacles (each grown by the robot radius) that the planner uses.
Every problem a user can cause raises ``SceneError`` with a message naming the culprit
(the obstacle's name, ``goal 3``, ``start``, the file); nothing else escapes the loader
(property-tested with hostile input in test/test_properties.py).

Policies:

- **Duplicate goals are rejected**, not merged: two goals closer than the scene
  tolerance (1e-9 x the scene's bounding-box diagonal) are one point, and since a goal's
  index is its identity (the ``order`` names it) silently dropping one would renumber
  the others. Goals farther apart than that are distinct goals, however close.
- A goal or the start may TOUCH an obstacle grown by ``robot_radius`` (lie on its
  surface) but not lie inside it by more than the tolerance.
- The start may coincide with a goal (the robot stands on it).
- Coordinates and sizes beyond +-``MAX_COORDINATE`` (1e9 m) are refused as non-physical.
- An optional ``params`` mapping (parameter name -> value, as ``pathcoord params``
  lists them; not ``frame_id``/``robot_radius``, which are top-level keys) is validated
  and kept in ``Scene.params``; the node writes it into the scenes it saves after a
  failed verification, and ``pathcoord plan`` applies it under ``--set``.
- Open tours: a top-level ``tour: {open: true}`` mapping (the robot need not come back)
  is the scene form of the parameter ``tour.open`` and lands in ``Scene.params``; the
  same parameter under ``params`` (``params: {tour.open: true}``) is accepted too, and
  giving both with different values is an error.
- Fleets: ``robots: [{name: r1, start: [x, y, z]}, ...]`` (a name defaults to ``robot<i>``;
  names unique) with ``tour: {objective: makespan | total, return_to_start: true | false}``
  land in ``Scene.fleet`` (a :class:`FleetSpec`); a scene with robots gives each robot's
  start instead of a top-level ``start``; the fleet keys of ``tour`` need a robots list.
  A robot's start is validated like the start (finite, in range, not inside a grown
  obstacle), naming the robot.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml
from scipy.spatial import cKDTree

from ..base.errors import (
    DuplicateGoalsError,
    GoalInObstacleError,
    InputError,
    InvalidGoalError,
    InvalidStartError,
    SceneError,
)
from .geometry import MAX_COORDINATE, ConvexPolyhedron, union_bounds
from .mesh import MeshPieces, decompose
from .world import World, grown_world

_TOP_KEYS = {"frame_id", "robot_radius", "obstacles", "goals", "start", "params", "tour", "robots"}
#: What a fleet's tours may minimise (the same names as ``core.tour.fleet.OBJECTIVES``,
#: which this room may not import): the longest robot tour, or their sum.
FLEET_OBJECTIVES = ("makespan", "total")
_FLEET_TOUR_KEYS = ("objective", "return_to_start")
_SHAPE_KEYS = ("box", "vertices", "mesh", "pieces")


@dataclass(frozen=True)
class FleetSpec:
    """The robots of a fleet scene (names and start points, in order) and what their tours
    minimise (``objective``: 'makespan' or 'total'; ``return_to_start``: closed tours)."""

    names: list[str]
    starts: np.ndarray  # (k, 3)
    objective: str = "makespan"
    return_to_start: bool = True


@dataclass
class Scene:
    """One planning problem.

    - ``frame_id``: the frame all coordinates are in.
    - ``robot_radius``: obstacles are grown by this much (configuration space).
    - ``obstacles``: the ORIGINAL (un-grown) convex obstacles, names unique.
    - ``goals`` (n, 3): the goal locations; their index order is their identity.
    - ``start`` (3,) or None: where the tour begins and ends, if given.
    - ``source``: the file it came from, if any; ``warnings``: things worth telling.
    - ``params``: parameter values the scene file gives (validated, dotted names).
    - ``meshes``: per mesh obstacle's name, its ORIGINAL mesh and pieces
      (:class:`.mesh.MeshPieces`); one obstacle may be several consecutive convex pieces
      in ``obstacles``, all carrying its name.
    - ``fleet``: the robots of a fleet scene (``robots:``), or None.
    """

    frame_id: str
    robot_radius: float
    obstacles: list[ConvexPolyhedron]
    goals: np.ndarray
    start: np.ndarray | None = None
    source: str | None = None
    warnings: list[str] = field(default_factory=list)
    params: dict[str, Any] = field(default_factory=dict)
    meshes: dict[str, MeshPieces] = field(default_factory=dict)
    fleet: FleetSpec | None = None
    _worlds: dict[float, World] = field(default_factory=dict, repr=False, compare=False)

    @property
    def obstacle_names(self) -> list[str]:
        """The obstacles' names, once per obstacle (not per piece)."""
        return list(dict.fromkeys(o.name for o in self.obstacles))

    @property
    def tol(self) -> float:
        """Coincidence tolerance: 1e-9 x the bounding-box diagonal of obstacles, goals and
        start (at least 1e-12)."""
        pts = [self.goals]
        if self.start is not None:
            pts.append(self.start[None])
        if self.fleet is not None:
            pts.append(self.fleet.starts)
        if self.obstacles:
            pts.append(union_bounds(self.obstacles))
        allp = np.vstack(pts)
        return max(1e-9 * float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0))), 1e-12)

    def world(self, robot_radius: float | None = None) -> World:
        """The stacked obstacles, each grown by ``robot_radius`` (default: the scene's);
        built once per radius and cached."""
        r = self.robot_radius if robot_radius is None else float(robot_radius)
        if not (math.isfinite(r) and r >= 0):
            raise SceneError(f"robot_radius must be finite and >= 0, got {robot_radius!r}")
        if r not in self._worlds:
            # shared by content with every other scene of the same obstacles and radius
            # (what the legs derive from it, the seeding graph, is shared with it)
            self._worlds[r] = grown_world(self.obstacles, r)
        return self._worlds[r]


# ---------------------------------------------------------------------- parsing
def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _vec3(x: Any, what: str) -> np.ndarray:
    """3 finite numbers, or SceneError naming ``what``."""
    if not isinstance(x, (list, tuple, np.ndarray)) or len(x) != 3 or not all(_is_number(v) for v in x):
        raise SceneError(f"{what} must be 3 numbers, got {x!r}")
    a = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise SceneError(f"{what} has a non-finite coordinate: {x!r}")
    if float(np.abs(a).max()) > MAX_COORDINATE:
        raise SceneError(f"{what} has a coordinate beyond +-{MAX_COORDINATE:g} m: {x!r}")
    return a


def _points(x: Any, what: str) -> np.ndarray:
    if not isinstance(x, (list, tuple)) or len(x) == 0:
        raise SceneError(f"{what} must be a non-empty list of [x, y, z] points")
    return np.stack([_vec3(p, f"{what} point {i}") for i, p in enumerate(x)])


def _obstacle(i: int, o: Any, base_dir: str | None,
              mesh_options: Mapping[str, Any]) -> tuple[list[ConvexPolyhedron], list[str], MeshPieces | None]:
    if not isinstance(o, Mapping):
        raise SceneError(f"obstacle {i} must be a mapping with a name and a shape, got {o!r}")
    name = o.get("name")
    if name is None or (isinstance(name, str) and not name.strip()):
        raise SceneError(f"obstacle {i} has no name")
    if not isinstance(name, (str, int)) or isinstance(name, bool):
        raise SceneError(f"obstacle {i}: name must be a string, got {name!r}")
    name = str(name)
    kinds = [k for k in _SHAPE_KEYS if k in o]
    if len(kinds) != 1:
        raise SceneError(
            f"obstacle {name!r} must have exactly one of 'box', 'vertices', 'mesh', 'pieces' "
            f"(has {kinds or 'none'})"
        )
    known = ("name", "scale", *_SHAPE_KEYS)
    warnings = [f"obstacle {name!r}: unknown key {k!r} ignored" for k in o if k not in known]
    kind = kinds[0]
    mp = None
    try:
        if kind == "box":
            b = o["box"]
            if not isinstance(b, Mapping) or "min" not in b or "max" not in b:
                raise SceneError(f"obstacle {name!r}: box must be {{min: [x, y, z], max: [x, y, z]}}")
            lo = _vec3(b["min"], f"obstacle {name!r} box min")
            hi = _vec3(b["max"], f"obstacle {name!r} box max")
            if np.any(hi <= lo):
                ax = "xyz"[int(np.argmax(hi <= lo))]
                raise SceneError(f"obstacle {name!r}: box min must be < max in every axis (fails in {ax})")
            poly = ConvexPolyhedron.box(lo, hi, name)
        elif kind == "vertices":
            pts = _points(o["vertices"], f"obstacle {name!r} vertices")
            poly = ConvexPolyhedron.from_points(pts, name)
        elif kind == "pieces":
            raw = o["pieces"]
            if not isinstance(raw, (list, tuple)) or not raw:
                raise SceneError(f"obstacle {name!r}: pieces must be a non-empty list of vertex lists")
            polys = [ConvexPolyhedron.from_points(_points(pv, f"obstacle {name!r} piece {k}"), name)
                     for k, pv in enumerate(raw)]
            poly = polys[0]
        else:
            rel = o["mesh"]
            if not isinstance(rel, str) or not rel:
                raise SceneError(f"obstacle {name!r}: mesh must be a file path, got {rel!r}")
            path = rel if os.path.isabs(rel) else os.path.join(base_dir or os.getcwd(), rel)
            scale = o.get("scale", [1.0, 1.0, 1.0])
            if _is_number(scale):
                scale = [scale] * 3
            s = _vec3(scale, f"obstacle {name!r} scale")
            if np.any(s <= 0):
                raise SceneError(f"obstacle {name!r}: scale must be positive in x, y and z, got {scale!r}")
            mp = load_mesh_pieces(path, name, scale=s, options=mesh_options)
            warnings.extend(mp.warnings)
    except SceneError:
        raise
    except InputError as e:  # ShapeError from geometry: same message, scene error type
        raise SceneError(str(e)) from e
    if "scale" in o and kind != "mesh":
        warnings.append(f"obstacle {name!r}: 'scale' applies to meshes only; ignored")
    if mp is not None:
        return list(mp.pieces), warnings, mp
    if kind == "pieces":
        return polys, warnings, None
    return [poly], warnings, None


def load_mesh_pieces(path: str, name: str, scale: Any = (1.0, 1.0, 1.0), transform: Any | None = None,
                     options: Mapping[str, Any] | None = None) -> MeshPieces:
    """A mesh file as convex pieces under the ``mesh.*`` parameters in ``options``
    (defaults from the parameter table): read with ``read_mesh_file``, then
    :func:`.mesh.decompose`."""
    from ..base.params import SPECS
    from .geometry import read_mesh_file

    opts = options or {}
    mode = opts.get("mesh.decomposition", SPECS["mesh.decomposition"].default)
    cache = opts.get("mesh.cache_dir", SPECS["mesh.cache_dir"].default) or None
    budget = float(opts.get("mesh.decomposition_budget", SPECS["mesh.decomposition_budget"].default))
    v, f = read_mesh_file(path, name, scale=scale, transform=transform)
    try:
        return decompose(v, f, name, mode=mode, cache_dir=cache, budget=budget)
    except InputError as e:
        raise SceneError(f"{e} (mesh file {path!r})") from None


def scene_from_dict(data: Any, base_dir: str | None = None, source: str | None = None,
                    options: Mapping[str, Any] | None = None) -> Scene:
    """Build and validate a Scene from the parsed YAML mapping (see INTERFACE.md).

    ``base_dir`` is where relative mesh paths start (default: the current directory).
    Raises SceneError on: not a mapping; missing or empty goals; a goal or start that
    is not 3 finite numbers; non-finite numbers; a box with min >= max; a degenerate
    hull; a missing or unreadable mesh; a missing or duplicate obstacle name; a
    negative or non-finite robot_radius; DUPLICATE GOALS (two goals coinciding within
    the scene tolerance are rejected, naming both indices, since a goal's index is its
    identity and a zero-length leg is almost certainly a mistake); a goal or the start
    strictly inside an obstacle grown by robot_radius (touching the surface is fine).
    Unknown keys are reported in ``Scene.warnings``. ``options`` (parameter values, e.g.
    the CLI's ``--set``) override the scene's ``params`` for the ``mesh.*`` parameters
    that decide how meshes are decomposed.
    """
    if not isinstance(data, Mapping):
        raise SceneError(f"a scene must be a mapping with obstacles and goals, got {type(data).__name__}")
    fleet, data = fleet_from_dict(data)
    warnings = [f"unknown scene key {k!r} ignored" for k in data if k not in _TOP_KEYS]
    frame_id = data.get("frame_id", "map")
    if frame_id is None:
        frame_id = "map"
    if not isinstance(frame_id, str) or not frame_id:
        raise SceneError(f"frame_id must be a non-empty string, got {frame_id!r}")
    r = data.get("robot_radius", 0.0)
    if r is None:
        r = 0.0
    _check_radius(r)
    r = float(r)
    params = _scene_params(data.get("params"))
    _tour_options(data.get("tour"), params)
    # Obstacles.
    raw_obs = data.get("obstacles", [])
    if raw_obs is None:
        raw_obs = []
    if not isinstance(raw_obs, (list, tuple)):
        raise SceneError(f"obstacles must be a list, got {type(raw_obs).__name__}")
    obstacles: list[ConvexPolyhedron] = []
    meshes: dict[str, MeshPieces] = {}
    seen: dict[str, int] = {}
    mesh_options = {**params, **{k: v for k, v in (options or {}).items() if str(k).startswith("mesh.")}}
    for i, o in enumerate(raw_obs):
        polys, w, mp = _obstacle(i, o, base_dir, mesh_options)
        name = polys[0].name
        if name in seen:
            raise SceneError(
                f"obstacle name {name!r} is used twice (obstacles {seen[name]} and {i})"
            )
        seen[name] = i
        obstacles.extend(polys)
        if mp is not None:
            meshes[name] = mp
        warnings.extend(w)
    # Goals and start.
    raw_goals = data.get("goals")
    if raw_goals is None:
        raise SceneError("the scene has no goals")
    if not isinstance(raw_goals, (list, tuple)) or len(raw_goals) == 0:
        raise SceneError("goals must be a non-empty list of [x, y, z] points")
    goals = np.stack([_vec3(g, f"goal {i}") for i, g in enumerate(raw_goals)])
    start = data.get("start")
    start = None if start is None else _vec3(start, "start")
    return _validated(Scene(frame_id, r, obstacles, goals, start, source, warnings, params, meshes, fleet))


def fleet_from_dict(data: Mapping[str, Any]) -> tuple[FleetSpec | None, dict[str, Any]]:
    """The fleet keys of a scene mapping (``robots``; ``objective`` and ``return_to_start``
    under ``tour``) and the mapping without them (what :func:`scene_from_dict` reads
    besides). (None, data) when there is no ``robots`` key; SceneError naming the culprit
    on a malformed entry (a robot without a start, a name used twice, an unknown
    objective, fleet keys without robots, a top-level start beside robots)."""
    rest = dict(data)
    tour = rest.get("tour")
    fleet_keys: dict[str, Any] = {}
    if isinstance(tour, Mapping):
        tour = dict(tour)
        fleet_keys = {k: tour.pop(k) for k in _FLEET_TOUR_KEYS if k in tour}
        rest["tour"] = tour or None
    raw = rest.pop("robots", None)
    if raw is None:
        if fleet_keys:
            raise SceneError(f"tour: {', '.join(fleet_keys)} needs a robots list")
        return None, rest
    if not isinstance(raw, (list, tuple)) or not raw:
        raise SceneError("robots must be a non-empty list of {name, start}")
    names: list[str] = []
    starts = []
    for i, r in enumerate(raw):
        if not isinstance(r, Mapping) or "start" not in r:
            raise SceneError(f"robot {i}: needs a start [x, y, z] (and a name), got {r!r}")
        name = str(r.get("name", f"robot{i}"))
        if name in names:
            raise SceneError(f"robot name {name!r} is used twice (robots {names.index(name)} and {i})")
        names.append(name)
        starts.append(_vec3(r["start"], f"robot {name!r}: start"))
    objective = fleet_keys.get("objective", "makespan")
    if objective not in FLEET_OBJECTIVES:
        raise SceneError(f"tour: objective must be one of {', '.join(FLEET_OBJECTIVES)}, got {objective!r}")
    back = fleet_keys.get("return_to_start", True)
    if not isinstance(back, bool):
        raise SceneError(f"tour: return_to_start must be true or false, got {back!r}")
    if rest.get("start") is not None:
        raise SceneError("a scene with robots gives each robot's start, not a top-level start")
    return FleetSpec(names, np.array(starts, dtype=np.float64).reshape(-1, 3), objective, back), rest


def _check_radius(r: Any) -> None:
    if not _is_number(r) or not math.isfinite(float(r)) or float(r) < 0 or float(r) > MAX_COORDINATE:
        raise SceneError(f"robot_radius must be a finite number >= 0, got {r!r}")


def _scene_params(raw: Any) -> dict[str, Any]:
    """The scene's optional ``params`` mapping, validated against the parameter table."""
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise SceneError(f"params must be a mapping of parameter names to values, got {raw!r}")
    from ..base.params import SPECS, Params

    for k in raw:
        if k in ("frame_id", "robot_radius"):
            raise SceneError(f"params: give {k!r} as a top-level scene key, not under params")
        if k in SPECS and SPECS[k].node_only:
            raise SceneError(f"params: {k!r} is a node-only parameter")
    try:
        p = Params({str(k): v for k, v in raw.items()})
    except InputError as e:
        raise SceneError(f"params: {e}") from None
    return {str(k): p[str(k)] for k in raw}


def _tour_options(raw: Any, params: dict[str, Any]) -> None:
    """The scene's optional top-level ``tour`` mapping (``open: true|false``) into ``params``."""
    if raw is None:
        return
    if not isinstance(raw, Mapping):
        raise SceneError(f"tour must be a mapping such as {{open: true}}, got {raw!r}")
    for k, v in raw.items():
        if k != "open":
            raise SceneError(f"tour: unknown key {k!r} (known: open; with robots also "
                              f"{', '.join(_FLEET_TOUR_KEYS)})")
        if not isinstance(v, bool):
            raise SceneError(f"tour: open must be true or false, got {v!r}")
        if "tour.open" in params and params["tour.open"] != v:
            raise SceneError(f"tour: open is {v!r} but params gives tour.open {params['tour.open']!r}")
        params["tour.open"] = v


def scene_from_parts(
    frame_id: str,
    robot_radius: float,
    obstacles: Sequence[ConvexPolyhedron],
    goals: Any,
    start: Any | None = None,
    source: str | None = None,
    warnings: Sequence[str] = (),
    meshes: Mapping[str, MeshPieces] | None = None,
    fleet: FleetSpec | None = None,
) -> Scene:
    """A validated Scene from already-built obstacles (the ROS node's path): same checks
    as ``scene_from_dict`` on goals, start, radius, names and goals inside obstacles.
    The pieces of one decomposed obstacle share its name and come one after another
    (``meshes`` maps such names to their original meshes, for verification). ``fleet``:
    the robots of a fleet plan, their starts checked like the start (naming the robot)."""
    r = robot_radius
    _check_radius(r)
    seen: dict[str, int] = {}
    for i, o in enumerate(obstacles):
        if not isinstance(o, ConvexPolyhedron):
            raise SceneError(f"obstacle {i} is not a ConvexPolyhedron")
        prev = obstacles[i - 1] if i else None
        piece = prev is not None and prev.name == o.name and prev is not o
        if o.name in seen and not piece:
            raise SceneError(f"obstacle name {o.name!r} is used twice (obstacles {seen[o.name]} and {i})")
        seen.setdefault(o.name, i)
    try:
        g = np.asarray(goals, dtype=np.float64) if goals is not None else np.zeros((0, 3))
    except (TypeError, ValueError):
        raise SceneError("goals must be an (n, 3) array of numbers") from None
    if g.size == 0:
        raise SceneError("the scene has no goals")
    if g.ndim != 2 or g.shape[1] != 3:
        raise SceneError(f"goals must be an (n, 3) array, got shape {g.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(g), axis=1))
    if len(bad):
        raise InvalidGoalError(f"goal {int(bad[0])} has a non-finite coordinate: {g[bad[0]].tolist()}",
                               int(bad[0]))
    big = np.flatnonzero(np.abs(g).max(axis=1) > MAX_COORDINATE)
    if len(big):
        raise InvalidGoalError(f"goal {int(big[0])} has a coordinate beyond +-{MAX_COORDINATE:g} m: "
                               f"{g[big[0]].tolist()}", int(big[0]))
    st = None
    if start is not None:
        try:
            st = np.asarray(start, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InvalidStartError(f"start must be 3 finite numbers, got {start!r}") from None
        if st.shape != (3,) or not np.all(np.isfinite(st)) or float(np.abs(st).max()) > MAX_COORDINATE:
            raise InvalidStartError(f"start must be 3 finite numbers within +-{MAX_COORDINATE:g} m, "
                             f"got {np.asarray(start).tolist()}")
    if not isinstance(frame_id, str) or not frame_id:
        raise SceneError(f"frame_id must be a non-empty string, got {frame_id!r}")
    return _validated(Scene(frame_id, float(r), list(obstacles), g.copy(), st, source, list(warnings),
                            meshes=dict(meshes or {}), fleet=_checked_fleet(fleet, st)))


def _checked_fleet(fleet: FleetSpec | None, start: np.ndarray | None) -> FleetSpec | None:
    """A fleet given in memory, checked as a scene file's would be: names unique and
    non-empty, one start per robot, each 3 finite numbers in range (InvalidStartError
    naming the robot), a known objective, no top-level start beside it."""
    if fleet is None:
        return None
    names = [str(n) for n in fleet.names]
    starts = np.asarray(fleet.starts, dtype=np.float64)
    if not names:
        raise SceneError("a fleet needs at least one robot")
    if starts.shape != (len(names), 3):
        raise SceneError(f"a fleet needs one start [x, y, z] per robot: {len(names)} robots, "
                         f"starts of shape {starts.shape}")
    for i, name in enumerate(names):
        if not name:
            raise SceneError(f"robot {i}: the name is empty")
        if name in names[:i]:
            raise SceneError(f"robot name {name!r} is used twice (robots {names.index(name)} and {i})")
        p = starts[i]
        if not np.all(np.isfinite(p)) or float(np.abs(p).max()) > MAX_COORDINATE:
            raise InvalidStartError(f"robot {name!r}: start must be 3 finite numbers within "
                                    f"+-{MAX_COORDINATE:g} m, got {p.tolist()}")
    if fleet.objective not in FLEET_OBJECTIVES:
        raise SceneError(f"objective must be one of {', '.join(FLEET_OBJECTIVES)}, got {fleet.objective!r}")
    if start is not None:
        raise SceneError("a fleet gives each robot's start, not one start")
    return FleetSpec(names, starts.copy(), fleet.objective, bool(fleet.return_to_start))


def _validated(scene: Scene) -> Scene:
    """Geometric checks shared by both constructors: duplicate goals, goals or start
    inside a grown obstacle; adds a warning per face-to-face seam."""
    goals, start, obstacles, r = scene.goals, scene.start, scene.obstacles, scene.robot_radius
    goals.setflags(write=False)
    # Duplicate goals.
    pairs = sorted(cKDTree(goals).query_pairs(scene.tol)) if len(goals) > 1 else []
    if pairs:
        i, j = pairs[0]
        raise DuplicateGoalsError(
            f"goals {i} and {j} coincide at {_fmt(goals[i])}; each goal must be a distinct point"
        )
    # Goals / start inside a (grown) obstacle.
    if obstacles:
        try:
            world = scene.world()
        except InputError as e:
            raise SceneError(str(e)) from e
        grown = f" (grown by robot_radius {r:g})" if r > 0 else ""
        inside = world.points_inside(goals)
        bad = np.flatnonzero(inside >= 0)
        if len(bad):
            i = int(bad[0])
            more = f" ({len(bad) - 1} more goals are inside obstacles)" if len(bad) > 1 else ""
            culprit = obstacles[inside[i]].name
            raise GoalInObstacleError(f"goal {i} at {_fmt(goals[i])} lies inside obstacle {culprit!r}{grown}{more}")
        if start is not None:
            k = int(world.points_inside(start[None])[0])
            if k >= 0:
                raise InvalidStartError(f"start at {_fmt(start)} lies inside obstacle {obstacles[k].name!r}{grown}")
        if scene.fleet is not None:
            inside = world.points_inside(scene.fleet.starts)
            for name, k, p in zip(scene.fleet.names, inside, scene.fleet.starts):
                if k >= 0:
                    raise InvalidStartError(f"robot {name!r}: start at {_fmt(p)} lies inside obstacle "
                                            f"{obstacles[int(k)].name!r}{grown}")
        for a, b in sorted({(obstacles[j].name, obstacles[k].name) for j, _, k, _ in world.seams
                            if obstacles[j].name != obstacles[k].name}):
            scene.warnings.append(
                f"obstacles {a!r} and {b!r} touch face to face; no path passes through the seam "
                "between them"
            )
    return scene


def _fmt(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in p) + "]"


def load_scene(path: str | os.PathLike[str], options: Mapping[str, Any] | None = None) -> Scene:
    """Read and validate a scene YAML file; errors name the file and the culprit.
    ``options``: see :func:`scene_from_dict`."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except FileNotFoundError:
        raise SceneError(f"scene file {path!r} does not exist") from None
    except OSError as e:
        raise SceneError(f"cannot read scene file {path!r}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise SceneError(f"scene file {path!r} is not valid YAML: {e}") from None
    except UnicodeDecodeError:
        raise SceneError(f"scene file {path!r} is not UTF-8 text") from None
    try:
        return scene_from_dict(data, base_dir=os.path.dirname(os.path.abspath(path)), source=path,
                               options=options)
    except SceneError as e:
        raise SceneError(f"{os.path.basename(path)}: {e}") from e


def scene_to_dict(scene: Scene, params: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The scene as a YAML-ready mapping in the INTERFACE.md format: every obstacle as the
    ``vertices`` list of its (original, un-grown) polyhedron, whose hull is the same
    polyhedron (an obstacle of several convex pieces, a decomposed mesh, as the
    ``pieces`` list of their vertex lists), so ``scene_from_dict(scene_to_dict(s))``
    reproduces ``s``'s polyhedra (floats are written exactly; the original meshes, used
    only for verification, are not written); a fleet's robots as ``robots`` and ``tour``
    (objective, return_to_start). ``params`` (optional) goes under ``params``, without ``frame_id``
    and ``robot_radius``, which are top-level keys; non-default values only."""
    out: dict[str, Any] = {
        "frame_id": scene.frame_id,
        "robot_radius": float(scene.robot_radius),
        "obstacles": _obstacle_entries(scene.obstacles),
        "goals": np.asarray(scene.goals, dtype=float).tolist(),
    }
    if scene.start is not None:
        out["start"] = np.asarray(scene.start, dtype=float).tolist()
    if scene.fleet is not None:
        f = scene.fleet
        out["robots"] = [{"name": n, "start": np.asarray(p, dtype=float).tolist()} for n, p in zip(f.names, f.starts)]
        out["tour"] = {"objective": f.objective, "return_to_start": bool(f.return_to_start)}
    if params:
        from ..base.params import SPECS

        kept = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in params.items()
                if k not in ("frame_id", "robot_radius") and k in SPECS and not SPECS[k].node_only
                and v != SPECS[k].default}
        if kept:
            out["params"] = kept
    return out


def _obstacle_entries(obstacles: Sequence[ConvexPolyhedron]) -> list[dict[str, Any]]:
    """One entry per obstacle: ``vertices``, or ``pieces`` for consecutive pieces of one name."""
    out: list[dict[str, Any]] = []
    groups: list[list[ConvexPolyhedron]] = []
    for o in obstacles:
        if groups and groups[-1][0].name == o.name:
            groups[-1].append(o)
        else:
            groups.append([o])
    for g in groups:
        if len(g) == 1:
            out.append({"name": g[0].name, "vertices": np.asarray(g[0].vertices, dtype=float).tolist()})
        else:
            out.append({"name": g[0].name, "pieces": [np.asarray(p.vertices, dtype=float).tolist() for p in g]})
    return out


def save_scene(scene: Scene, path: str | os.PathLike[str], params: Mapping[str, Any] | None = None,
               comment: str | None = None) -> str:
    """Write ``scene_to_dict(scene, params)`` as a YAML scene file (``comment`` becomes
    ``#`` lines at the top); returns the path. Parent directories are created."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    text = yaml.safe_dump(scene_to_dict(scene, params), sort_keys=False, default_flow_style=None)
    head = "".join(f"# {line}\n" for line in (comment or "").splitlines())
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(head + text)
    os.replace(tmp, path)
    return path

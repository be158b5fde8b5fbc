"""The leg cache: replanning after a small change keeps every leg that provably stays shortest.

A robot stack republishes its obstacles often (a pallet moved, a door closed) and adds or
drops goals; most legs of the last plan are not affected, and which ones are can be
decided exactly. :class:`LegCache` sits between whoever asks for legs (the planner, the
lazy tour search) and :func:`~.legs.plan_legs`: :meth:`LegCache.get` answers the legs it
knows and names the pairs still to plan, :meth:`LegCache.put` stores what was planned.

Legs are keyed by their two end points (exact float64 coordinates, either order) and
belong to one obstacle set. When :meth:`LegCache.update` is given a new obstacle set it
diffs the old and the new one per obstacle, by name and by the grown geometry (its
content hash): *added*, *removed*, and *moved* (same name, other geometry) = removed +
added. A stored leg of length ``L`` between ``p`` and ``q`` stays iff

- its path meets none of the added obstacles (grown; the exact segment test of
  :class:`.World`, run against a world of the added obstacles only): the path is still
  collision-free, and since adding obstacles never shortens a path, still the shortest;
- and no removed obstacle (grown) meets its ellipsoid ``{x : |x - p| + |x - q| <= L}``:
  every path shorter than ``L`` lies inside that ellipsoid, so if nothing was removed
  there, no shorter path has become possible. Decided per obstacle by a lower bound of
  ``min over the obstacle of |x - p| + |x - q|`` (:func:`ellipsoid_clear`): a cheap one
  first (twice the distance of the ellipsoid's centre to the obstacle's bounding box,
  the distances of the foci to it), then Frank-Wolfe over the obstacle's vertices, whose
  duality gap gives a certified lower bound; an undecided case counts as a meeting. A
  straight leg (``L = |p - q|``) needs no test: nothing is shorter than a segment.
  For a *moved* obstacle only the space it frees can carry a new path: the part of its
  old shape outside its new one, covered by convex pieces (:func:`freed_pieces`, the old
  shape clipped by each facet plane of the new one); each piece is tested as above. So
  a shelf moved by 0.5 m is tested as the 0.5 m slab it left, not its whole footprint.

Unreachable legs (length inf) stay unreachable when obstacles are only added; after any
removal they are planned again. Anything else — the robot radius, the frame, the
world's seam policy, any parameter a leg depends on (:func:`~.legs.leg_params_key`) —
clears the cache. Removed goals drop their legs (:meth:`LegCache.retain`); new goals
only need theirs. The cache never reaches inside the leg planner: it only decides which
pairs to plan.

Serialised with :meth:`LegCache.to_json` / :meth:`LegCache.from_json` (the ``reuse``
object of ``pathcoord plan --json``; ``pathcoord plan --reuse PREVIOUS.json`` reads it).
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.errors import InputError
from ..base.params import Params
from ..base.progress import Reporter
from ..base.termination import NEVER, Termination
from ..world.geometry import ConvexPolyhedron
from ..world.world import World
from .avoidance import PairPath
from .leg import PreparedScene, leg_params_key, plan_legs

#: Version of the serialised form (:meth:`LegCache.to_json`).
FORMAT_VERSION = 1

PointKey = bytes
PairKey = tuple[PointKey, PointKey]


def point_key(x: Any) -> PointKey:
    """The exact key of a point: its three float64 coordinates (-0.0 taken as 0.0)."""
    a = np.asarray(x, dtype=np.float64).reshape(3) + 0.0
    return a.tobytes()


def obstacle_digest(o: ConvexPolyhedron) -> str:
    """Content hash of one (grown) obstacle: its name and vertices, in order."""
    h = hashlib.sha256()
    h.update(o.name.encode())
    h.update(np.ascontiguousarray(o.vertices, dtype=np.float64).tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class _Leg:
    """One stored leg, oriented from the first point of its key to the second."""

    length: float
    points: np.ndarray | None     # (k, 3), read-only; None when unreachable
    method: str
    verified: bool = False        # checked by the independent verifier in the plan that made it
    from_file: bool = False       # read from an earlier result (JSON), not planned in this process


@dataclass(frozen=True)
class _Obstacle:
    """What the cache remembers of one grown obstacle: enough to test ellipsoids."""

    digest: str
    vertices: np.ndarray          # (V, 3) grown vertices


@dataclass(frozen=True)
class _Context:
    """Everything besides the obstacles that a leg depends on; a change clears the cache."""

    params_key: str
    frame_id: str
    robot_radius: float
    block_seams: bool


@dataclass(frozen=True)
class _State:
    """The cache's whole state, swapped in one assignment (a plan stopped by force can
    never leave the legs of one scene filed under another)."""

    context: _Context | None
    obstacles: dict[str, _Obstacle]
    tol: float
    legs: dict[PairKey, _Leg]
    tour: tuple[tuple[PointKey, ...], bool] | None = None   # the last tour's points in order, open?


def _empty() -> _State:
    return _State(None, {}, 0.0, {})


class LegCache:
    """Legs of earlier plans, kept as long as they provably stay shortest (module docstring).

    Use: :meth:`update` with the new plan's prepared scene and parameters (applies the
    rules), :meth:`retain` with its points (drops removed goals' legs), then any number of
    :meth:`get` / :meth:`put` (or :meth:`plan_legs`, which does both around
    :func:`~.legs.plan_legs`) for all pairs or any subset. ``last_update`` says what the
    last :meth:`update` did; ``reused`` / ``planned`` count the legs answered from the cache
    and planned since then (``reused_pairs``: which ones, keyed as asked). Thread-safe
    (one lock); one plan at a time is assumed.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state = _empty()
        self.last_update: dict[str, Any] = {}
        self.reused = 0
        self.planned = 0
        self.reused_pairs: list[tuple[int, int]] = []
        #: reused pairs whose leg the verifier passed when it was planned (see :meth:`get`)
        self.reused_verified: list[tuple[int, int]] = []
        #: reused pairs whose leg was read from an earlier result's JSON
        self.reused_from_file: list[tuple[int, int]] = []
        #: names of the obstacles the last :meth:`update` found added or moved; None when
        #: it kept nothing (first plan, or the cache was cleared)
        self.added_names: list[str] | None = None

    def __len__(self) -> int:
        return len(self._state.legs)

    def __repr__(self) -> str:
        return f"LegCache({len(self)} legs, {len(self._state.obstacles)} obstacles)"

    def copy(self) -> LegCache:
        """An independent cache with the same legs and obstacle set (counters reset)."""
        new = LegCache()
        st = self._state
        new._state = _State(st.context, dict(st.obstacles), st.tol, dict(st.legs), st.tour)
        return new

    def clear(self) -> None:
        """Forget everything (e.g. after a plan whose legs failed verification)."""
        with self._lock:
            self._state = _empty()

    # ------------------------------------------------------------------ the rules
    def update(self, prepared: PreparedScene, params: Params, frame_id: str = "",
               robot_radius: float | None = None) -> dict[str, Any]:
        """Bind the cache to a new obstacle set and parameters, keeping the legs the rules
        keep (module docstring); returns (and stores in ``last_update``) what happened:
        ``kept``, ``dropped_added`` (path meets an added obstacle), ``dropped_removed`` (a
        removed obstacle's freed space meets the ellipsoid), ``dropped_unreachable``,
        ``added`` / ``removed`` obstacle counts (a moved one counts in both),
        ``freed_pieces`` (convex pieces tested for the removed ones) and ``cleared`` (why
        everything went, or None); :meth:`retain` adds ``dropped_goals``."""
        world = prepared.world
        ctx = _Context(params_key=leg_params_key(params), frame_id=str(frame_id),
                       robot_radius=float(params["robot_radius"] if robot_radius is None else robot_radius),
                       block_seams=bool(world.block_seams))
        new_obs = {o.name: _Obstacle(obstacle_digest(o), np.asarray(o.vertices, dtype=np.float64))
                   for o in world.obstacles}
        with self._lock:
            old = self._state
            stats: dict[str, Any] = {"kept": 0, "dropped_added": 0, "dropped_removed": 0,
                                     "dropped_unreachable": 0, "added": 0, "removed": 0, "cleared": None}
            if old.context != ctx:
                stats["cleared"] = None if old.context is None else _why(old.context, ctx)
                self._state = _State(ctx, new_obs, world.tol, {})
                self.added_names = None
            else:
                removed = [n for n, o in old.obstacles.items() if new_obs.get(n, _NONE).digest != o.digest]
                added = [o for o in world.obstacles
                         if old.obstacles.get(o.name, _NONE).digest != new_obs[o.name].digest]
                stats["added"], stats["removed"] = len(added), len(removed)
                now = {o.name: o for o in world.obstacles}
                freed = [v for n in removed for v in freed_pieces(old.obstacles[n].vertices, now.get(n), n)]
                stats["freed_pieces"] = len(freed)
                legs = _filter(old.legs, added, freed, world, stats)
                stats["kept"] = len(legs)
                self._state = _State(ctx, new_obs, world.tol, legs, old.tour)
                self.added_names = [o.name for o in added]
            self.last_update = stats
            self.reused = 0
            self.planned = 0
            self.reused_pairs = []
            self.reused_verified = []
            self.reused_from_file = []
        return dict(stats)

    def retain(self, points: np.ndarray) -> int:
        """Drop every leg with an end point not among ``points`` (removed goals); returns how
        many were dropped."""
        keep = {point_key(x) for x in np.asarray(points, dtype=np.float64).reshape(-1, 3)}
        with self._lock:
            st = self._state
            legs = {k: v for k, v in st.legs.items() if k[0] in keep and k[1] in keep}
            dropped = len(st.legs) - len(legs)
            if dropped:
                self._state = _State(st.context, st.obstacles, st.tol, legs, st.tour)
        if dropped:
            self.last_update["dropped_goals"] = self.last_update.get("dropped_goals", 0) + dropped
        return dropped

    # ------------------------------------------------------------------ get / put
    def get(self, points: np.ndarray, pairs: Sequence[tuple[int, int]]
            ) -> tuple[dict[tuple[int, int], PairPath], list[tuple[int, int]]]:
        """The legs of ``pairs`` (indices into ``points`` (m, 3)) the cache knows, keyed and
        oriented as asked (a reused leg's points are bit-equal to the stored ones, reversed
        when asked the other way), and the pairs still to plan, in the given order."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        keys = [point_key(x) for x in pts]
        legs = self._state.legs
        known: dict[tuple[int, int], PairPath] = {}
        todo: list[tuple[int, int]] = []
        verified: list[tuple[int, int]] = []
        from_file: list[tuple[int, int]] = []
        for i, j in pairs:
            i, j = int(i), int(j)
            a, b = keys[i], keys[j]
            leg = legs.get((a, b) if a <= b else (b, a))
            if leg is None:
                todo.append((i, j))
                continue
            p = leg.points
            if p is not None and a > b:
                p = p[::-1]
            known[(i, j)] = PairPath(i, j, leg.length, None if p is None else p.copy(), method=leg.method)
            if leg.verified:
                verified.append((i, j))
            if leg.from_file:
                from_file.append((i, j))
        with self._lock:
            self.reused += len(known)
            self.reused_pairs.extend(known)
            self.reused_verified.extend(verified)
            self.reused_from_file.extend(from_file)
        return known, todo

    def put(self, points: np.ndarray, legs: Mapping[tuple[int, int], PairPath]) -> None:
        """Store planned legs (keyed as :func:`~.legs.plan_legs` answers: indices into
        ``points``) for the obstacle set of the last :meth:`update`."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        with self._lock:
            store = self._state.legs
            for (i, j), pp in legs.items():
                a, b = point_key(pts[i]), point_key(pts[j])
                path = None if pp.points is None else np.array(pp.points, dtype=np.float64)
                if path is not None and a > b:
                    path = path[::-1].copy()
                if path is not None:
                    path.setflags(write=False)
                store[(a, b) if a <= b else (b, a)] = _Leg(float(pp.length), path, str(pp.method))
            self.planned += len(legs)

    def mark_verified(self, points: np.ndarray, pairs: Sequence[tuple[int, int]]) -> int:
        """Note that the independent verifier passed the stored legs of ``pairs`` (indices
        into ``points``) against the obstacle set of the last :meth:`update`: a later plan
        that reuses one needs to check it only against the obstacles added since. Legs read
        from JSON start unverified. Returns how many stored legs were marked."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        count = 0
        with self._lock:
            store = self._state.legs
            for i, j in pairs:
                a, b = point_key(pts[int(i)]), point_key(pts[int(j)])
                k = (a, b) if a <= b else (b, a)
                leg = store.get(k)
                if leg is not None and not leg.verified:
                    store[k] = _Leg(leg.length, leg.points, leg.method, True, leg.from_file)
                    count += 1
        return count

    # ------------------------------------------------------------------ the last tour
    def remember_tour(self, points: np.ndarray, cycle: Sequence[int], open_tour: bool) -> None:
        """Keep the tour just planned (``cycle``: indices into ``points`` in tour order; a
        closed tour without its repeated first point) for the next plan's warm start."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        tour = (tuple(point_key(pts[int(i)]) for i in cycle), bool(open_tour))
        with self._lock:
            st = self._state
            self._state = _State(st.context, st.obstacles, st.tol, st.legs, tour)

    def previous_tour(self, points: np.ndarray, open_tour: bool) -> list[int] | None:
        """The last remembered tour over the points still among ``points``, as indices into
        ``points`` in its order (points it did not visit are left out); None when there is
        none, it was of the other kind (open / closed), or fewer than two of its points
        remain."""
        tour = self._state.tour
        if tour is None or tour[1] != bool(open_tour):
            return None
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        index = {}
        for i, x in enumerate(pts):
            index.setdefault(point_key(x), i)
        out, seen = [], set()
        for k in tour[0]:
            i = index.get(k)
            if i is not None and i not in seen:
                out.append(i)
                seen.add(i)
        return out if len(out) >= 2 else None

    def serve(self, points: np.ndarray, pairs: Sequence[tuple[int, int]],
              plan_fn: Callable[[list[tuple[int, int]]], Mapping[tuple[int, int], PairPath]],
              reporter: Reporter | None = None, force: Sequence[tuple[int, int]] = ()
              ) -> dict[tuple[int, int], PairPath]:
        """The legs ``pairs`` of ``points``: the known ones from the cache, the others from
        ``plan_fn(todo)`` (any leg planner keyed like :func:`~.legs.plan_legs`: the planner
        itself, a worker pool, the lazy search's batches), which are then stored. Pairs in
        ``force`` (e.g. traced ones) are always planned. Keyed and ordered as ``pairs``;
        ``reporter`` hears the reused legs as done. Call :meth:`update` first."""
        pairs = [(int(i), int(j)) for i, j in pairs]
        forced = {(int(i), int(j)) for i, j in force}
        known, todo = self.get(points, [pr for pr in pairs if pr not in forced])
        todo += [pr for pr in pairs if pr in forced]
        if reporter is not None and known:
            reporter("legs", legs_done=reporter.legs_done + len(known))
        new = dict(plan_fn(todo)) if todo else {}
        self.put(points, new)
        out = {**known, **new}
        return {pr: out[pr] for pr in pairs}

    def plan_legs(self, prepared: PreparedScene, points: np.ndarray, pairs: Sequence[tuple[int, int]],
                  params: Params, stop: Termination = NEVER, reporter: Reporter | None = None,
                  traces: dict[tuple[int, int], list] | None = None) -> dict[tuple[int, int], PairPath]:
        """:func:`~.legs.plan_legs` through the cache (same signature and answer): the known
        legs from the cache, the rest planned (with the same point indices, so exactly as
        from scratch) and stored. Pairs with a trace are always planned. Call
        :meth:`update` for ``prepared`` first."""
        return self.serve(points, pairs,
                          lambda todo: plan_legs(prepared, points, todo, params, stop=stop,
                                                 reporter=reporter, traces=traces),
                          reporter=reporter, force=list(traces or ()))

    # ------------------------------------------------------------------ serialisation
    def to_json(self, points: np.ndarray | None = None) -> dict[str, Any]:
        """The cache as plain JSON types: context, obstacles (name, hash, grown vertices)
        and, when ``points`` is given, the legs among them as ``{"i-j": {"length", "path",
        "method"}}`` with ``i < j`` indices into ``points`` (length None = unreachable);
        without ``points`` no legs (the plan JSON carries goal legs in ``pair_paths``)."""
        st = self._state
        out: dict[str, Any] = {"version": FORMAT_VERSION}
        if st.context is not None:
            out.update(params_key=st.context.params_key, frame_id=st.context.frame_id,
                       robot_radius=st.context.robot_radius, block_seams=st.context.block_seams)
        out["tol"] = st.tol
        out["obstacles"] = [{"name": n, "hash": o.digest, "vertices": o.vertices.tolist()}
                            for n, o in st.obstacles.items()]
        if points is not None:
            pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
            keys = [point_key(x) for x in pts]
            legs: dict[str, Any] = {}
            for i in range(len(pts)):
                for j in range(i + 1, len(pts)):
                    a, b = keys[i], keys[j]
                    leg = st.legs.get((a, b) if a <= b else (b, a))
                    if leg is None:
                        continue
                    p = leg.points
                    if p is not None and a > b:
                        p = p[::-1]
                    legs[f"{i}-{j}"] = {"length": leg.length if math.isfinite(leg.length) else None,
                                        "path": None if p is None else p.tolist(), "method": leg.method}
            out["legs"] = legs
        return out

    @classmethod
    def from_json(cls, obj: Mapping[str, Any], points: np.ndarray | None = None, what: str = "reuse") -> LegCache:
        """A cache from :meth:`to_json`'s object; its ``legs`` (if any) index ``points``.
        Raises :class:`~.errors.InputError` naming ``what`` when the object is malformed."""
        cache = cls()
        try:
            if int(obj.get("version", -1)) != FORMAT_VERSION:
                raise InputError(f"{what}: unknown format version {obj.get('version')!r} "
                                 f"(expected {FORMAT_VERSION})")
            ctx = _Context(params_key=str(obj["params_key"]), frame_id=str(obj["frame_id"]),
                           robot_radius=float(obj["robot_radius"]), block_seams=bool(obj["block_seams"]))
            obstacles: dict[str, _Obstacle] = {}
            for o in obj["obstacles"]:
                v = np.asarray(o["vertices"], dtype=np.float64).reshape(-1, 3)
                if not np.all(np.isfinite(v)) or len(v) == 0:
                    raise InputError(f"{what}: obstacle {o.get('name')!r} has no or non-finite vertices")
                obstacles[str(o["name"])] = _Obstacle(str(o["hash"]), v)
            legs: dict[PairKey, _Leg] = {}
            if obj.get("legs") and points is not None:
                pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
                for name, leg in obj["legs"].items():
                    i, j = (int(s) for s in str(name).split("-"))
                    ln = leg.get("length")
                    path = leg.get("path")
                    _store(legs, pts[i], pts[j], math.inf if ln is None else float(ln),
                           None if path is None else np.asarray(path, dtype=np.float64).reshape(-1, 3),
                           str(leg.get("method", "reused")))
            cache._state = _State(ctx, obstacles, float(obj.get("tol", 0.0)), legs)
        except InputError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
            raise InputError(f"{what}: malformed leg cache ({type(e).__name__}: {e})") from None
        return cache

    @classmethod
    def from_plan_json(cls, obj: Mapping[str, Any], what: str = "the previous result") -> LegCache:
        """A cache from a ``pathcoord plan --json`` object: its ``goals``, ``start``,
        ``pair_lengths`` (null = unreachable, unless ``pair_computed`` says the pair was
        not planned), ``pair_paths`` and its ``reuse`` object (context, obstacles, the
        legs to the start, the goal legs' methods). Raises :class:`~.errors.InputError`
        naming ``what`` when something is missing or malformed."""
        if not isinstance(obj, Mapping):
            raise InputError(f"{what} is not a JSON object")
        if "reuse" not in obj or not isinstance(obj["reuse"], Mapping):
            raise InputError(f"{what} has no 'reuse' object (it was not written by 'pathcoord plan --json' "
                             f"of this version)")
        try:
            goals = np.asarray(obj["goals"], dtype=np.float64).reshape(-1, 3)
            start = obj.get("start")
            points = goals if start is None else np.vstack([goals, np.asarray(start, dtype=np.float64).reshape(1, 3)])
            n = len(goals)
            lengths = np.array([[np.inf if v is None else float(v) for v in row] for row in obj["pair_lengths"]],
                               dtype=np.float64).reshape(n, n)
            paths = {}
            for name, path in (obj.get("pair_paths") or {}).items():
                i, j = (int(x) for x in str(name).split("-"))
                paths[(min(i, j), max(i, j))] = np.asarray(path, dtype=np.float64).reshape(-1, 3)
            methods = {}
            for name, m in (obj["reuse"].get("methods") or {}).items():
                i, j = (int(x) for x in str(name).split("-"))
                methods[(i, j)] = str(m)
            computed = obj.get("pair_computed")
            computed = None if computed is None else np.asarray(computed, dtype=bool).reshape(n, n)
            tour = obj["reuse"].get("tour")
            cycle = None if tour is None else [int(x) for x in tour["cycle"]]
            if cycle is not None and any(not 0 <= x < len(points) for x in cycle):
                raise ValueError(f"tour point {max(cycle)} is not among the {len(points)} points")
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise InputError(f"{what}: malformed plan result ({type(e).__name__}: {e})") from None
        if not (np.all(np.isfinite(points)) and np.all(np.isfinite(lengths) | np.isinf(lengths))):
            raise InputError(f"{what}: non-finite goal coordinates or lengths")
        cache = cls.from_json(obj["reuse"], points, what=f"{what}: reuse")
        cache.add_legs(goals, lengths, paths, methods, computed)
        if cycle is not None:
            cache.remember_tour(points, cycle, bool(tour.get("open", False)))
        return cache

    def add_legs(self, points: np.ndarray, lengths: np.ndarray, paths: Mapping[tuple[int, int], Any],
                 methods: Mapping[tuple[int, int], str] | None = None,
                 computed: np.ndarray | None = None) -> int:
        """Store legs given as a length matrix over ``points`` (inf = unreachable) and
        paths ``{(i, j): points}`` for ``i < j`` (the plan JSON's ``pair_lengths`` /
        ``pair_paths``); ``computed`` (bool matrix) limits them to the pairs that were
        planned. Returns how many legs were stored."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        L = np.asarray(lengths, dtype=np.float64)
        n = len(pts)
        count = 0
        with self._lock:
            store = self._state.legs
            for i in range(n):
                for j in range(i + 1, n):
                    if computed is not None and not computed[i, j]:
                        continue
                    path = paths.get((i, j))
                    if path is None and math.isfinite(L[i, j]):
                        continue          # a length without its path: not reusable
                    if path is not None and len(path) == 2:
                        continue          # a visible pair: the planner draws it straight itself
                    method = (methods or {}).get((i, j)) or ("unreachable" if path is None else
                                                             "straight" if len(path) == 2 else "reused")
                    _store(store, pts[i], pts[j], float(L[i, j]),
                           None if path is None else np.asarray(path, dtype=np.float64).reshape(-1, 3), method)
                    count += 1
        return count


_NONE = _Obstacle("", np.zeros((0, 3)))


def _store(legs: dict[PairKey, _Leg], p: np.ndarray, q: np.ndarray, length: float,
           path: np.ndarray | None, method: str) -> None:
    a, b = point_key(p), point_key(q)
    if path is not None:
        path = (path[::-1] if a > b else path).copy()
        path.setflags(write=False)
    legs[(a, b) if a <= b else (b, a)] = _Leg(length, path, method, from_file=True)


def _why(old: _Context, new: _Context) -> str:
    for field, what in (("robot_radius", "the robot radius"), ("frame_id", "the frame"),
                        ("block_seams", "the seam policy"), ("params_key", "a leg parameter")):
        if getattr(old, field) != getattr(new, field):
            return f"{what} changed"
    return "the context changed"


def freed_pieces(old: np.ndarray, new: ConvexPolyhedron | None, name: str = "removed") -> list[np.ndarray]:
    """Convex pieces (as vertex arrays) covering the space a removed obstacle frees.

    ``old``: the removed (grown) shape's vertices; ``new``: the same obstacle's new (grown)
    shape when it moved, else None (then the whole old shape is the one piece). Only a
    point strictly inside the old shape and not strictly inside the new one can have
    become free, and ``int(old) \\ int(new)`` lies in the union over the new shape's facets
    ``n . x <= b`` of ``old ∩ {n . x >= b}``: the old polytope clipped by one plane (its
    vertices on the far side plus its edges' crossings of the plane). Pieces without
    volume (no old vertex strictly beyond the plane) free nothing and are left out. A
    shape moved by 0.5 m thus frees a 0.5 m slab, not its whole footprint."""
    V = np.asarray(old, dtype=np.float64).reshape(-1, 3)
    if new is None:
        return [V]
    try:
        hull = ConvexPolyhedron.from_points(V, name)
    except InputError:
        return [V]                                   # cannot clip it: the whole shape (conservative)
    V, E = hull.vertices, hull.edges
    scale = max(float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))), 1e-300)
    out: list[np.ndarray] = []
    for nk, bk in zip(np.asarray(new.normals), np.asarray(new.offsets)):
        s = V @ nk - bk                              # > 0: beyond the plane (outside the new shape)
        if not np.any(s > 1e-12 * scale):
            continue
        a, b = s[E[:, 0]], s[E[:, 1]]
        cross = (a > 0) != (b > 0)
        t = a[cross] / (a[cross] - b[cross])
        X = V[E[cross, 0]] + t[:, None] * (V[E[cross, 1]] - V[E[cross, 0]])
        out.append(np.vstack([V[s >= 0], X]))
    return out


def _filter(legs: dict[PairKey, _Leg], added: list[ConvexPolyhedron], removed: list[np.ndarray],
            world: World, stats: dict[str, Any]) -> dict[PairKey, _Leg]:
    """The legs that stay under the rules (module docstring), counting the others;
    ``removed``: vertex sets of the convex pieces the removed obstacles free."""
    if not added and not removed:
        return dict(legs)
    keys = list(legs)
    ok = np.ones(len(keys), dtype=bool)
    finite = np.array([math.isfinite(legs[k].length) and legs[k].points is not None for k in keys], dtype=bool)
    if removed:
        # unreachable legs: planned again after anything is freed (keep it simple)
        stats["dropped_unreachable"] = int(np.count_nonzero(~finite))
        ok &= finite
    # 1. a path that meets an added obstacle (grown) is no longer collision-free
    if added and finite.any():
        aw = World(added, tol=world.tol, block_seams=world.block_seams)
        idx = np.flatnonzero(finite)
        seg_a, seg_b, owner = [], [], []
        for r in idx:
            p = legs[keys[r]].points
            seg_a.append(p[:-1])
            seg_b.append(p[1:])
            owner.append(np.full(len(p) - 1, r))
        blocked = aw.segments_blocked(np.vstack(seg_a), np.vstack(seg_b))
        hit = np.unique(np.concatenate(owner)[blocked])
        stats["dropped_added"] = int(len(hit))
        ok[hit] = False
    # 2. a removed obstacle that meets the ellipsoid may allow a shorter path
    if removed:
        idx = np.flatnonzero(ok)
        if len(idx):
            P = np.array([np.frombuffer(keys[r][0], dtype=np.float64) for r in idx])
            Q = np.array([np.frombuffer(keys[r][1], dtype=np.float64) for r in idx])
            L = np.array([legs[keys[r]].length for r in idx])
            straight = L <= np.linalg.norm(Q - P, axis=1) * (1 + 1e-12)
            clear = np.ones(len(idx), dtype=bool)
            for V in removed:
                todo = np.flatnonzero(clear & ~straight)
                if len(todo):
                    clear[todo] = ellipsoid_clear(P[todo], Q[todo], L[todo], V, world.tol)
            stats["dropped_removed"] = int(np.count_nonzero(~clear))
            ok[idx[~clear]] = False
    return {k: legs[k] for k, good in zip(keys, ok) if good}


def ellipsoid_clear(P: np.ndarray, Q: np.ndarray, L: np.ndarray, V: np.ndarray, tol: float = 0.0,
                    iterations: int = 60) -> np.ndarray:
    """(M,) bool: True where the convex hull of ``V`` (k, 3) PROVABLY does not meet the
    ellipsoid ``{x : |x - P[i]| + |x - Q[i]| <= L[i]}`` (with a margin of ``1e-9 L + tol``).

    A certified lower bound of ``f(x) = |x - p| + |x - q|`` over the hull is compared with
    ``L``: first ``max(2 d(m, B), d(p, B) + d(q, B))`` with ``m`` the ellipsoid's centre
    and ``B`` the hull's bounding box (``f(x) >= 2 |x - m|`` by the triangle inequality),
    then Frank-Wolfe over the vertices with an exact line search, whose duality gap bounds
    the minimum from below by convexity: ``min f >= f(x) + min_v grad f(x) . (v - x)``.
    False where the ellipsoid meets the hull (``f(x) <= L`` at some hull point) or where
    ``iterations`` did not decide: conservative.
    """
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    Q = np.asarray(Q, dtype=np.float64).reshape(-1, 3)
    L = np.asarray(L, dtype=np.float64).reshape(-1)
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    thresh = L * (1 + 1e-9) + tol
    lo, hi = V.min(axis=0), V.max(axis=0)

    def box_dist(X: np.ndarray) -> np.ndarray:
        return np.linalg.norm(X - np.clip(X, lo, hi), axis=1)

    lb = np.maximum(2 * box_dist(0.5 * (P + Q)), box_dist(P) + box_dist(Q))
    out = lb > thresh
    act = np.flatnonzero(~out)
    if not len(act):
        return out
    p, q, th = P[act], Q[act], thresh[act]

    def f(X: np.ndarray) -> np.ndarray:
        return np.linalg.norm(X - p, axis=-1) + np.linalg.norm(X - q, axis=-1)

    fv = np.linalg.norm(V[None] - p[:, None], axis=2) + np.linalg.norm(V[None] - q[:, None], axis=2)
    x = V[np.argmin(fv, axis=1)]
    fx = f(x)
    best_lb = np.full(len(act), -np.inf)
    undecided = np.ones(len(act), dtype=bool)
    met = fx <= th
    undecided &= ~met
    for _ in range(iterations):
        u = np.flatnonzero(undecided)
        if not len(u):
            break
        xu, pu, qu = x[u], p[u], q[u]
        dp, dq = xu - pu, xu - qu
        g = dp / np.maximum(np.linalg.norm(dp, axis=1), 1e-300)[:, None] + \
            dq / np.maximum(np.linalg.norm(dq, axis=1), 1e-300)[:, None]
        gv = g @ V.T                                          # (u, k)
        s_idx = np.argmin(gv, axis=1)
        gap = np.einsum("ij,ij->i", g, xu) - gv[np.arange(len(u)), s_idx]
        best_lb[u] = np.maximum(best_lb[u], fx[u] - np.maximum(gap, 0.0))
        proven = best_lb[u] > th[u]
        undecided[u[proven]] = False
        u = u[~proven]
        if not len(u):
            break
        y = _line_minimum(x[u], V[s_idx[~proven]], p[u], q[u])
        fy = np.linalg.norm(y - p[u], axis=1) + np.linalg.norm(y - q[u], axis=1)
        better = fy < fx[u]
        x[u[better]] = y[better]
        fx[u[better]] = fy[better]
        now_met = fx[u] <= th[u]
        met[u[now_met]] = True
        undecided[u[now_met]] = False
    out[act] = ~met & ~undecided
    return out


def _line_minimum(x: np.ndarray, s: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Per row, the minimiser of the convex ``f(x + t (s - x)) = |y - p| + |y - q|`` over
    t in [0, 1]: an exact line search, by bisection on the derivative (40 halvings)."""
    d = s - x
    a_ = np.zeros(len(x))
    b_ = np.ones(len(x))
    for _ in range(40):
        t = 0.5 * (a_ + b_)
        y = x + t[:, None] * d
        dp, dq = y - p, y - q
        der = np.einsum("ij,ij->i", dp / np.maximum(np.linalg.norm(dp, axis=1), 1e-300)[:, None] +
                        dq / np.maximum(np.linalg.norm(dq, axis=1), 1e-300)[:, None], d)
        pos = der > 0
        b_ = np.where(pos, t, b_)
        a_ = np.where(pos, a_, t)
    return x + (0.5 * (a_ + b_))[:, None] * d

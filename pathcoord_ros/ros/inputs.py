"""What the node holds between plans: obstacles, rejected markers, goals, start, stamps.

The input store of the ``path_coordinator`` node (docs/NODE.md, "inputs"). The node's
subscriptions hand it their messages; a plan takes a :class:`Snapshot` of it. Nothing
here plans or answers requests, and nothing here talks to the ROS graph but the clock
and the logger it is given.

- **Obstacles** by marker ``(ns, id)``; each message is converted outside the lock and
  swapped in whole (a bug in converting one message drops that message, never the set).
- **Pending meshes**: a mesh marker (MESH_RESOURCE, TRIANGLE_LIST) whose pieces neither
  the node's mesh cache nor the disk cache holds is decomposed in a worker process
  (:mod:`.decompositions`), never in the subscription's callback; until every such job of
  the current set has ended the world is *pending*: no snapshot is complete, and plans
  wait (:meth:`InputStore.wait_until_complete`). A job ends as the marker's obstacle, or
  as a rejection naming the obstacle and the step (a failure, its budget); a marker
  replaced, deleted or expired meanwhile ends its job (the worker is killed).
- **Rejected markers**: a marker the node could not use stays *rejected* (with the
  reason, naming ``ns/id``) until a good marker replaces it or it is deleted; plans fail
  with OBSTACLE_REJECTED meanwhile, so that no obstacle is silently left out. A marker
  rejected only because its frame had no transform yet is tried again at every plan.
- **Stamps**: the stamp of an obstacles message is the newest ``header.stamp`` among its
  markers; the store keeps the newest stamp taken in, and :meth:`InputStore.wait_for_stamp`
  waits (for ``min_obstacles_stamp``) until a message that new has been taken in. A
  snapshot is taken only when no decomposition is pending, so its stamp is the stamp of
  the newest message, whose decompositions have all ended.
- **Times** come from the node's clock (sim time with ``use_sim_time``): marker
  ``lifetime`` and ``start_timeout`` count on it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseArray, PoseStamped
from visualization_msgs.msg import MarkerArray

from ..core.base.errors import InputError, InvalidGoalError, InvalidStartError
from ..core.base.params import Params
from ..core.world.geometry import ConvexPolyhedron
from ..core.world.mesh import MeshPieces
from . import conversions as conv
from .decompositions import MeshJobs
from .tour_answer import NoGoalsError
from .transforms import FrameTransformer, TransformUnavailable

#: Seconds between two repeats of a warning about routine input (goals, start).
INPUT_WARN_THROTTLE_S = 10.0
_NS = 1_000_000_000


@dataclass(frozen=True)
class Snapshot:
    """The inputs of one plan, copied when its request arrived (later input counts for the
    next plan). Goals and start are in the node's frame; ``*_error`` is why the last
    message of that kind was refused (raised by the plan that would use it)."""

    obstacles: list[ConvexPolyhedron]
    goals: np.ndarray | None
    goals_error: InputError | None
    start: np.ndarray | None
    start_error: InputError | None
    params: Params
    #: the newest stamp of the obstacles messages taken in (zero: none stamped)
    obstacles_stamp: Time = field(default_factory=Time)
    #: why each rejected marker of the current set was rejected (sorted by ns/id)
    rejected: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    #: original meshes of decomposed obstacles by name (verification against the mesh)
    meshes: dict[str, Any] = field(default_factory=dict)
    #: the robots of a fleet request (a core FleetSpec), once its request has amended it
    fleet: Any = None
    #: the markers (``ns/id``) whose mesh decomposition was still running: the snapshot
    #: lacks them and must not be planned in (:meth:`InputStore.wait_until_complete`)
    pending: tuple[str, ...] = ()


@dataclass(frozen=True)
class PendingMesh:
    """A marker whose mesh decomposition runs: its name ``ns/id``, the worker's last
    ``stage`` and ``fraction`` (0..1), ``elapsed`` seconds and the mesh's ``triangles``."""

    name: str
    stage: str
    fraction: float
    elapsed: float
    triangles: int

    def text(self) -> str:
        return (f"obstacle {self.name!r}: mesh decomposition ({self.triangles} triangles) {self.stage}, "
                f"{100 * self.fraction:.0f} %, {self.elapsed:.1f} s")


class InputStore:
    """Obstacles, rejected markers, goals and start of one node, safe across threads.

    ``frame``: the node's ``frame_id``; ``clock``: the node's clock (``now()``);
    ``logger``: the node's logger; ``transformer``: lookups into ``frame``."""

    def __init__(self, frame: str, clock: Any, logger: Any, transformer: FrameTransformer,
                 mesh_cache: conv.MeshCache | None = None) -> None:
        self.frame = conv.normalize_frame(frame)
        self.clock = clock
        self.logger = logger
        self.transformer = transformer
        self.mesh_cache = mesh_cache if mesh_cache is not None else conv.MeshCache()
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)  # notified when obstacles are taken in
        self.jobs = MeshJobs(self._decomposed, logger)
        self.reset()

    def reset(self) -> None:
        """Forget every obstacle, rejected marker, goal and start (start-up, lifecycle cleanup)."""
        with self._lock:
            self._obstacles: dict[conv.ObstacleKey, conv.ObstacleUpdate] = {}
            self._rejected: dict[conv.ObstacleKey, conv.ObstacleUpdate] = {}
            self._pending: dict[conv.ObstacleKey, conv.ObstacleUpdate] = {}  # meshes being decomposed
            self._expires: dict[conv.ObstacleKey, int] = {}  # node-clock ns a marker expires
            self._stamp = Time()
            self._warned_markers: set[conv.ObstacleKey] = set()
            self._seen: set[str] = set()  # input kinds logged at INFO once (then DEBUG)
            self._goals: np.ndarray | None = None
            self._goals_error: InputError | None = None
            self._start: np.ndarray | None = None
            self._start_error: InputError | None = None
            self._start_time = 0  # node-clock ns of the start's arrival (or of its rejection)
            self.jobs.want([])

    def close(self) -> None:
        """End the decompositions (their workers) for good: the node is destroyed."""
        self.jobs.close()

    def _now(self) -> int:
        return int(self.clock.now().nanoseconds)

    # ------------------------------------------------------------------ obstacles
    def take_obstacles(self, msg: MarkerArray, mesh_options: Mapping[str, Any]) -> None:
        """Take in one obstacles message: convert it (outside the lock), then apply its
        changes, rejections, lifetimes and stamp at once, and wake plans waiting for it."""
        updates, warnings = conv.markers_to_updates(msg, self.frame, self.mesh_cache, mesh_options,
                                                    self.transformer.lookup, rejections=True, defer=True)
        stamp = conv.message_stamp(msg)
        now = self._now()
        with self._changed:
            self._apply(updates, now)
            if conv.stamp_ns(stamp) > conv.stamp_ns(self._stamp):
                self._stamp = stamp
            fresh = self._fresh_warnings(updates, warnings)
            count, rejected, pending = len(self._obstacles), len(self._rejected), len(self._pending)
            self._changed.notify_all()
        for u in updates:
            if u.action == "pending":
                self.logger.info(f"obstacle {conv.marker_name(*u.key)!r}: its mesh ({len(u.request.faces)} "
                                 f"triangles) is decomposed in a worker process; plans wait for it")
        for w in warnings:  # one WARN per marker (ns, id) while it stays bad; repeats at DEBUG
            if w in fresh:
                self.logger.warn(f"{w} (said once per marker; repeats are logged at DEBUG)")
            else:
                self.logger.debug(w)
        self._routine("obstacles", f"obstacles: {len(msg.markers)} markers, "
                                   f"{sum(u.action == 'add' for u in updates)} accepted, {len(warnings)} warnings; "
                                   f"{count} obstacles now" + (f", {rejected} rejected" if rejected else "")
                                   + (f", {pending} meshes being decomposed" if pending else ""))

    def _apply(self, updates: list[conv.ObstacleUpdate], now: int) -> None:
        """Apply ``updates`` to the held sets and their expiry times (lock held)."""
        self._changes(updates)
        expires = dict(self._expires)
        for u in updates:
            if u.action in ("add", "reject", "pending") and u.key is not None:
                if u.lifetime > 0:
                    expires[u.key] = now + int(u.lifetime * _NS)
                else:
                    expires.pop(u.key, None)
        self._expires = {k: t for k, t in expires.items()
                         if k in self._obstacles or k in self._rejected or k in self._pending}
        self._expire(now)

    def _changes(self, updates: list[conv.ObstacleUpdate]) -> None:
        """Apply ``updates`` to the obstacles, rejected and pending markers, and end the
        decompositions no pending marker needs any more (lock held)."""
        self._obstacles = conv.apply_updates(self._obstacles, updates)
        self._rejected = conv.apply_rejections(self._rejected, updates)
        pending = conv.apply_pending(self._pending, updates)
        if pending.keys() != self._pending.keys() or any(pending[k] is not self._pending[k] for k in pending):
            self._pending = pending
            self.jobs.want(u.request for u in pending.values())

    def _decomposed(self, job_key: str, local: MeshPieces | None, error: BaseException | None) -> None:
        """A decomposition ended (the watcher thread): each marker pending on it becomes its
        obstacle, or (an error) a rejected marker naming the obstacle and the step."""
        with self._changed:
            waiting = [(k, u) for k, u in sorted(self._pending.items()) if u.request.job_key == job_key]
            updates, warnings = [], []
            for k, u in waiting:
                if local is not None:
                    mp = u.request.posed(local)
                    updates.append(conv.ObstacleUpdate("add", key=k, ns=u.ns, obstacle=mp.pieces[0],
                                                       frame_id=u.frame_id, lifetime=u.lifetime,
                                                       pieces=tuple(mp.pieces), mesh=mp))
                    warnings += [conv.MarkerWarning(w, k) for w in mp.warnings]
                else:
                    text = f"{u.request.named(str(error))}; marker rejected"
                    updates.append(conv.ObstacleUpdate("reject", key=k, ns=u.ns, lifetime=u.lifetime, reason=text))
                    warnings.append(conv.MarkerWarning(text, k, rejected=True))
            self._changes(updates)
            if local is not None and waiting:
                self.mesh_cache.store(waiting[0][1].request.memo_key, local)
            fresh = self._fresh_warnings(updates, warnings)
            left = len(self._pending)
            self._changed.notify_all()
        for u in updates:
            if u.action == "add":
                self.logger.info(f"obstacle {u.obstacle.name!r}: mesh decomposed into {len(u.pieces)} pieces")
        for w in warnings:  # once per marker, as the message's own warnings
            (self.logger.warn if w in fresh else self.logger.debug)(w)
        if updates:
            self.logger.info("the obstacle set is complete" if not left else f"{left} meshes still being decomposed")

    def _fresh_warnings(self, updates: list[conv.ObstacleUpdate],
                        warnings: list[conv.MarkerWarning]) -> list[conv.MarkerWarning]:
        """The warnings to say now: one per marker while it keeps giving warnings (rejected,
        or accepted with a loader's note); a marker that comes in clean again may warn anew."""
        warned_now = {w.key for w in warnings}
        for u in updates:
            if u.key is not None and u.key not in warned_now:
                self._warned_markers.discard(u.key)
        fresh = [w for w in warnings if w.key is None or w.key not in self._warned_markers]
        self._warned_markers.update(k for k in warned_now if k is not None)
        return fresh

    def _expire(self, now: int) -> None:
        """Drop the markers whose ``lifetime`` has run out on the node's clock (as RViz drops
        the marker; a rejected one too). Lock held."""
        gone = [k for k, t in self._expires.items() if t <= now]
        if gone:
            self._changes([conv.ObstacleUpdate("delete", key=k, ns=k[0]) for k in gone])
            for k in gone:
                del self._expires[k]
            self.logger.debug(f"obstacles expired (marker lifetime): "
                              f"{', '.join(conv.marker_name(*k) for k in sorted(gone))}")

    def _retry_transforms(self, mesh_options: Mapping[str, Any]) -> None:
        """Markers rejected only for want of a transform are converted again (the transform
        may have arrived since: tf often comes up after the latched obstacles)."""
        if not self.transformer.available:
            return
        with self._lock:
            waiting = [u for u in self._rejected.values() if u.marker is not None]
        for old in waiting:
            updates, _ = conv.markers_to_updates(MarkerArray(markers=[old.marker]), self.frame, self.mesh_cache,
                                                 mesh_options, self.transformer.lookup, rejections=True, defer=True)
            if not any(u.action in ("add", "pending") for u in updates):
                continue
            with self._lock:
                if self._rejected.get(old.key) is old:  # not replaced or deleted meanwhile
                    self._changes(updates)
            self.logger.info(f"marker {conv.marker_name(*old.key)!r}: its frame "
                             f"{old.marker.header.frame_id!r} can be transformed now; obstacle taken in")

    def wait_for_stamp(self, min_stamp: Time, timeout: float, should_stop: Callable[[], bool]) -> bool:
        """Wait until an obstacles message stamped at or after ``min_stamp`` has been taken
        in (True), at most ``timeout`` seconds (wall time) and while not ``should_stop()``."""
        want = conv.stamp_ns(min_stamp)
        end = time.monotonic() + timeout
        with self._changed:
            while conv.stamp_ns(self._stamp) < want:
                left = end - time.monotonic()
                if left <= 0 or should_stop():
                    return False
                self._changed.wait(min(left, 0.05))
        return True

    def pending(self) -> list[PendingMesh]:
        """The markers whose mesh decomposition runs, by ``ns/id`` (empty: the set is complete)."""
        with self._lock:
            waiting = [(conv.marker_name(*k), u.request) for k, u in sorted(self._pending.items())]
        out = []
        for name, req in waiting:
            view = self.jobs.view(req.job_key)
            if view is None:
                out.append(PendingMesh(name, "starting", 0.0, 0.0, len(req.faces)))
            else:
                s = view.status
                out.append(PendingMesh(name, s.stage, s.fraction, s.elapsed, view.triangles))
        return out

    def wait_until_complete(self, timeout: float | None, should_stop: Callable[[], bool],
                            report: Callable[[list[PendingMesh]], None] | None = None) -> bool:
        """Wait until no mesh decomposition is pending (True), at most ``timeout`` seconds
        (None: as long as they run; each has its own budget) and while not
        ``should_stop()``; ``report`` hears the pending meshes every few tens of ms."""
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            waiting = self.pending()
            if not waiting:
                return True
            if should_stop() or (end is not None and time.monotonic() >= end):
                return False
            if report is not None:
                report(waiting)
            with self._changed:
                if self._pending:
                    self._changed.wait(0.05 if end is None else max(0.0, min(0.05, end - time.monotonic())))

    def obstacles_stamp(self) -> Time:
        """The newest stamp of the obstacles messages taken in (zero: none)."""
        with self._lock:
            return self._stamp

    # ------------------------------------------------------------------ goals and start
    def take_goals(self, msg: PoseArray) -> None:
        """A goals message replaces the goal list, all or nothing: one bad pose (or a frame
        with no transform) refuses the whole message, and the next plan that uses the
        topic's goals fails naming it (rather than planning old goals or a part of the new)."""
        try:
            goals = conv.pose_array_to_goals(msg, self.frame, transform=self.transformer.lookup)
        except InputError as e:
            self.logger.warn(f"{e}; the next plan over the goals topic fails until good goals arrive",
                             throttle_duration_sec=INPUT_WARN_THROTTLE_S)
            with self._lock:
                self._goals, self._goals_error = None, e
            return
        with self._lock:
            self._goals, self._goals_error = goals, None
        self._routine("goals", f"goals: {len(goals)} poses accepted")

    def take_start(self, msg: PoseStamped) -> None:
        """The robot's start (in the node's frame, transformed if need be); a bad one is
        remembered as bad (plans fail naming it until a good one arrives)."""
        try:
            p = conv.pose_stamped_to_point(msg, self.frame, "start", self.transformer.lookup)
        except InputError as e:
            self.logger.warn(f"{e}; start rejected (plans fail until a good start arrives)",
                             throttle_duration_sec=INPUT_WARN_THROTTLE_S)
            with self._lock:
                self._start, self._start_error, self._start_time = None, e, self._now()
            return
        with self._lock:
            self._start, self._start_error, self._start_time = p, None, self._now()
        self._routine("start", f"start: {p.tolist()}")

    def _routine(self, kind: str, text: str) -> None:
        """Log a routine input line: INFO for the first message of ``kind``, DEBUG after
        (a robot publishing its start at 30 Hz must not flood /rosout)."""
        if kind in self._seen:
            self.logger.debug(text)
        else:
            self._seen.add(kind)
            self.logger.info(f"{text} (first {kind} message; later ones are logged at DEBUG)")

    # ------------------------------------------------------------------ plans
    def snapshot(self, params: Params, start_timeout: float, mesh_options: Mapping[str, Any]) -> Snapshot:
        """Copy of the current inputs (planning never sees later changes); a start older
        than ``start_timeout`` s on the node's clock (0: never) is forgotten, and said."""
        self._retry_transforms(mesh_options)
        with self._lock:
            now = self._now()
            self._expire(now)
            notes: list[str] = []
            age = (now - self._start_time) / _NS
            if (start_timeout > 0 and (self._start is not None or self._start_error is not None)
                    and age > start_timeout):
                notes.append(f"the last start arrived {age:.3g} s ago, more than start_timeout "
                             f"({start_timeout:g} s): it is forgotten, the tour has no start")
                self._start, self._start_error = None, None
            entries = [self._obstacles[k] for k in sorted(self._obstacles)]
            return Snapshot(
                obstacles=[p for e in entries for p in e.all_pieces],
                goals=None if self._goals is None else self._goals.copy(), goals_error=self._goals_error,
                start=None if self._start is None else self._start.copy(), start_error=self._start_error,
                params=params, obstacles_stamp=self._stamp,
                rejected=tuple(self._rejected[k].reason for k in sorted(self._rejected)), notes=tuple(notes),
                pending=tuple(conv.marker_name(*k) for k in sorted(self._pending)),
                meshes={e.obstacle.name: e.mesh for e in entries if e.mesh is not None and e.obstacle is not None})

    def summary(self) -> dict[str, Any]:
        """What the store holds now: obstacle names (sorted by key), rejected markers'
        ``ns/id``, pending meshes' ``ns/id``, goal count (None before any goals message), start (None if unknown) and
        the last refusals of goals and start — for logs, tests and tools."""
        with self._lock:
            self._expire(self._now())
            return {
                "obstacles": [self._obstacles[k].obstacle.name for k in sorted(self._obstacles)],
                "rejected": [conv.marker_name(*k) for k in sorted(self._rejected)],
                "pending": [conv.marker_name(*k) for k in sorted(self._pending)],
                "goals": None if self._goals is None else len(self._goals),
                "start": None if self._start is None else self._start.tolist(),
                "goals_error": None if self._goals_error is None else str(self._goals_error),
                "start_error": None if self._start_error is None else str(self._start_error),
                "obstacles_stamp": conv.stamp_ns(self._stamp) / _NS,
            }


def held_goals(snap: Snapshot, topic: str) -> np.ndarray:
    """The snapshot's goals from the topic, or the typed error why none can be planned."""
    if snap.goals_error is not None:
        e = snap.goals_error
        text = f"the last goals message was refused: {e}"
        if isinstance(e, TransformUnavailable):
            raise TransformUnavailable(text, e.frame)
        raise InvalidGoalError(text)
    if snap.goals is None:
        raise NoGoalsError(f"no goals: none in the request and none received yet on {topic} "
                           f"(geometry_msgs/PoseArray)")
    if len(snap.goals) == 0:
        raise NoGoalsError("no goals: the request has none and the last goals message was empty")
    return snap.goals


def held_start(snap: Snapshot) -> np.ndarray | None:
    """The snapshot's start from the topic (None: no start), or the typed error of its refusal."""
    e = snap.start_error
    if e is not None:
        text = f"the last start message was rejected: {e}"
        if isinstance(e, TransformUnavailable):
            raise TransformUnavailable(text, e.frame)
        raise InvalidStartError(text)
    return snap.start

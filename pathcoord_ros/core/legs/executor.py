"""Where legs are planned: in this process, in worker processes on every core, or on a Ray cluster.

A layer around :func:`.legs.plan_legs` that never reaches inside it. The unit of work is a
**batch**: a fixed slice of the requested pairs (sorted, ``i < j``), planned by
``plan_legs`` over the points that slice touches. Batches are cut from the request alone
(:func:`batches`), never from the number of workers; and a leg's answer does not depend
on which legs share its ``plan_legs`` call (each leg draws from its own generator, its
points connect to the graph alone), so it is the same whether one process plans it or a
hundred: the answer does not depend on ``planning.workers`` nor on ``planning.executor``.

- ``planning.workers = 1`` (or a request too small for a pool): the whole request in one
  ``plan_legs`` call in this process (no pool; its progress and deadline checks come
  chunk by chunk).
- ``planning.workers = N > 1`` (0 = the machine's cores): a pool of N worker processes
  (``forkserver``, so that no thread state of a ROS node is forked); the prepared scene,
  the points and the parameters are pickled once and sent once per worker (its
  initializer), then batches go out and :class:`~.pairwise.PairPath` objects come back.
- ``planning.executor = ray``: the same batches go to Ray actors (one per worker; the
  payload is put into Ray's object store once and every actor reads it once).
  ``planning.ray_address`` '' starts a local Ray instance (loopback only, no dashboard)
  or joins the one this process already started; otherwise ``ray.init(address=...)``
  (e.g. ``auto`` or ``ray://head:10001``). Ray is optional (requirements-ray.txt).

The budget and a cancel hold: the caller's ``deadline`` travels to the workers as a wall
clock instant (each checks it inside ``plan_legs``); the parent also watches it, and the
reporter (which may raise :class:`~.errors.PlanCanceled`) is called after every batch
(in this process: every chunk of ``plan_legs``) and at least every :data:`POLL_S` seconds
while waiting. On a cancel, a budget overrun or any error the pool is terminated at once
(no worker keeps running).
"""

from __future__ import annotations

import io
import math
import multiprocessing as mp
import os
import pickle
import queue
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.config import Config
from ..base.errors import ParameterError
from ..base.params import Params
from ..base.progress import Reporter
from ..base.termination import NEVER, Termination
from ..world.geometry import ConvexPolyhedron
from ..world.world import World
from .avoidance import PairPath
from .leg import PreparedScene, plan_legs
from .mga import MGAConfig

__all__ = ["POLL_S", "LegExecutor", "batches", "plan_batch", "resolve_workers"]

POLL_S = 0.2
"""Longest wait of the parent between two looks at the deadline and the reporter [s]."""

POOL_MIN_PAIRS = 512
"""The pool (or the Ray actors) starts at the first request of at least this many legs;
smaller requests before it run in this process: starting two forkserver workers and
sending them the scene with its graph cost 0.5-0.8 s on the 2-core machine of
BENCHMARKS.md, where 132 legs took 1.4 s in this process and 2.1 s on two workers, and
769 legs broke even."""

_WORKER_STATE: tuple[PreparedScene, np.ndarray, Params] | None = None

Pair = tuple[int, int]


@dataclass(frozen=True)
class ExecutorConfig(Config):
    """Where legs are planned: ``workers`` (0 = the machine's cores, 1 = this process),
    ``executor`` ('local' or 'ray') and the Ray cluster's ``ray_address``."""

    SECTION = "planning"
    workers: int = 0
    executor: str = "local"
    ray_address: str = ""


def resolve_workers(params: Params) -> int:
    """``planning.workers``, with 0 meaning the cores this process may run on."""
    w = params.config(ExecutorConfig).workers
    if w > 0:
        return w
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def batch_size(n_pairs: int) -> int:
    """Pairs per batch for a request of ``n_pairs`` sent to workers: small requests in
    small batches (the work spreads over them), large ones in batches of up to 48 (each
    ``plan_legs`` call connects its points to the graph, and its MGA runs the batch's legs
    in lockstep: both pay per call). A function of the request only, never of the workers
    (a leg's answer does not depend on its batch anyway)."""
    return int(min(48, max(6, math.ceil(n_pairs / 8))))


def batches(pairs: Iterable[Pair], size: int | None = None) -> list[list[Pair]]:
    """The requested pairs as ``i < j``, sorted, without repeats, cut into batches."""
    uniq = sorted({(min(int(i), int(j)), max(int(i), int(j))) for i, j in pairs if int(i) != int(j)})
    size = batch_size(len(uniq)) if size is None else int(size)
    return [uniq[k:k + size] for k in range(0, len(uniq), size)]


def plan_batch(prepared: PreparedScene, points: np.ndarray, batch: Sequence[Pair], params: Params,
               stop: Termination = NEVER,
               traces: dict[Pair, list] | None = None, reporter: Reporter | None = None) -> dict[Pair, PairPath]:
    """Plan one batch: ``plan_legs`` over only the points the batch touches (renumbered
    in increasing order), answers keyed and numbered by the original indices; ``reporter``
    hears ``plan_legs``' progress."""
    idx = sorted({x for pr in batch for x in pr})
    loc = {g: k for k, g in enumerate(idx)}
    local = [(loc[i], loc[j]) for i, j in batch]
    ltr = None
    if traces:
        ltr = {(loc[i], loc[j]): traces[(i, j)] for i, j in batch if (i, j) in traces}
    res = plan_legs(prepared, np.asarray(points, float)[idx], local, params, stop=stop, traces=ltr,
                    reporter=reporter)
    out: dict[Pair, PairPath] = {}
    for (i, j), lp in zip(batch, local):
        pp = res[lp]
        pp.i, pp.j = i, j
        out[(i, j)] = pp
    return out


def _rebuild_polyhedron(name: str, arrays: tuple[np.ndarray, ...]) -> ConvexPolyhedron:
    return ConvexPolyhedron(name, *(np.array(a) for a in arrays))


_LOCK_TYPES = (type(threading.Lock()), type(threading.RLock()))


def _rebuild_object(cls: type, state: dict[str, Any], locks: tuple[str, ...]) -> Any:
    obj = cls.__new__(cls)
    obj.__dict__.update(state)
    for name in locks:
        obj.__dict__[name] = threading.Lock()
    return obj


class _Pickler(pickle.Pickler):
    """Pickles what a worker needs and nothing that cannot travel: obstacles by their
    defining arrays (their caches, e.g. the verifier's python-fcl objects, are rebuilt on
    need), objects holding locks with fresh locks, a World without the back reference to
    its derived data (the prepared scene itself carries the World)."""

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, ConvexPolyhedron):
            return _rebuild_polyhedron, (obj.name, (obj.vertices, obj.normals, obj.offsets, obj.edges,
                                                    obj.edge_facets, obj.triangles, obj._poly_ptr,
                                                    obj._poly_idx))
        if isinstance(obj, World | PreparedScene) and hasattr(obj, "__dict__"):
            state = {k: v for k, v in vars(obj).items() if not isinstance(v, _LOCK_TYPES)}
            locks = tuple(k for k, v in vars(obj).items() if isinstance(v, _LOCK_TYPES))
            if isinstance(obj, World):
                state["derived"] = {}
            return _rebuild_object, (type(obj), state, locks)
        return NotImplemented


def payload(prepared: PreparedScene, points: np.ndarray, params: Params) -> bytes:
    """What every worker receives once: the prepared scene, the points and the parameters."""
    buf = io.BytesIO()
    _Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump((prepared, np.asarray(points, float), params))
    return buf.getvalue()


def _to_local_deadline(deadline_wall: float | None) -> float | None:
    """A wall-clock instant as this process's ``time.monotonic()`` value."""
    if deadline_wall is None:
        return None
    return time.monotonic() + (deadline_wall - time.time())


#: Seconds between a pool worker's checks that the process whose pool it serves still runs.
OWNER_POLL_S = 0.5


def _owner_alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (on Linux an exited process that its parent has
    not yet reaped, a zombie, still answers ``kill(pid, 0)``: it counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def _watch_owner(pid: int) -> None:
    """A pool worker's watchdog: the worker ends once the process that started its pool is
    gone. A pool's workers wait for their next task forever, and a forkserver's child holds
    the forkserver's liveness pipe open, so a planner that ended without closing its pool
    (killed, crashed, or ``os._exit`` while a plan still ran) would leave both behind."""
    while _owner_alive(pid):
        time.sleep(OWNER_POLL_S)
    os._exit(0)


def _init_worker(payload: bytes, owner: int | None = None) -> None:
    global _WORKER_STATE
    if owner is not None:
        threading.Thread(target=_watch_owner, args=(owner,), name="pathcoord-owner-watch", daemon=True).start()
    _WORKER_STATE = pickle.loads(payload)


def _run_batch(k: int, batch: list[Pair], deadline_wall: float | None) -> tuple[int, dict[Pair, PairPath]]:
    assert _WORKER_STATE is not None, "worker not initialised"
    prepared, points, params = _WORKER_STATE
    return k, plan_batch(prepared, points, batch, params, Termination.at(_to_local_deadline(deadline_wall)))


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ParameterError(
            "planning.executor is 'ray' but the optional package 'ray' is not installed "
            "(pip install -r requirements-ray.txt), or set planning.executor: local") from None
    return ray


class _RayBackend:
    """Ray actors, one per worker, each holding the payload once."""

    def __init__(self, payload: bytes, workers: int, address: str) -> None:
        """``workers``: actors to start (0 = one per CPU of the cluster)."""
        ray = _import_ray()
        self.ray = ray
        if not ray.is_initialized():
            if address:
                ray.init(address=address, include_dashboard=False, log_to_driver=False,
                         ignore_reinit_error=True)
            else:
                ray.init(num_cpus=workers if workers > 0 else None, include_dashboard=False,
                         log_to_driver=False, _node_ip_address="127.0.0.1", ignore_reinit_error=True)
        cpus = int(ray.cluster_resources().get("CPU", 1) or 1)
        n = workers if workers > 0 else cpus
        ref = ray.put(payload)
        actor = ray.remote(num_cpus=1)(_RayLegWorker)
        self.actors = [actor.remote(ref) for _ in range(n)]

    def run(self, todo: list[tuple[int, list[Pair]]], deadline_wall: float | None,
            on_done: Callable[[int, dict[Pair, PairPath]], None], poll: Callable[[], None]) -> None:
        ray = self.ray
        pending = list(todo)
        inflight: dict[Any, Any] = {}
        free = list(self.actors)
        while pending or inflight:
            while pending and free:
                k, b = pending.pop(0)
                a = free.pop(0)
                inflight[a.plan.remote(k, b, deadline_wall)] = a
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=POLL_S)
            for r in ready:
                free.append(inflight.pop(r))
                k, res = ray.get(r)
                on_done(k, res)
            poll()

    def close(self) -> None:
        for a in self.actors:
            try:
                self.ray.kill(a)
            except Exception:  # noqa: BLE001 - already gone
                pass
        self.actors = []


class _RayLegWorker:
    """The body of a Ray actor (wrapped by ``ray.remote`` at run time)."""

    def __init__(self, payload: bytes) -> None:
        self.state = pickle.loads(payload)

    def plan(self, k: int, batch: list[Pair], deadline_wall: float | None) -> tuple[int, dict[Pair, PairPath]]:
        prepared, points, params = self.state
        return k, plan_batch(prepared, points, batch, params, Termination.at(_to_local_deadline(deadline_wall)))


class _PoolBackend:
    """A ``forkserver`` process pool whose initializer receives the payload once."""

    def __init__(self, payload: bytes, workers: int) -> None:
        ctx = mp.get_context("forkserver")
        try:
            ctx.set_forkserver_preload(["pathcoord_ros.core.legs.executor"])
        except Exception:  # noqa: BLE001 - preload is an optimisation only
            pass
        self.pool = ctx.Pool(processes=workers, initializer=_init_worker, initargs=(payload, os.getpid()))

    def run(self, todo: list[tuple[int, list[Pair]]], deadline_wall: float | None,
            on_done: Callable[[int, dict[Pair, PairPath]], None], poll: Callable[[], None]) -> None:
        done: queue.Queue = queue.Queue()
        for k, b in todo:
            self.pool.apply_async(_run_batch, (k, b, deadline_wall), callback=lambda r: done.put(("ok", r)),
                                  error_callback=lambda e: done.put(("err", e)))
        left = len(todo)
        while left:
            try:
                kind, val = done.get(timeout=POLL_S)
            except queue.Empty:
                poll()
                continue
            if kind == "err":
                raise val
            left -= 1
            on_done(*val)
            poll()

    def close(self) -> None:
        self.pool.terminate()
        self.pool.join()


class LegExecutor:
    """Plans legs of one point set over one prepared scene, on the configured executor.

    ``plan(pairs)`` may be called many times (the lazy tour search asks round by round);
    the pool or the Ray actors start at the first request worth more than one batch and
    live until :meth:`close` (or the end of a ``with`` block). ``reporter`` hears ``legs``
    progress (its ``legs_done`` grows by the legs each batch brings)."""

    def __init__(self, prepared: PreparedScene, points: np.ndarray, params: Params,
                 stop: Termination = NEVER, reporter: Reporter | None = None,
                 traces: dict[Pair, list] | None = None) -> None:
        self.prepared = prepared
        self.points = np.asarray(points, dtype=float).reshape(-1, 3)
        self.params = params
        self.stop = stop
        self.reporter = reporter
        self.traces = traces or None
        self.workers = resolve_workers(params)
        self.kind = params.config(ExecutorConfig).executor
        self._backend: _PoolBackend | _RayBackend | None = None
        if self.kind == "ray":
            _import_ray()  # say at once when it is missing, not at the first large request
        self.planned = 0
        self.batches_run = 0
        self.time_s = 0.0

    # -- context manager
    def __enter__(self) -> LegExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Stop the pool or the actors (at once; nothing keeps running)."""
        if self._backend is not None:
            b, self._backend = self._backend, None
            b.close()

    @property
    def description(self) -> str:
        """What ran: 'in-process', 'processes x N' or 'ray x N'."""
        if self._backend is None:
            return "in-process"
        if isinstance(self._backend, _RayBackend):
            return f"ray x {len(self._backend.actors)}"
        return f"processes x {self.workers}"

    def _payload(self) -> bytes:
        return payload(self.prepared, self.points, self.params)

    def _start(self) -> None:
        if self._backend is not None:
            return
        if self.kind == "ray":
            cfg = self.params.config(ExecutorConfig)
            self._backend = _RayBackend(self._payload(), cfg.workers, cfg.ray_address)
        else:
            self._backend = _PoolBackend(self._payload(), self.workers)

    def _prepare_graph(self, n_req: int) -> None:
        """The scene's nodes for the legs' seeding graphs, built here once (O(edges)), so
        that the workers receive them with the scene (their link memo they fill themselves)."""
        nodes = getattr(self.prepared, "nodes", None)
        if nodes is not None and n_req and self.params.config(MGAConfig).seed_from_vgraph:
            nodes(self.params)

    def _check_deadline(self, what: Pair) -> None:
        self.stop.check(f"while planning the path between points {what[0]} and {what[1]}")

    def plan(self, pairs: Iterable[Pair]) -> dict[Pair, PairPath]:
        """The legs ``pairs`` (keyed ``(i, j)`` with i < j), planned by batches."""
        t0 = time.monotonic()
        bs = batches(pairs)
        out: dict[Pair, PairPath] = {}
        if not bs:
            return out
        rep = self.reporter

        def on_done(k: int, res: dict[Pair, PairPath]) -> None:
            out.update(res)
            self.planned += len(res)
            self.batches_run += 1
            if rep is not None:
                rep("legs", legs_done=rep.legs_done + len(res))

        def poll() -> None:
            self._check_deadline(bs[0][0])
            if rep is not None:
                rep("legs")

        n_req = sum(len(b) for b in bs)
        parallel = ((self.kind == "ray" or self.workers > 1) and len(bs) > 1 and self.traces is None
                    and (self._backend is not None or n_req >= POOL_MIN_PAIRS))
        try:
            self._prepare_graph(n_req)
            if not parallel and self._backend is None:
                # in this process: one plan_legs call for the whole request (it reports and
                # checks the deadline chunk by chunk), the cheapest way; the same legs
                whole = [pr for b in bs for pr in b]
                self._check_deadline(whole[0])
                res = plan_batch(self.prepared, self.points, whole, self.params, self.stop, self.traces,
                                 reporter=rep)
                out.update(res)
                self.planned += len(res)
                self.batches_run += 1
            else:
                self._start()
                assert self._backend is not None
                d = self.stop.deadline
                wall = None if d is None else time.time() + (d - time.monotonic())
                self._backend.run(list(enumerate(bs)), wall, on_done, poll)
        except BaseException:
            self.close()
            raise
        finally:
            self.time_s += time.monotonic() - t0
        return out

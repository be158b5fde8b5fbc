"""The node's mesh decompositions: one worker process per mesh, never the node's own threads.

A mesh marker whose pieces neither cache holds becomes a ``pending`` obstacle
(:class:`~.conversions.MeshRequest`); the input store hands the requests of its pending
markers to :class:`MeshJobs`, which runs one
:class:`~..core.world.decomposition.DecompositionJob` per mesh (two markers of one mesh
share it) from one watcher thread: it starts the jobs, reads their progress, ends the jobs
nobody waits for any more (a marker replaced, deleted or expired: its worker is killed)
and reports each job's end (pieces or the error naming the obstacle and the step).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from ..core.world.decomposition import DecompositionJob, DecompositionStatus
from ..core.world.mesh import MeshPieces
from .conversions import MeshRequest

#: Seconds between two looks of the watcher thread at the running jobs.
WATCH_PERIOD = 0.05

#: ``on_done(job_key, pieces, error)``: a job ended (exactly one of pieces and error is set).
DoneFn = Callable[[str, MeshPieces | None, BaseException | None], None]


@dataclass(frozen=True)
class JobView:
    """What a waiting request is told about one running decomposition."""

    status: DecompositionStatus
    triangles: int


class MeshJobs:
    """The running decompositions of one node, keyed by :attr:`MeshRequest.job_key`.

    :meth:`want` says which requests are wanted now (the store's pending markers); the
    watcher thread (started on demand, ended when no job is left) makes it so, and calls
    ``on_done`` outside its lock. ``job_class`` is the job type (a test may replace it)."""

    def __init__(self, on_done: DoneFn, logger: Any) -> None:
        self.on_done = on_done
        self.logger = logger
        self.job_class: type[DecompositionJob] = DecompositionJob
        self.started = 0  # jobs started (cache hits at start included), for logs and tests
        self._lock = threading.Lock()
        self._wanted: dict[str, MeshRequest] = {}
        self._jobs: dict[str, DecompositionJob] = {}
        self._thread: threading.Thread | None = None
        self._closed = False

    def want(self, requests: Iterable[MeshRequest]) -> None:
        """The decompositions wanted now (one per job key); others are ended."""
        with self._lock:
            self._wanted = {r.job_key: r for r in requests}
            if self._closed or (not self._wanted and not self._jobs):
                return
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._watch, name="pathcoord-decompositions", daemon=True)
                self._thread.start()

    def view(self, job_key: str) -> JobView | None:
        """Where the job of ``job_key`` is (None: not started yet, or ended)."""
        with self._lock:
            job = self._jobs.get(job_key)
            if job is None:
                return None
            return JobView(job.status(), len(job.f))

    def pids(self) -> list[int]:
        """The process ids of the running workers (for tests and tools)."""
        with self._lock:
            return [p for p in (j.pid for j in self._jobs.values()) if p is not None]

    def close(self) -> None:
        """End every job and the watcher (the node is destroyed)."""
        with self._lock:
            self._closed, self._wanted = True, {}
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=10.0)
        self._sync()

    def _watch(self) -> None:
        while True:
            ended = self._sync()
            for key, pieces, error in ended:
                try:
                    self.on_done(key, pieces, error)
                except Exception as e:  # noqa: BLE001 - the watcher must live on for the other jobs
                    self.logger.error(f"handling the end of a mesh decomposition failed: {type(e).__name__}: {e}")
            with self._lock:
                if self._closed or (not self._jobs and not self._wanted):
                    self._thread = None
                    return
            threading.Event().wait(WATCH_PERIOD)

    def _sync(self) -> list[tuple[str, MeshPieces | None, BaseException | None]]:
        """Start the wanted jobs, end the unwanted ones, collect the ended ones."""
        with self._lock:
            wanted = dict(self._wanted)
            for key in [k for k in self._jobs if k not in wanted]:
                self._jobs.pop(key).cancel()
            new = [r for k, r in wanted.items() if k not in self._jobs]
        ended: list[tuple[str, MeshPieces | None, BaseException | None]] = []
        for r in new:  # outside the lock: a start hashes the mesh and spawns the worker
            job = r.job(self.job_class)
            try:
                job.start()
            except Exception as e:  # noqa: BLE001 - bad input: the marker is rejected, naming it
                with self._lock:
                    self._wanted.pop(r.job_key, None)
                ended.append((r.job_key, None, e))
                continue
            with self._lock:
                if r.job_key in self._wanted and not self._closed:
                    self._jobs[r.job_key] = job
                    self.started += 1
                    continue
            job.cancel()  # no longer wanted while it started
        with self._lock:
            for key, job in list(self._jobs.items()):
                try:
                    if not job.done():
                        continue
                    got: tuple[MeshPieces | None, BaseException | None] = (job.result(timeout=0), None)
                except Exception as e:  # noqa: BLE001 - the job's error (or a broken answer), handed on
                    job.cancel()
                    got = (None, e)
                del self._jobs[key]
                self._wanted.pop(key, None)
                ended.append((key, *got))
        return ended

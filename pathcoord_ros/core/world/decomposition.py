"""A mesh decomposition that nobody waits for: in a worker process, with progress and a budget.

Decomposing a big non-convex mesh takes seconds to minutes (notch cutting, CoACD), once
per mesh (then the disk cache answers in milliseconds). A caller that must stay
responsive meanwhile (the ROS node answering ``compute_tour`` with feedback, taking
cancels and other requests) starts a :class:`DecompositionJob` and polls it:

```python
job = DecompositionJob(vertices, faces, name, mode="auto", cache_dir=None, budget=300.0)
job.start()              # a cache hit is done at once, without a process
while not job.done():    # never blocks: reads the worker's progress messages
    s = job.status()     # DecompositionStatus(stage, fraction, elapsed, done)
    ...                  # feedback: f"decomposing mesh {name!r}: {s.stage}"
pieces = job.result()    # MeshPieces, or raises the worker's ShapeError (naming the obstacle)
job.cancel()             # ends the worker (a replaced or removed marker)
```

The worker is a spawned process (not forked: the node runs threads), so it shares
nothing with the caller and the caller's threads are never held by the decomposition's
native code (manifold3d, CoACD). The budget is enforced twice: the worker checks it
between steps (:func:`.mesh.decompose`), and the caller's side ends the worker when it
has run ``budget`` seconds (one CoACD call cannot be cut short from inside), raising the
same ShapeError naming the obstacle and the step it was in. The worker writes the disk
cache as the in-process decomposition does, so the next request, or a restarted node,
finds the pieces there.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.errors import PathcoordError, PlanCanceled, ShapeError
from .geometry import DEFAULT_MAX_FACETS
from .mesh import MeshPieces, budget_message, cached_pieces, decompose

#: Seconds the caller's side allows beyond the budget for the worker to report its own
#: (cleaner) budget error before it is ended.
GRACE = 2.0


@dataclass(frozen=True)
class DecompositionStatus:
    """Where a job is: ``stage`` (what the worker does, e.g. ``"component 2 of 5"``),
    ``fraction`` (0..1, rough), ``elapsed`` seconds since start, ``done``."""

    stage: str
    fraction: float
    elapsed: float
    done: bool


def _worker(conn: Any, v: np.ndarray, f: np.ndarray, name: str, mode: str, cache_dir: str | None,
            max_facets: int | None, budget: float | None) -> None:
    """The worker process: decompose, sending ("progress", stage, fraction) messages and
    one ("done", pieces) or ("error", exception)."""
    def progress(stage: str, fraction: float) -> None:
        conn.send(("progress", stage, fraction))

    try:
        mp_ = decompose(v, f, name, mode=mode, cache_dir=cache_dir, max_facets=max_facets, budget=budget,
                        progress=progress)
        conn.send(("done", mp_))
    except PathcoordError as e:
        conn.send(("error", e))
    except Exception as e:  # noqa: BLE001 - anything else: reported, named, never lost
        conn.send(("error", ShapeError(f"obstacle {name!r}: mesh decomposition failed ({type(e).__name__}: {e})")))
    finally:
        conn.close()


class DecompositionJob:
    """:func:`.mesh.decompose` of one mesh in a worker process (see the module docstring).

    Thread-safe for one poller at a time (the node polls from one watcher thread);
    ``budget`` [s] None or 0: none. :attr:`worker` is the process's target (a module-level
    function with :func:`_worker`'s arguments; a test may hold it back)."""

    worker = staticmethod(_worker)

    def __init__(self, vertices: Any, faces: Any, name: str, mode: str = "auto", cache_dir: str | None = None,
                 budget: float | None = None, max_facets: int | None = DEFAULT_MAX_FACETS) -> None:
        self.name = name
        self.v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
        self.f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
        self.mode, self.cache_dir, self.max_facets = mode, cache_dir, max_facets
        self.budget = float(budget) if budget else None
        self._proc: Any = None
        self._conn: Any = None
        self._t0 = 0.0
        self._stage, self._fraction = "not started", 0.0
        self._result: MeshPieces | None = None
        self._error: BaseException | None = None

    def start(self) -> DecompositionJob:
        """Look in the disk cache (done at once on a hit), else start the worker. Bad
        input (an unknown mode, an empty mesh) raises here."""
        self._t0 = time.monotonic()
        hit = cached_pieces(self.v, self.f, self.name, self.mode, self.cache_dir, self.max_facets)
        if hit is not None:
            self._result, self._stage, self._fraction = hit, "cached", 1.0
            return self
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=self.worker, args=(child, self.v, self.f, self.name, self.mode,
                                                       self.cache_dir, self.max_facets, self.budget),
                                 name=f"decompose {self.name}", daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent
        self._stage = "starting the worker"
        return self

    def _finish(self, result: MeshPieces | None = None, error: BaseException | None = None) -> None:
        self._result, self._error = result, error
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._proc is not None:
            if self._proc.is_alive():
                self._proc.terminate()
            self._proc.join(timeout=5.0)
            self._proc = None

    def _read(self, timeout: float = 0.0) -> None:
        """Take the worker's messages (waiting at most ``timeout`` for the first), and end
        it when it is past its budget or gone without an answer."""
        if self._conn is None:
            return
        wait = timeout
        try:
            while self._conn is not None and self._conn.poll(wait):
                wait = 0.0
                kind, *rest = self._conn.recv()
                if kind == "progress":
                    self._stage, self._fraction = rest[0], rest[1]
                elif kind == "done":
                    self._stage, self._fraction = "done", 1.0
                    self._finish(result=rest[0])
                else:
                    self._finish(error=rest[0])
        except (EOFError, OSError):
            self._finish(error=ShapeError(f"obstacle {self.name!r}: the mesh decomposition's worker ended "
                                          f"without an answer while {self._stage}"))
            return
        if self._conn is not None and self.budget is not None and self.elapsed() > self.budget + GRACE:
            self._finish(error=ShapeError(budget_message(self.name, self.budget, self._stage)))

    @property
    def pid(self) -> int | None:
        """The worker's process id while it runs (None: a cache hit, or ended)."""
        return None if self._proc is None else self._proc.pid

    def elapsed(self) -> float:
        """Seconds since :meth:`start`."""
        return time.monotonic() - self._t0 if self._t0 else 0.0

    def done(self) -> bool:
        """Whether the job has ended (pieces or an error); never blocks."""
        self._read()
        return self._result is not None or self._error is not None

    def status(self) -> DecompositionStatus:
        """What the worker reported last (never blocks)."""
        d = self.done()
        return DecompositionStatus(self._stage, float(self._fraction), self.elapsed(), d)

    def result(self, timeout: float | None = None) -> MeshPieces:
        """The pieces, waiting at most ``timeout`` seconds (None: until done); raises the
        decomposition's error (a ShapeError naming the obstacle), or TimeoutError."""
        if self._t0 == 0.0:
            self.start()
        end = None if timeout is None else time.monotonic() + timeout
        while not self.done():
            left = 0.2 if end is None else min(0.2, end - time.monotonic())
            if left <= 0:
                raise TimeoutError(f"mesh decomposition of obstacle {self.name!r} still running ({self._stage})")
            self._read(timeout=left)
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return self._result

    def cancel(self) -> None:
        """End the worker; :meth:`result` then raises PlanCanceled."""
        if self._result is None and self._error is None:
            self._finish(error=PlanCanceled(f"obstacle {self.name!r}: mesh decomposition canceled"))

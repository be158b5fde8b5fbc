"""A mesh decomposition job that waits at a gate the test opens: the real worker
(:func:`pathcoord_ros.core.world.decomposition._worker`, the real decomposition) in its own
process, held back at its start until the gate file exists. The node tests use it to know
that a decomposition is still running while they look, without timing assumptions.

The spawned worker imports this module (spawn: the test's ``sys.path`` is handed on), and
finds the gate in the environment variable :data:`GATE_ENV`, set before the job starts."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from pathcoord_ros.core.world.decomposition import DecompositionJob, _worker

GATE_ENV = "PATHCOORD_TEST_DECOMPOSITION_GATE"
#: The stage the held-back worker reports.
HELD = "held back by the test"
#: Seconds a worker waits at a gate that is never opened (a failed test) before it goes on.
MAX_HOLD_S = 300.0


def gated_worker(conn: Any, *args: Any) -> None:
    """Report :data:`HELD`, wait for the gate file, then decompose as the real worker does."""
    gate = Path(os.environ[GATE_ENV])
    conn.send(("progress", HELD, 0.0))
    end = time.monotonic() + MAX_HOLD_S
    while not gate.exists() and time.monotonic() < end:
        time.sleep(0.02)
    _worker(conn, *args)


class GatedJob(DecompositionJob):
    """A :class:`DecompositionJob` whose worker waits at the gate (see the module docstring)."""

    worker = staticmethod(gated_worker)


class Gate:
    """The gate of the jobs a test's node starts: ``install(node, monkeypatch)`` makes the
    node's jobs gated; :meth:`open` lets them run."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / "gate"

    def install(self, node: Any, monkeypatch: Any) -> Gate:
        monkeypatch.setenv(GATE_ENV, str(self.path))
        node.store.jobs.job_class = GatedJob
        return self

    def open(self) -> None:
        self.path.touch()

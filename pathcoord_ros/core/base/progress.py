"""Progress of one plan, reported to a caller while it runs (and the way to cancel it).

The planner calls ``progress(Progress(...))`` at every stage boundary and, while legs are
planned, after every chunk of legs (at least every few hundred milliseconds on real
scenes). A caller that wants to stop the plan raises :class:`~.errors.PlanCanceled` from
the callback: the plan unwinds at once, returns nothing and leaves no state behind. This
is what the node's ``compute_tour`` action uses for its feedback and its cancel.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Progress:
    """One progress event.

    ``stage``: ``configuration_space``, ``legs``, ``tsp``, ``verify`` or ``done``;
    ``legs_done`` / ``legs_total``: legs planned so far / legs the plan needs (as far as
    known: a lazy search may raise the total); ``best_length``: the best tour's length
    so far, None until a tour exists; ``elapsed``: seconds since the plan began.
    """

    stage: str
    legs_done: int = 0
    legs_total: int = 0
    best_length: float | None = None
    elapsed: float = 0.0


ProgressFn = Callable[[Progress], None]


class Reporter:
    """Sends :class:`Progress` events to an optional callback, stamping the elapsed time.

    The one object the stages share, so that none of them needs to know whether anybody
    listens: ``Reporter(None)`` costs a function call per event and nothing else."""

    def __init__(self, callback: ProgressFn | None, t_begin: float | None = None) -> None:
        self.callback = callback
        self.t_begin = time.monotonic() if t_begin is None else t_begin
        self.legs_done = 0
        self.legs_total = 0
        self.best_length: float | None = None

    def __call__(self, stage: str, *, legs_done: int | None = None, legs_total: int | None = None,
                 best_length: float | None = None) -> None:
        """Record what changed and tell the callback (which may raise PlanCanceled)."""
        if legs_done is not None:
            self.legs_done = int(legs_done)
        if legs_total is not None:
            self.legs_total = int(legs_total)
        if best_length is not None:
            self.best_length = float(best_length)
        if self.callback is not None:
            self.callback(Progress(stage, self.legs_done, self.legs_total, self.best_length,
                                   time.monotonic() - self.t_begin))

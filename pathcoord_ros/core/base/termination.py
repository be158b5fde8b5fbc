"""When a plan must stop: the one termination condition the core's loops check.

Like OMPL's ``PlannerTerminationCondition``: a plan gets one :class:`Termination` and every
loop that can run long (building the seeding graph, the MGA's generations, the local
search, the Hopfield network's steps, waiting for worker processes) asks it
:meth:`~Termination.should_stop` or :meth:`~Termination.check` between pieces of work.
It stops for a deadline (the time budget), for a cancel (a ROS action's cancel, a client
gone, a preempting goal), or for whichever comes first when conditions are combined with
``|``::

    stop = Termination.after(budget) | cancel      # cancel = Termination.cancellable()
    plan(scene, params, stop=stop)                 # another thread: cancel.cancel()

Failing stages raise :class:`~.errors.BudgetExceeded` (the deadline) or
:class:`~.errors.PlanCanceled` (a cancel) from :meth:`~Termination.check`; anytime stages
(the TSP search) keep their best answer and return when :meth:`~Termination.should_stop`.

Limits, said once: the condition is polled, not delivered. A compiled kernel (numba) runs
to the end of its call before the next check, so every long kernel is called in pieces
sized to a fraction of a second (vgraph link tests ~50 ms, local-search rounds, one
Hopfield step); worker processes get the deadline (as a wall-clock instant), not the
cancel, and the parent process stops waiting for them and terminates the pool when the
condition holds.
"""

from __future__ import annotations

import math
import threading
import time

from .errors import BudgetExceeded, PlanCanceled


class Termination:
    """A deadline (``time.monotonic()`` instant) and/or cancel flags; stops at the first.

    Immutable but for its flags: :meth:`cancel` sets this condition's flags (so a combined
    condition cancels every cancellable part). ``Termination()`` never stops."""

    __slots__ = ("_deadline", "_flags")

    def __init__(self, deadline: float | None = None, flags: tuple[threading.Event, ...] = ()) -> None:
        if deadline is not None and not math.isfinite(deadline) and deadline != math.inf:
            raise ValueError(f"a deadline must be a time.monotonic() value or None, got {deadline!r}")
        self._deadline = None if deadline is None or deadline == math.inf else float(deadline)
        self._flags = tuple(flags)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def never(cls) -> Termination:
        """A condition that never holds."""
        return NEVER

    @classmethod
    def at(cls, deadline: float | None) -> Termination:
        """Stops at the ``time.monotonic()`` instant ``deadline`` (None: never)."""
        return cls(deadline)

    @classmethod
    def after(cls, seconds: float | None) -> Termination:
        """Stops ``seconds`` from now (None or 0: never; the time budget's convention)."""
        if seconds is None or seconds <= 0 or seconds == math.inf:
            return NEVER
        return cls(time.monotonic() + float(seconds))

    @classmethod
    def cancellable(cls) -> Termination:
        """A condition that holds once :meth:`cancel` has been called (from any thread)."""
        return cls(None, (threading.Event(),))

    def __or__(self, other: Termination) -> Termination:
        """Stops when either stops."""
        ds = [d for d in (self._deadline, other._deadline) if d is not None]
        flags = self._flags + tuple(f for f in other._flags if f not in self._flags)
        return Termination(min(ds) if ds else None, flags)

    # ------------------------------------------------------------------ queries
    @property
    def deadline(self) -> float | None:
        """The earliest deadline (a ``time.monotonic()`` value), None without one: what a
        worker process or a compiled loop that takes a number is given."""
        return self._deadline

    @property
    def canceled(self) -> bool:
        """Whether a cancel flag is set."""
        return any(f.is_set() for f in self._flags)

    @property
    def expired(self) -> bool:
        """Whether the deadline has passed."""
        return self._deadline is not None and time.monotonic() > self._deadline

    def should_stop(self) -> bool:
        """Whether the work must stop now (canceled, or past the deadline)."""
        return self.canceled or self.expired

    def remaining(self) -> float:
        """Seconds to the deadline (inf without one; 0 once it passed or canceled)."""
        if self.canceled:
            return 0.0
        if self._deadline is None:
            return math.inf
        return max(0.0, self._deadline - time.monotonic())

    def check(self, what: str) -> None:
        """Raise :class:`~.errors.PlanCanceled` if canceled, :class:`~.errors.BudgetExceeded`
        if past the deadline; ``what`` says where (``"while building the seeding graph"``)."""
        if self.canceled:
            raise PlanCanceled(f"canceled {what}")
        if self.expired:
            raise BudgetExceeded(f"time budget exceeded {what}")

    def cancel(self) -> None:
        """Make this condition (and every condition combined from it) hold."""
        if not self._flags:
            raise ValueError("this termination condition cannot be canceled (make it with Termination.cancellable())")
        for f in self._flags:
            f.set()

    def __repr__(self) -> str:
        parts = []
        if self._deadline is not None:
            parts.append(f"in {self._deadline - time.monotonic():.3f} s")
        if self._flags:
            parts.append("canceled" if self.canceled else "cancellable")
        return f"Termination({', '.join(parts) or 'never'})"


def incomplete(stop: Termination, what: str) -> None:
    """Raise for work that ``stop`` cut short (a graph built only in part): what
    :meth:`Termination.check` raises, or :class:`~.errors.BudgetExceeded` when the
    condition no longer says why (it always does: a deadline stays passed, a flag set)."""
    stop.check(what)
    raise BudgetExceeded(f"time budget exceeded {what}")


#: The condition that never holds (the default of every function that takes one).
NEVER = Termination()

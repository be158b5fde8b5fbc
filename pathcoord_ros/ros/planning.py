"""Running one plan for the node: its stop, its worker thread, one plan at a time.

- :class:`PlanStop` is why and whether a plan must stop: canceled (by its caller, a
  preempting goal, a client that is gone, deactivation, shutdown) or past its budget. It
  holds the core's one stop condition (:class:`~..core.base.termination.Termination`, a
  deadline combined with a cancel), which the core's loops check, so a plan stops by
  itself within a fraction of a second; the node's cancel is ``cancel.cancel()``.
- :func:`run_plan` runs the plan in a daemon thread and waits for it. The one forced stop
  of the node lives here, as a safety net for a stage that does not check in time: past
  ``budget + budget_grace`` (or :data:`CANCEL_GRACE` after a cancel) an exception is
  raised *asynchronously* in the planning thread (CPython's PyThreadState_SetAsyncExc).
  Its limits: it lands only between two Python bytecodes, so never inside a compiled
  (numba) kernel, a numpy call or fcl; it fires when that call returns. The answer goes
  out anyway once the thread has ended.
- :class:`PlanSlot`: one tour plan at a time across ``plan_tour`` and ``compute_tour``;
  a preempting goal cancels the running plan and takes the slot when it is free.
"""

from __future__ import annotations

import ctypes
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from ..core.base.errors import BudgetExceeded, PlanCanceled, PlanningError
from ..core.base.termination import Termination
from . import tour_answer as answer
from .tour_answer import NodeStopped

T = TypeVar("T")

#: Seconds a canceled plan gets to stop by itself before it is stopped by force.
CANCEL_GRACE = 0.15
#: Seconds between two polls of the waiting thread (the action's feedback is sent there).
POLL_PERIOD = 0.02


class HardStop(BudgetExceeded):
    """Raised asynchronously in a planning thread that overran its budget + grace."""


class ForcedCancel(PlanCanceled):
    """Raised asynchronously in a planning thread that did not stop by itself after a cancel."""


class PlanStop:
    """The stop of one plan: :attr:`termination`, the core's condition (the deadline, a
    ``time.monotonic()`` instant or None, combined with a cancel that any thread may set),
    and why it was canceled (the reason and the answer's code)."""

    def __init__(self, deadline: float | None = None) -> None:
        self._cancel = Termination.cancellable()
        self.reason = ""
        self.code = answer.CANCELED
        self.deadline = deadline

    @property
    def deadline(self) -> float | None:
        """The plan's deadline (``time.monotonic()``; None: none)."""
        return self.termination.deadline

    @deadline.setter
    def deadline(self, value: float | None) -> None:
        self.termination = Termination.at(value) | self._cancel

    def cancel(self, reason: str, code: int = answer.CANCELED) -> None:
        """Stop the plan at its next check; the first reason given is kept."""
        if not self._cancel.canceled:
            self.reason, self.code = reason, code
            self._cancel.cancel()

    @property
    def canceled(self) -> bool:
        """True once :meth:`cancel` was called."""
        return self._cancel.canceled

    def should_stop(self) -> bool:
        """Canceled, or past the deadline."""
        return self.termination.should_stop()

    def error(self) -> Exception:
        """The exception a canceled plan ends with (its code: CANCELED, NOT_ACTIVE, SHUTTING_DOWN)."""
        if self.code == answer.CANCELED:
            return PlanCanceled(self.reason)
        return NodeStopped(self.reason, self.code)


def _async_raise(thread_id: int, exc_type: type[BaseException]) -> bool:
    """Raise ``exc_type`` in the thread ``thread_id`` at its next Python bytecode (CPython's
    PyThreadState_SetAsyncExc; never inside a compiled kernel); False if no such thread."""
    n = ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc_type))
    if n > 1:  # pragma: no cover - cannot happen with a valid id; undo as documented
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), None)
        return False
    return n == 1


class _Worker:
    """One daemon thread running ``fn``; forced stops land only while ``fn`` runs."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.box: dict[str, Any] = {}
        self.done = threading.Event()
        self._guard = threading.Lock()
        self._in_fn = True
        self.thread = threading.Thread(target=self._work, args=(fn,), name="pathcoord-plan", daemon=True)
        self.thread.start()

    def _work(self, fn: Callable[[], Any]) -> None:
        try:
            try:
                self.box["value"] = fn()
            except BaseException as e:  # noqa: BLE001 - handed to the caller
                self.box["error"] = e
            finally:
                with self._guard:
                    self._in_fn = False
        except BaseException as e:  # noqa: BLE001 - a forced stop that landed just after fn
            self.box.setdefault("error", e)
        finally:
            self.done.set()

    def force(self, exc_type: type[BaseException]) -> bool:
        """Raise ``exc_type`` in the thread if ``fn`` still runs (see the module docstring)."""
        with self._guard:
            return self._in_fn and self.thread.ident is not None and _async_raise(self.thread.ident, exc_type)


def run_plan(fn: Callable[[], T], stop: PlanStop, hard_deadline: float | None = None,
             on_poll: Callable[[], None] | None = None, logger: Any = None) -> T:
    """Run ``fn`` in a daemon thread and wait for it (``on_poll`` runs here every
    :data:`POLL_PERIOD` s: the action's feedback, its cancel and client checks).

    Once ``stop`` is canceled, ``fn`` has :data:`CANCEL_GRACE` s to stop by itself, then it
    is stopped by force; past ``hard_deadline`` too (then :class:`HardStop`). A canceled
    plan raises ``stop.error()`` even if it finished (it publishes nothing)."""
    w = _Worker(fn)
    forced_at = cancel_at = cancel_forced_at = None
    while not w.done.wait(POLL_PERIOD) and w.thread.is_alive():
        if on_poll is not None:
            on_poll()
        now = time.monotonic()
        if stop.canceled:
            cancel_at = now if cancel_at is None else cancel_at
            if now > cancel_at + CANCEL_GRACE and (cancel_forced_at is None or now > cancel_forced_at + 0.1):
                w.force(ForcedCancel)
                cancel_forced_at = now
        if hard_deadline is not None and now > hard_deadline and (forced_at is None or now > forced_at + 0.5):
            if w.force(HardStop):
                if forced_at is None and logger is not None:
                    logger.warn("planning overran its time budget + budget_grace; stopping it by force")
                forced_at = now
    if on_poll is not None:
        on_poll()
    if stop.canceled:
        raise stop.error()
    if forced_at is not None:
        raise HardStop(f"stopped by force {time.monotonic() - hard_deadline:.2f} s after budget + grace"
                       if hard_deadline is not None else "stopped by force")
    if "error" in w.box:
        raise w.box["error"]
    if "value" not in w.box:
        raise PlanningError("the planning thread ended without an answer")
    return w.box["value"]


class PlanSlot:
    """One tour plan at a time: the running plan's :class:`PlanStop`, if any."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.current: PlanStop | None = None

    @property
    def busy(self) -> bool:
        """True while a tour plan holds the slot."""
        return self.current is not None

    def try_take(self, stop: PlanStop) -> bool:
        """Take the slot for ``stop`` if it is free."""
        with self._cond:
            if self.current is not None:
                return False
            self.current = stop
            return True

    def take_preempting(self, stop: PlanStop, reason: str, timeout: float) -> bool:
        """Cancel the running plan (with ``reason``) and take the slot once it is free (at
        most ``timeout`` s; False then). A later preemptor cancels this one in turn."""
        end = time.monotonic() + timeout
        with self._cond:
            while self.current is not None:
                self.current.cancel(reason)
                left = end - time.monotonic()
                if left <= 0 or stop.canceled:
                    return False
                self._cond.wait(min(left, 0.05))
            self.current = stop
            return True

    def release(self, stop: PlanStop) -> None:
        """Give the slot back (only its holder does anything)."""
        with self._cond:
            if self.current is stop:
                self.current = None
                self._cond.notify_all()

    def cancel_current(self, reason: str, code: int) -> None:
        """Cancel the running plan, if any (deactivation, shutdown)."""
        with self._cond:
            if self.current is not None:
                self.current.cancel(reason, code)

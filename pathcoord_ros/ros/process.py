"""The node as a process: spin until SIGINT/SIGTERM, then shut down in order, and exit.

Shutdown, in order (docs/NODE.md, "shutdown"):

1. the signal sets an event (rclpy's own handler would shut the context down at once,
   under any running callback, so that its caller never gets an answer);
2. the running plans are canceled (they stop at their next check) and answered
   SHUTTING_DOWN, and the executor spins until every started callback has sent its answer;
3. the executor, the node and the context are shut down (rclpy flushes its log files);
4. one line says how long each step took, stdio is flushed, and the process ends with
   ``os._exit``: the interpreter's own teardown, with the compiled (numba/llvmlite)
   kernels and their caches loaded, took 3-4 s (measured in bench/node_latency.py) and
   does nothing a finished node needs (every thread left is a daemon; files are closed).
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ..core.base.errors import ParameterError
from .heap import limit_arenas

#: Executor threads: a tour plan, the immediate refusal of a second one (or a preempting
#: goal), the action's cancel and result requests, plan_path, obstacles, goals and start.
EXECUTOR_THREADS = 6
#: Seconds the shutdown waits for running callbacks to send their answers.
DRAIN_TIMEOUT_S = 10.0


class StopSignal:
    """SIGINT and SIGTERM set :attr:`event` (and note which signal and when)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        self.at: float | None = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.at is None:
            self.signum, self.at = signum, time.monotonic()
        self.event.set()

    def install(self) -> StopSignal:
        """Install the handlers (after ``rclpy.init(..., signal_handler_options=NO)``)."""
        signal.signal(signal.SIGINT, self._handler)
        signal.signal(signal.SIGTERM, self._handler)
        return self


def _callbacks_running(executor: MultiThreadedExecutor) -> bool:
    """True while a callback the executor started has not finished (its answer sent).
    rclpy 7.1's ``Executor.shutdown()`` does not wait for them; its MultiThreadedExecutor
    keeps them in ``_futures``."""
    return any(not f.done() for f in list(getattr(executor, "_futures", ())))


def spin_until_stopped(node: Any, executor: MultiThreadedExecutor, stop: threading.Event,
                       drain_timeout: float = DRAIN_TIMEOUT_S) -> None:
    """Spin until ``stop`` is set (or the context ends), then cancel the running plans
    (:meth:`~.node.PathCoordinator.request_stop`: each answers SHUTTING_DOWN) and keep
    spinning until every started callback has sent its answer (at most ``drain_timeout`` s)."""
    while not stop.is_set() and executor.context.ok():
        executor.spin_once(timeout_sec=0.05)  # a signal is seen when the wait returns
    node.get_logger().info("shutting down: running plans are canceled and answered")
    node.request_stop("the node is shutting down; the plan was aborted")
    end = time.monotonic() + drain_timeout
    while (executor.context.ok() and time.monotonic() < end
           and (node.is_planning() or _callbacks_running(executor))):
        executor.spin_once(timeout_sec=0.02)


def _flush_and_exit(status: int) -> None:
    """Flush Python's and C's stdio (rcutils writes the console log with C stdio) and end
    the process without the interpreter's teardown."""
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
    os._exit(status)


def run_node(make_node: Callable[[], Any], args: list[str] | None = None, exit_process: bool = True) -> int:
    """Init, node, MultiThreadedExecutor, spin until Ctrl-C/SIGTERM, the ordered shutdown
    of the module docstring; the exit status (2: bad start-up parameter). With
    ``exit_process`` the process ends here (``os._exit`` after the flush). Shared by the
    plain and the lifecycle node's console scripts."""
    name = "path_coordinator"
    # `kill -USR1 <pid>` writes every thread's Python stack to stderr: what a node that
    # does not answer, or does not end, is doing
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    limit_arenas(1)  # before rclpy's and DDS's threads: one malloc arena (ros/heap.py)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    sig = StopSignal()
    node: Any = None
    executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
    status = 0
    steps: dict[str, float] = {}
    try:
        node = make_node()  # Ctrl-C while it starts (the kernels load): KeyboardInterrupt, at once
        sig.install()  # from now on a signal shuts the node down in order
        name = node.get_name()
        executor.add_node(node)
        spin_until_stopped(node, executor, sig.event)
        steps["answers"] = time.monotonic()
    except ParameterError as e:
        print(f"{name}: bad parameter: {e}", file=sys.stderr, flush=True)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        steps["node"] = time.monotonic()
        rclpy.try_shutdown()
        steps["context"] = time.monotonic()
    if sig.at is not None:
        t, parts = sig.at, []
        for step, at in steps.items():
            parts.append(f"{step} {1e3 * (at - t):.0f} ms")
            t = at
        print(f"[{name}] shutdown after {signal.Signals(sig.signum).name}: {', '.join(parts)}; "
              f"{1e3 * (time.monotonic() - sig.at):.0f} ms in all; exiting", file=sys.stderr, flush=True)
    if exit_process:
        _flush_and_exit(status)
    return status

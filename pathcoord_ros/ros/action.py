"""The action servers of the node, ``compute_tour`` (the ``plan_tour`` plan) and
``compute_fleet_tour`` (a fleet's plan), with Nav2's action semantics:

- **At goal time** a goal is rejected (``accepted = false``) while the node is not active
  (lifecycle) or shutting down, and while another tour plan runs, unless the parameter
  ``preempt`` is true: then it is accepted and replaces the running plan, which ends
  CANCELED ("preempted").
- **Feedback** at every stage at once, and every :data:`FEEDBACK_PERIOD` s within one;
  while a mesh of the obstacle set is being decomposed the goal waits for it (its plan's
  budget starts when the set is complete), with ``stage`` ``decomposing obstacle 'ns/id':
  <step> (<percent> %)``.
- **Cancel** stops the plan within :data:`~.planning.CANCEL_GRACE` s after the request is
  seen (nothing is published, the node stays ready).
- **A client that is gone**: the goal's client is one of the subscribers of the action's
  feedback topic when the goal is accepted; once none of those is left, nobody can read
  the result and the plan is canceled (rclpy gives a goal no sender, so this is what the
  server can tell; with several clients it acts when all that were there have gone).
- **Finished goals** are kept for :data:`RESULT_TIMEOUT_S` s for their result (rclpy's
  default keeps them 900 s).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from pathcoord_interfaces.action import ComputeTour

from ..core.base.progress import Progress
from . import tour_answer as answer
from .planning import PlanStop
from .tour_requests import ALREADY_RUNNING, TourRequests

#: Seconds between two feedbacks within a stage (a new stage is sent at once).
FEEDBACK_PERIOD = 0.25
#: Seconds a finished goal's result stays available (rclpy's default: 900).
RESULT_TIMEOUT_S = 15
#: Seconds between two checks whether a goal's client is still there.
CLIENT_CHECK_PERIOD = 0.5


class FeedbackThrottle:
    """Progress events from the planning thread, sent as the action's feedback (ComputeTour's
    fields, which ComputeFleetTour shares) from the waiting thread: a new stage at once;
    within a stage, the latest counts (or, when none came, the same ones with a later
    ``elapsed``) every :data:`FEEDBACK_PERIOD` s."""

    def __init__(self, goal_handle: Any, feedback_type: Any = ComputeTour.Feedback) -> None:
        self.goal_handle = goal_handle
        self.feedback_type = feedback_type
        self.events: deque[Progress] = deque()  # filled by the planning thread
        self.t0 = time.monotonic()
        self._latest: Progress | None = None
        self._sent: Progress | None = None
        self._sent_at = 0.0

    def _send(self, ev: Progress, now: float) -> None:
        self.goal_handle.publish_feedback(self.feedback_type(
            stage=ev.stage, legs_done=max(0, ev.legs_done), legs_total=max(0, ev.legs_total),
            best_length=float(ev.best_length or 0.0), elapsed=now - self.t0))
        self._sent, self._sent_at = ev, now

    def flush(self) -> None:
        """Send what is due (call every few tens of ms while the plan runs)."""
        now = time.monotonic()
        while self.events:
            ev = self.events.popleft()
            if self._sent is None or ev.stage != self._sent.stage:
                self._send(ev, now)
            self._latest = ev
        ev = self._latest
        if ev is not None and (ev is not self._sent or ev.stage != "done") and now - self._sent_at >= FEEDBACK_PERIOD:
            self._send(ev, now)


class ClientWatch:
    """Whether the client of a goal can still read its result (see the module docstring)."""

    def __init__(self, node: Any, feedback_topic: str) -> None:
        self.node = node
        self.topic = feedback_topic
        self.at_accept = self._subscribers()
        self._checked = time.monotonic()

    def _subscribers(self) -> set[tuple[int, ...]]:
        try:
            return {tuple(i.endpoint_gid) for i in self.node.get_subscriptions_info_by_topic(self.topic)}
        except Exception:  # noqa: BLE001 - a graph query that fails tells nothing
            return set()

    def gone(self) -> bool:
        """True once none of the feedback subscribers of goal time is left (checked every
        :data:`CLIENT_CHECK_PERIOD` s)."""
        now = time.monotonic()
        if not self.at_accept or now - self._checked < CLIENT_CHECK_PERIOD:
            return False
        self._checked = now
        return not (self.at_accept & self._subscribers())


def end_canceled(goal_handle: Any) -> None:
    """Finish a goal as CANCELED. A goal canceled by the server (preempted, client gone)
    has no cancel request, and rcl's goal state machine reaches CANCELED only through
    CANCELING: take that step here (rclpy's server does it for a client's cancel request
    with the same call, which has no public form)."""
    if not goal_handle.is_cancel_requested:
        try:
            goal_handle._update_state(_rclpy.GoalEvent.CANCEL_GOAL)
        except Exception:  # noqa: BLE001 - a cancel request landed meanwhile: already CANCELING
            pass
    goal_handle.canceled()


class TourActionServer:
    """One tour action of a node (``compute_tour``, ``compute_fleet_tour``): ``serve`` plans
    a goal into its result (``TourRequests.serve``'s signature); the node's ``slot``,
    ``stopped()`` and ``parameters`` decide at goal time."""

    def __init__(self, node: Any, action_type: Any, name: str, serve: Callable[..., Any],
                 callback_group: Any) -> None:
        self.node = node
        self.name = name
        self.action_type = action_type
        self.serve = serve
        self.server = ActionServer(node, action_type, name, execute_callback=self._execute,
                                   goal_callback=self._on_goal, cancel_callback=lambda handle: CancelResponse.ACCEPT,
                                   callback_group=callback_group, result_timeout=RESULT_TIMEOUT_S)
        self.feedback_topic = node.resolve_topic_name(name) + "/_action/feedback"

    def _on_goal(self, goal: Any) -> GoalResponse:
        """Accept or reject at goal time (Nav2's servers reject or preempt; never accept
        and then abort with BUSY)."""
        stopped = self.node.stopped()
        if stopped is not None:
            self.node.get_logger().warn(f"{self.name} goal rejected: {stopped[0]}")
            return GoalResponse.REJECT
        if self.node.slot.busy and not self.node.parameters.value("preempt"):
            self.node.get_logger().warn(f"{self.name} goal rejected: {ALREADY_RUNNING} "
                                        f"(or set the parameter preempt: true)")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _execute(self, goal_handle: Any) -> Any:
        result = self.action_type.Result()
        stop = PlanStop()
        feedback = FeedbackThrottle(goal_handle, self.action_type.Feedback)
        client = ClientWatch(self.node, self.feedback_topic)

        def poll() -> None:
            feedback.flush()
            if goal_handle.is_cancel_requested:
                stop.cancel("canceled by the caller")
            elif client.gone():
                stop.cancel("the client that sent the goal is gone (no feedback subscriber left)")

        self.serve(goal_handle.request, result, self.name, stop, progress=feedback.events.append,
                   on_poll=poll, preempt=bool(self.node.parameters.value("preempt")), patient=True)
        if result.error_code == answer.NONE:
            goal_handle.succeed()
        elif result.error_code == answer.CANCELED:
            end_canceled(goal_handle)
        else:
            goal_handle.abort()
        return result

    def destroy(self) -> None:
        self.server.destroy()


class ComputeTourServer(TourActionServer):
    """The ``compute_tour`` action of a node (``requests`` plans)."""

    def __init__(self, node: Any, requests: TourRequests, callback_group: Any) -> None:
        super().__init__(node, ComputeTour, "compute_tour", requests.serve, callback_group)
        self.requests = requests

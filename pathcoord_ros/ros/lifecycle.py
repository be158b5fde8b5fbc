"""The managed (lifecycle) variant of the ``path_coordinator`` node, for Nav2-style bring-up.

A lifecycle manager (Nav2's ``nav2_lifecycle_manager``, or ``ros2 lifecycle set``) brings
it up with the rest of the stack through the standard ``rclpy.lifecycle`` transitions:

- *unconfigured* (after start): parameters are declared and validated, nothing else exists;
- ``configure``: the subscriptions, the (lifecycle) publishers ``tour`` and
  ``tour_markers`` and the services are created; obstacles, goals and start are taken
  in from now on;
- ``activate``: ``plan_tour``/``plan_path`` plan and the publishers publish;
  while *inactive*, both services answer at once with a refusal ("not active");
- ``deactivate``: a running plan is aborted and answered (``success: false``), new ones are
  refused, the publishers stop;
- ``cleanup``: everything ``configure`` made is destroyed and the inputs are forgotten;
- ``shutdown``: as cleanup, from any state.

Everything else (topics, services, parameters, policies) is the plain node's,
:class:`pathcoord_ros.ros.node.PathCoordinator`. The console script is
``path_coordinator_lifecycle`` (``ros2 run pathcoord_ros path_coordinator_lifecycle``).
"""

from __future__ import annotations

import time
import traceback
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .node import LATCHED_QOS, PathCoordinator, run_node

#: Seconds ``deactivate`` waits for an aborted plan to hand back its answer.
DEACTIVATE_WAIT_S = 10.0


class LifecyclePathCoordinator(PathCoordinator, LifecycleNode):
    """The path_coordinator as a managed node (see the module docstring).

    ``kwargs`` as for :class:`~pathcoord_ros.ros.node.PathCoordinator`."""

    _CREATE_AT_INIT = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.request_stop(self._inactive_reason("unconfigured"))

    @staticmethod
    def _inactive_reason(state: str) -> str:
        return f"the node is not active (lifecycle state {state!r}); activate it first"

    def _create_publisher_latched(self, msg_type: Any, topic: str) -> Any:
        return self.create_lifecycle_publisher(msg_type, topic, LATCHED_QOS)

    def _guard_transition(self, what: str, fn: Any) -> TransitionCallbackReturn:
        """Run a transition's body; an exception fails the transition (logged), never the node."""
        try:
            fn()
        except Exception:  # noqa: BLE001 - a failed transition, not a dead node
            self.get_logger().error(f"{what} failed:\n{traceback.format_exc()}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = self._guard_transition("configure", self._create_interfaces)
        if result == TransitionCallbackReturn.SUCCESS:
            self.request_stop(self._inactive_reason("inactive"))
            self.get_logger().info("configured (inactive): plans are refused until activate")
        return result

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.resume()
        self.get_logger().info("activated: planning")
        return super().on_activate(state)  # activates the lifecycle publishers

    def _abort_running(self, reason: str) -> None:
        self.request_stop(reason)
        end = time.monotonic() + DEACTIVATE_WAIT_S
        while self.is_planning() and time.monotonic() < end:
            time.sleep(0.01)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._abort_running(self._inactive_reason("inactive"))
        self.get_logger().info("deactivated: plans are refused until activate")
        return super().on_deactivate(state)  # deactivates the lifecycle publishers

    def _cleanup(self) -> None:
        if self._interfaces:
            self._destroy_interfaces()
        self._reset_inputs()

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.request_stop(self._inactive_reason("unconfigured"))
        result = self._guard_transition("cleanup", self._cleanup)
        self.get_logger().info("cleaned up (unconfigured): topics and services destroyed, inputs forgotten")
        return result

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._abort_running("the node is shutting down")
        return self._guard_transition("shutdown", self._cleanup)


def main(args: list[str] | None = None) -> int:
    """Console entry point ``path_coordinator_lifecycle``: the managed node, started
    unconfigured (a lifecycle manager configures and activates it); Ctrl-C/SIGTERM shut
    it down in order, as :func:`pathcoord_ros.ros.node.main` does."""
    return run_node(LifecyclePathCoordinator, args)


if __name__ == "__main__":
    raise SystemExit(main())

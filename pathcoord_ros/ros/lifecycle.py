"""The managed (lifecycle) variant of the ``path_coordinator`` node, for Nav2-style bring-up.

A lifecycle manager (Nav2's ``nav2_lifecycle_manager``, or ``ros2 lifecycle set``) brings
it up with the rest of the stack through the standard ``rclpy.lifecycle`` transitions:

- *unconfigured* (after start): parameters are declared and validated, nothing else exists;
- ``configure``: the subscriptions, the (lifecycle) publishers ``tour`` and
  ``tour_markers``, the services and the action are created; obstacles, goals and start
  are taken in from now on;
- ``activate``: ``plan_tour``/``compute_tour``/``plan_path`` plan and the publishers
  publish; while *inactive*, the services answer NOT_ACTIVE at once and the action
  rejects goals; with ``bondpy`` importable (a robot's ROS install) a bond is formed
  with the lifecycle manager (topic ``bond``, id = the node's name, as Nav2's servers do);
- ``deactivate``: a running plan is canceled and answered NOT_ACTIVE, new ones are
  refused, the publishers stop, the bond is broken;
- ``cleanup``: everything ``configure`` made is destroyed and the inputs are forgotten;
- ``shutdown``: as cleanup, from any state.

Without ``bondpy`` (a venv of PyPI wheels has none), run Nav2's lifecycle manager with
``bond_timeout: 0.0`` (no bond expected). Everything else is the plain node's,
:class:`pathcoord_ros.ros.node.PathCoordinator`. The console script is
``path_coordinator_lifecycle``.
"""

from __future__ import annotations

import time
import traceback
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from . import tour_answer as answer
from .node import PathCoordinator

#: Seconds ``deactivate`` waits for a canceled plan to hand back its answer.
DEACTIVATE_WAIT_S = 10.0
#: The bond's heartbeat period and timeout (s), as Nav2's lifecycle nodes set them.
BOND_HEARTBEAT_PERIOD = 0.1
BOND_HEARTBEAT_TIMEOUT = 4.0


def make_bond(node: Any) -> Any:
    """A started bondpy bond with the lifecycle manager (topic ``bond``, id = node name),
    or None when ``bondpy`` is not importable."""
    try:
        from bondpy import bondpy
    except ImportError:
        return None
    bond = bondpy.Bond(node, "bond", node.get_name())
    bond.heartbeat_period = BOND_HEARTBEAT_PERIOD
    bond.heartbeat_timeout = BOND_HEARTBEAT_TIMEOUT
    bond.start()
    return bond


class LifecyclePathCoordinator(PathCoordinator, LifecycleNode):
    """The path_coordinator as a managed node (see the module docstring).

    ``kwargs`` as for :class:`~pathcoord_ros.ros.node.PathCoordinator`."""

    _CREATE_AT_INIT = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.bond: Any = None
        self.request_stop(self._inactive_reason("unconfigured"), answer.NOT_ACTIVE)

    @staticmethod
    def _inactive_reason(state: str) -> str:
        return f"the node is not active (lifecycle state {state!r}); activate it first"

    def _create_output_publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        return self.create_lifecycle_publisher(msg_type, topic, qos)

    def _destroy_output_publisher(self, pub: Any) -> None:
        self.destroy_lifecycle_publisher(pub)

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
            self.request_stop(self._inactive_reason("inactive"), answer.NOT_ACTIVE)
            self.get_logger().info("configured (inactive): plans are refused until activate")
        return result

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.resume()
        self.bond = make_bond(self)
        self.get_logger().info("activated: planning" + (", bond formed with the lifecycle manager"
                                                        if self.bond is not None else ""))
        return super().on_activate(state)  # activates the lifecycle publishers

    def _abort_running(self, reason: str, code: int) -> None:
        self.request_stop(reason, code)
        end = time.monotonic() + DEACTIVATE_WAIT_S
        while self.is_planning() and time.monotonic() < end:
            time.sleep(0.01)

    def _break_bond(self) -> None:
        if self.bond is not None:
            self.bond.shutdown()
            self.bond = None

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._abort_running(self._inactive_reason("inactive"), answer.NOT_ACTIVE)
        self._break_bond()
        self.get_logger().info("deactivated: plans are refused until activate")
        return super().on_deactivate(state)  # deactivates the lifecycle publishers

    def _cleanup(self) -> None:
        self._break_bond()
        if self._entities:
            self._destroy_interfaces()
        self.store.reset()

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.request_stop(self._inactive_reason("unconfigured"), answer.NOT_ACTIVE)
        result = self._guard_transition("cleanup", self._cleanup)
        self.get_logger().info("cleaned up (unconfigured): topics and services destroyed, inputs forgotten")
        return result

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._abort_running("the node is shutting down", answer.SHUTTING_DOWN)
        return self._guard_transition("shutdown", self._cleanup)


def main(args: list[str] | None = None) -> int:
    """Console entry point ``path_coordinator_lifecycle``: the managed node, started
    unconfigured (a lifecycle manager configures and activates it); Ctrl-C/SIGTERM shut
    it down in order, as :func:`pathcoord_ros.ros.node.main` does."""
    from .process import run_node

    return run_node(LifecyclePathCoordinator, args)


if __name__ == "__main__":
    raise SystemExit(main())

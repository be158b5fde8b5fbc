"""The ``path_coordinator`` ROS 2 node: a thin adapter over :mod:`pathcoord_ros.core`.

The node class only wires its units (docs/NODE.md holds the policies; docs/INTERFACE.md
the contract):

- :mod:`.parameters` -- the parameter handler (declared from the one table, validated);
- :mod:`.inputs` -- the input store (obstacles, rejected markers, goals, start, stamps);
- :mod:`.transforms` -- tf2 lookups for data in another frame;
- :mod:`.tour_requests` -- the ``plan_tour`` and ``plan_path`` handlers;
- :mod:`.fleet_requests` -- the ``compute_fleet_tour`` plan (robots share the goals);
- :mod:`.action` -- the ``compute_tour`` and ``compute_fleet_tour`` action servers (Nav2's goal semantics);
- :mod:`.planning` -- a plan's stop, its worker thread, one plan at a time;
- :mod:`.publishers` -- the latched ``tour`` and ``tour_markers``, ``fleet/<robot>/tour`` and ``fleet_markers``;
- :mod:`.process` -- the console script: spin, SIGINT/SIGTERM, the ordered shutdown.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from typing import Any

from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from pathcoord_interfaces.action import ComputeFleetTour
from pathcoord_interfaces.srv import PlanTour

from ..core.base.errors import ParameterError
from ..core.base.params import Params
from ..core.coordinator.warmup import load_kernels
from . import tour_answer as answer
from .action import ComputeTourServer, TourActionServer
from .fleet_requests import FleetRequests
from .heap import HeapTrimmer
from .inputs import InputStore, Snapshot
from .parameters import ParameterHandler
from .planning import PlanSlot, PlanStop
from .publishers import FleetPublisher, TourPublisher
from .qos import INPUT_QOS, LATCHED_QOS, OBSTACLES_DEPTH, incompatible_publishers, obstacles_qos
from .tour_requests import ALREADY_RUNNING, TourRequests
from .transforms import FrameTransformer, tf2_buffer

__all__ = ["ALREADY_RUNNING", "INPUT_QOS", "LATCHED_QOS", "NODE_NAME", "OBSTACLES_DEPTH", "PathCoordinator",
           "incompatible_publishers", "main", "obstacles_qos"]

NODE_NAME = "path_coordinator"


class PathCoordinator(Node):
    """The Path Coordinator node (docs/NODE.md).

    ``tf_buffer``: an object with tf2's ``lookup_transform`` (default: a ``tf2_ros.Buffer``
    fed by a listener when ``tf2_ros`` is importable, else none: data in another frame is
    refused naming it). ``kwargs`` go to :class:`rclpy.node.Node` (``context``,
    ``namespace``, ``parameter_overrides``, ...). Raises
    :class:`~pathcoord_ros.core.base.errors.ParameterError` when a parameter given at start-up is
    invalid. The topics and services are made here unless a subclass sets
    ``_CREATE_AT_INIT`` False (the lifecycle node makes them on configure).
    """

    _CREATE_AT_INIT = True

    def __init__(self, tf_buffer: Any = None, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:
            self.parameters = ParameterHandler(self)
        except ParameterError:
            self.destroy_node()
            raise
        frame = self.parameters.frame
        tf = (tf_buffer, None) if tf_buffer is not None else (tf2_buffer(self) or (None, None))
        self.store = InputStore(frame, self.get_clock(), self.get_logger(), FrameTransformer(frame, *tf))
        self.slot = PlanSlot()
        self.heap = HeapTrimmer()
        self.requests = TourRequests(self)
        self.fleet_requests = FleetRequests(self)
        self._stop_state: tuple[str, int] | None = None
        self._path_stop: PlanStop | None = None
        self.publisher: TourPublisher | None = None
        self.fleet_publisher: FleetPublisher | None = None
        self.obstacles_subscription: Any = None
        self._entities: list[tuple[Any, Callable[[Any], Any]]] = []
        self._groups = {"obstacles": MutuallyExclusiveCallbackGroup(),  # in order, one at a time
                        "inputs": MutuallyExclusiveCallbackGroup(),  # goals and start
                        "tour": ReentrantCallbackGroup(),  # a second request is refused at once
                        "path": MutuallyExclusiveCallbackGroup()}
        # the compiled kernels are loaded before the node says it is ready, so that the
        # first request does not pay for them (once per process)
        t_kernels = load_kernels()
        if t_kernels > 0:
            self.get_logger().debug(f"compiled kernels loaded in {t_kernels * 1e3:.0f} ms")
        if self._CREATE_AT_INIT:
            self._create_interfaces()

    # ------------------------------------------------------------------ wiring
    def _create_output_publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        """An output publisher (the lifecycle node makes lifecycle publishers)."""
        return self.create_publisher(msg_type, topic, qos)

    def _create_interfaces(self) -> None:
        """Publishers, subscriptions, services and the action (docs/INTERFACE.md)."""
        g = self._groups
        self.publisher = TourPublisher(self, self.parameters.frame, self._create_output_publisher,
                                       self._destroy_output_publisher)
        self.fleet_publisher = FleetPublisher(self, self.parameters.frame, self._create_output_publisher,
                                              self._destroy_output_publisher)
        tl = bool(self.parameters.value("obstacles_transient_local"))
        self.obstacles_subscription = self.create_subscription(MarkerArray, "obstacles", self._on_obstacles,
                                                               obstacles_qos(tl), callback_group=g["obstacles"])
        goals = self.create_subscription(PoseArray, "goals", self._on_goals, INPUT_QOS, callback_group=g["inputs"])
        start = self.create_subscription(PoseStamped, "start", self._on_start, INPUT_QOS, callback_group=g["inputs"])
        tour = self.create_service(PlanTour, "plan_tour", self._on_plan_tour, callback_group=g["tour"])
        self.action = ComputeTourServer(self, self.requests, g["tour"])
        self.fleet_action = TourActionServer(self, ComputeFleetTour, "compute_fleet_tour", self.fleet_requests.serve,
                                             g["tour"])
        path = self.create_service(GetPlan, "plan_path", self.requests.plan_path, callback_group=g["path"])
        self._entities = [(self.obstacles_subscription, self.destroy_subscription),
                          (goals, self.destroy_subscription), (start, self.destroy_subscription),
                          (tour, self.destroy_service), (self.action, lambda a: a.destroy()),
                          (self.fleet_action, lambda a: a.destroy()), (path, self.destroy_service),
                          (self.publisher, lambda p: p.destroy()), (self.fleet_publisher, lambda p: p.destroy())]
        self.get_logger().info(
            f"ready: frame_id {self.parameters.frame!r}, obstacles on {self.resolve_topic_name('obstacles')} "
            f"({'transient local' if tl else 'volatile'}), goals on {self.resolve_topic_name('goals')}, services "
            f"{self.resolve_service_name('plan_tour')} and {self.resolve_service_name('plan_path')}, "
            f"actions {self.resolve_service_name('compute_tour')} and "
            f"{self.resolve_service_name('compute_fleet_tour')}; transforms "
            + ("from tf2" if self.store.transformer.available else "unavailable (tf2_ros is not installed)"))

    def _destroy_output_publisher(self, pub: Any) -> None:
        self.destroy_publisher(pub)

    def _destroy_interfaces(self) -> None:
        """Undo :meth:`_create_interfaces` (lifecycle cleanup)."""
        for entity, destroy in self._entities:
            destroy(entity)
        self._entities = []
        self.publisher = None
        self.fleet_publisher = None
        self.obstacles_subscription = None

    def _guarded(self, what: str, take: Callable[[Any], None], msg: Any) -> None:
        """Run an input callback; a bug in it is logged, the message dropped, the state held
        so far left as it was (the node must never die of a message)."""
        try:
            take(msg)
        except Exception:  # noqa: BLE001 - last line of defence
            self.get_logger().error(f"{what} message dropped after an unexpected error; the obstacles, "
                                    f"goals and start held so far are kept:\n{traceback.format_exc()}")

    def _on_obstacles(self, msg: MarkerArray) -> None:
        self._guarded("obstacles", lambda m: self.store.take_obstacles(m, self.parameters.mesh_options()), msg)

    def _on_goals(self, msg: PoseArray) -> None:
        self._guarded("goals", self.store.take_goals, msg)

    def _on_start(self, msg: PoseStamped) -> None:
        self._guarded("start", self.store.take_start, msg)

    def _on_plan_tour(self, request: PlanTour.Request, response: PlanTour.Response) -> PlanTour.Response:
        """The typed ``plan_tour`` service: plan, publish, answer (every failure a code)."""
        return self.requests.serve(request, response, "plan_tour")

    def destroy_node(self) -> None:
        """End the mesh decompositions (their worker processes), then destroy the node."""
        store = getattr(self, "store", None)  # none when a start-up parameter was refused
        if store is not None:
            store.close()
        heap = getattr(self, "heap", None)
        if heap is not None:
            heap.close()
        super().destroy_node()

    # ------------------------------------------------------------------ state
    def stopped(self) -> tuple[str, int] | None:
        """``(reason, code)`` while plans are refused (NOT_ACTIVE, SHUTTING_DOWN), else None."""
        return self._stop_state

    def request_stop(self, reason: str = "the node is shutting down", code: int = answer.SHUTTING_DOWN) -> None:
        """Cancel the running plans (each answers ``code`` with ``reason``) and refuse new
        ones until :meth:`resume`: before the node is destroyed, so that no request is left
        without an answer, and on lifecycle deactivation."""
        self._stop_state = (reason, code)
        self.slot.cancel_current(reason, code)
        if self._path_stop is not None:
            self._path_stop.cancel(reason, code)

    def resume(self) -> None:
        """Accept plans again after :meth:`request_stop` (lifecycle activation)."""
        self._stop_state = None

    def track_path_stop(self, stop: PlanStop | None) -> None:
        """The running ``plan_path``'s stop (canceled by :meth:`request_stop`)."""
        self._path_stop = stop
        if stop is not None and self._stop_state is not None:
            stop.cancel(*self._stop_state)

    def is_planning(self) -> bool:
        """True while a tour is being planned."""
        return self.slot.busy

    def current_params(self) -> Params:
        """The planning parameters as they are now (a validated, immutable copy)."""
        return self.parameters.params()

    def inputs(self) -> dict[str, Any]:
        """What the node holds now (:meth:`~.inputs.InputStore.summary`)."""
        return self.store.summary()

    def snapshot(self) -> Snapshot:
        """The inputs a plan would take now (for tests and tools)."""
        p = self.parameters
        return self.store.snapshot(p.params(), float(p.value("start_timeout")), p.mesh_options())


def main(args: list[str] | None = None) -> int:
    """Console entry point ``path_coordinator`` (what ``ros2 run pathcoord_ros path_coordinator``
    runs): the node spun until Ctrl-C or SIGTERM, then shut down in order
    (:func:`~.process.run_node`). A bad start-up parameter ends with status 2."""
    from .process import run_node

    return run_node(PathCoordinator, args)


if __name__ == "__main__":
    raise SystemExit(main())

"""The node's output: the latched ``tour`` Path and ``tour_markers`` MarkerArray, and a
fleet's ``fleet/<robot>/tour`` Paths and ``fleet_markers`` MarkerArray.

All are reliable, transient local and depth 1 (latched, like Nav2's map), so that a
controller or an RViz that starts after a plan still gets the last tour. A failed plan
publishes an empty ``tour`` and a DELETEALL on ``tour_markers`` (no stale tour stays
latched; a failed fleet plan: an empty Path on every robot's topic and a DELETEALL on
``fleet_markers``); a canceled one publishes nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from nav_msgs.msg import Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from . import conversions as conv

#: Latched output: reliable, transient local, keep the last one (as Nav2 publishes maps).
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


class TourPublisher:
    """The ``tour`` and ``tour_markers`` publishers of one node.

    ``create``: the node's ``create_publisher`` (the lifecycle node passes its
    ``create_lifecycle_publisher``); ``destroy``: the matching destroy call."""

    def __init__(self, node: Any, frame: str, create: Callable[..., Any], destroy: Callable[[Any], Any]) -> None:
        self.node = node
        self.frame = conv.normalize_frame(frame)
        self._destroy = destroy
        self.tour = create(Path, "tour", LATCHED_QOS)
        self.markers = create(MarkerArray, "tour_markers", LATCHED_QOS)

    def publish_tour(self, result: Any, obstacles: list[Any], start: Any) -> Path:
        """Publish a planned tour (Path and its RViz view); returns the Path."""
        stamp = self.node.get_clock().now().to_msg()
        path = conv.points_to_path(result.tour_path, self.frame, stamp)
        markers = conv.tour_to_markers(result.tour_path, result.goals, result.order, obstacles,
                                       self.frame, stamp, start=start)
        self.tour.publish(path)
        self.markers.publish(markers)
        return path

    def publish_cleared(self) -> None:
        """After a failed plan: an empty tour and a DELETEALL on tour_markers."""
        try:
            header = Header(frame_id=self.frame, stamp=self.node.get_clock().now().to_msg())
            self.tour.publish(Path(header=header))
            self.markers.publish(MarkerArray(markers=[conv.delete_all_marker(header)]))
        except Exception as e:  # noqa: BLE001 - the answer goes out anyway
            self.node.get_logger().error(f"could not clear the latched tour: {type(e).__name__}: {e}")

    def destroy(self) -> None:
        """Destroy both publishers (lifecycle cleanup)."""
        self._destroy(self.tour)
        self._destroy(self.markers)


class FleetPublisher:
    """The fleet's latched outputs of one node: ``fleet_markers`` and, per robot, the
    ``fleet/<robot>/tour`` Path, its publisher made the first time a plan names the robot
    (``create`` / ``destroy`` as for :class:`TourPublisher`).

    A robot with no goals gets an empty Path (no poses). A robot that a later plan no
    longer names gets an empty Path too, so that no robot keeps following a tour of an
    earlier fleet."""

    def __init__(self, node: Any, frame: str, create: Callable[..., Any], destroy: Callable[[Any], Any]) -> None:
        self.node = node
        self.frame = conv.normalize_frame(frame)
        self._create = create
        self._destroy = destroy
        self.markers = create(MarkerArray, "fleet_markers", LATCHED_QOS)
        self.paths: dict[str, Any] = {}

    def path_publisher(self, robot: str) -> Any:
        """The latched publisher of ``fleet/<robot>/tour`` (made on first use)."""
        if robot not in self.paths:
            self.paths[robot] = self._create(Path, f"fleet/{robot}/tour", LATCHED_QOS)
        return self.paths[robot]

    def publish_fleet(self, plan: Any, obstacles: Sequence[Any]) -> list[Path]:
        """Publish a fleet plan (every robot's Path and the RViz view); returns the Paths
        in the plan's order of robots."""
        stamp = self.node.get_clock().now().to_msg()
        header = Header(frame_id=self.frame, stamp=stamp)
        paths = [conv.points_to_path(t.path, self.frame, stamp) if t.order else Path(header=header)
                 for t in plan.tours]
        for t, path in zip(plan.tours, paths):
            self.path_publisher(t.robot).publish(path)
        named = {t.robot for t in plan.tours}
        for robot, pub in self.paths.items():
            if robot not in named:
                pub.publish(Path(header=header))
        self.markers.publish(conv.fleet_to_markers(plan.tours, plan.goals, obstacles, self.frame, stamp))
        return paths

    def publish_cleared(self) -> None:
        """After a failed fleet plan: an empty Path on every robot's topic, a DELETEALL on
        fleet_markers."""
        try:
            header = Header(frame_id=self.frame, stamp=self.node.get_clock().now().to_msg())
            for pub in self.paths.values():
                pub.publish(Path(header=header))
            self.markers.publish(MarkerArray(markers=[conv.delete_all_marker(header)]))
        except Exception as e:  # noqa: BLE001 - the answer goes out anyway
            self.node.get_logger().error(f"could not clear the latched fleet tours: {type(e).__name__}: {e}")

    def destroy(self) -> None:
        """Destroy every publisher (lifecycle cleanup)."""
        for pub in self.paths.values():
            self._destroy(pub)
        self.paths = {}
        self._destroy(self.markers)

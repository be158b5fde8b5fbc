"""The node's output: the latched ``tour`` Path and ``tour_markers`` MarkerArray.

Both are reliable, transient local and depth 1 (latched, like Nav2's map), so that a
controller or an RViz that starts after a plan still gets the last tour. A failed plan
publishes an empty ``tour`` and a DELETEALL on ``tour_markers`` (no stale tour stays
latched); a canceled one publishes nothing.
"""

from __future__ import annotations

from collections.abc import Callable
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

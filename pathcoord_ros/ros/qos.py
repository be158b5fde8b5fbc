"""The node's QoS profiles, and the check that names publishers whose QoS cannot match.

By default the node subscribes to ``obstacles`` reliable and transient local (latched,
like Nav2's ``map_subscribe_transient_local``), so that obstacles published before the
node started still arrive; an ordinary volatile publisher then does not match, which
:func:`incompatible_publishers` finds so that a plan can say so.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .publishers import LATCHED_QOS

__all__ = ["INPUT_QOS", "LATCHED_QOS", "OBSTACLES_DEPTH", "incompatible_publishers", "obstacles_qos"]

#: Goals and start: reliable, volatile (compatible with any publisher, e.g. ``ros2 topic pub``).
INPUT_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Obstacle history kept per publisher for late joiners (transient local).
OBSTACLES_DEPTH = 100


def obstacles_qos(transient_local: bool) -> QoSProfile:
    """QoS of the ``obstacles`` subscription: reliable, transient local (latched) or volatile."""
    return QoSProfile(depth=OBSTACLES_DEPTH, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                      else DurabilityPolicy.VOLATILE)


def incompatible_publishers(node: Node, topic: str, sub_qos: QoSProfile) -> list[str]:
    """Names of the publishers on ``topic`` whose QoS cannot match a subscription with
    ``sub_qos``: volatile ones for a transient-local subscription, best-effort ones for a
    reliable one (the DDS request-offer rules)."""
    out = []
    for info in node.get_publishers_info_by_topic(topic):
        q = info.qos_profile
        why = []
        if (sub_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and q.durability == DurabilityPolicy.VOLATILE):
            why.append("volatile durability")
        if sub_qos.reliability == ReliabilityPolicy.RELIABLE and q.reliability == ReliabilityPolicy.BEST_EFFORT:
            why.append("best-effort reliability")
        if why:
            ns = info.node_namespace.rstrip("/")
            out.append(f"{ns}/{info.node_name} ({' and '.join(why)})")
    return out

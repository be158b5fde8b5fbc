"""pathcoord_ros: the Path Coordinator as a ROS 2 Jazzy package.

Layout:
- ``pathcoord_ros.core``: the pure planning core (geometry, RCA, MGA, pairwise paths,
  Hopfield TSP, tour). It never imports rclpy and is tested and benchmarked alone.
- ``pathcoord_ros.ros``: the thin ROS 2 adapter (node, message conversions, demo client).
- ``pathcoord_ros.cli``: the ``pathcoord`` command line, beside the node.
"""

__version__ = "0.1.0"

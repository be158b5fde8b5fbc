"""The thin ROS 2 adapter over :mod:`pathcoord_ros.core`."""

"""The pure planning core of the Path Coordinator: knows nothing of ROS."""

"""Launch the path_coordinator node with the installed parameters file.

    ros2 launch pathcoord_ros path_coordinator.launch.py [namespace:=robot1]
        [params_file:=/path/to/params.yaml] [use_lifecycle:=true] [log_level:=info]

``use_lifecycle:=true`` starts the managed variant (``path_coordinator_lifecycle``),
unconfigured, for a lifecycle manager (e.g. Nav2's ``nav2_lifecycle_manager`` with
``node_names: [path_coordinator]``) to configure and activate with the rest of the stack.
The parameters file's key ``/**/path_coordinator`` matches the node in any namespace.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

PACKAGE = "pathcoord_ros"
NODE_NAME = "path_coordinator"
EXECUTABLE = "path_coordinator"
LIFECYCLE_EXECUTABLE = "path_coordinator_lifecycle"
PARAMS_FILE = os.path.join("config", "path_coordinator.yaml")


def generate_launch_description() -> LaunchDescription:
    """The node (plain or managed) in ``namespace`` with ``params_file``."""
    share = get_package_share_directory(PACKAGE)
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    use_lifecycle = LaunchConfiguration("use_lifecycle")
    log_level = LaunchConfiguration("log_level")
    common = dict(package=PACKAGE, name=NODE_NAME, namespace=namespace, parameters=[params_file],
                  output="screen", emulate_tty=True, ros_arguments=["--log-level", log_level])
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="", description="Namespace of the node"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, PARAMS_FILE),
                              description="Parameters file of the node"),
        DeclareLaunchArgument("use_lifecycle", default_value="false",
                              description="Start the managed (lifecycle) node, unconfigured"),
        DeclareLaunchArgument("log_level", default_value="info", description="Log level of the node"),
        Node(executable=EXECUTABLE, condition=UnlessCondition(use_lifecycle), **common),
        LifecycleNode(executable=LIFECYCLE_EXECUTABLE, condition=IfCondition(use_lifecycle), **common),
    ])

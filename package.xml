<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pathcoord_ros</name>
  <version>0.1.0</version>
  <description>Path Coordinator: shortest collision-free 3D tours through many goals among polyhedral obstacles (MGA + RCA per pair, Hopfield TSP).</description>
  <maintainer email="pathcoord@example.com">pathcoord_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every ROS package the code imports (pathcoord_ros/, launch/), by its rosdep key. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>pathcoord_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>bondpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-platformdirs</exec_depend>
  <exec_depend>python3-trimesh-pip</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <!-- rosdistro's key for python-fcl (rosdep/python.yaml); python3-fcl-pip is not a key. -->
  <exec_depend>python-fcl-pip</exec_depend>
  <!-- launch/path_coordinator.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>domain_coordinator</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

cmake_minimum_required(VERSION 3.21)
project(pathcoord_interfaces)

# The typed interfaces of pathcoord_ros. Built by colcon in a ROS workspace, or by
# scripts/venv.sh into the project's virtual environment from the ROS 2 Jazzy wheels.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RobotTour.msg"
  "srv/PlanTour.srv"
  "action/ComputeTour.action"
  "action/ComputeFleetTour.action"
  DEPENDENCIES builtin_interfaces geometry_msgs nav_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The PyPI wheels of the message packages (geometry_msgs, nav_msgs, ...) export, in their
# *__rosidl_generator_py targets, the Python include directory of the machine that built
# them (/opt/python/...), which does not exist here; CMake's generate step refuses a
# target that uses it. Drop the include directories of imported targets that do not
# exist (a no-op on a regular ROS install, where they all do); the real Python headers
# come from find_package(Python3 ... Development) in rosidl_generator_py.
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _dirs)
    continue()
  endif()
  set(_kept "")
  set(_dropped "")
  foreach(_dir IN LISTS _dirs)
    if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
      list(APPEND _kept "${_dir}")
    else()
      list(APPEND _dropped "${_dir}")
    endif()
  endforeach()
  if(_dropped)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    list(APPEND _pathcoord_dropped ${_dropped})
  endif()
endforeach()
if(_pathcoord_dropped)
  list(REMOVE_DUPLICATES _pathcoord_dropped)
  message(STATUS "pathcoord_interfaces: ignored include directories that do not exist here "
                 "(exported by prebuilt dependencies): ${_pathcoord_dropped}")
endif()

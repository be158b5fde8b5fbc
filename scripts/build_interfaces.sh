#!/usr/bin/env bash
# Build pathcoord_interfaces (rosidl: PlanTour.srv, ComputeTour.action, ComputeFleetTour.action,
# RobotTour.msg) with the system's cmake and C/C++ compiler from the ROS 2 Jazzy wheels in
# .venv, and install it into the venv's prefix, where rclpy finds it with no environment
# variables set.
# Rebuilds only when the interface package's files or requirements-interfaces.txt changed
# (or the installed package does not import). Called by scripts/venv.sh.
# Usage: scripts/build_interfaces.sh [--force]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
py="$venv/bin/python"
pkg="$root/pathcoord_interfaces"
build="$venv/build/pathcoord_interfaces"
stamp="$venv/.pathcoord_interfaces.sha256"
for tool in cmake cc c++ make; do
  command -v "$tool" >/dev/null || { echo "build_interfaces: '$tool' not found (apt-get install cmake g++ make)" >&2; exit 1; }
done
sum="$(cd "$root" && find pathcoord_interfaces requirements-interfaces.txt -type f -print0 | sort -z \
       | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)"
if [ "${1:-}" != "--force" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$sum" ] \
   && (cd / && "$py" -c "import pathcoord_interfaces.msg, pathcoord_interfaces.srv, pathcoord_interfaces.action" >/dev/null 2>&1); then
  exit 0
fi
echo "building pathcoord_interfaces into $venv (about 2 min) ..."
rm -rf "$build"
mkdir -p "$build"
log="$build/build.log"
if ! { cmake -S "$pkg" -B "$build" -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
         -DPython3_EXECUTABLE="$py" -DPython3_FIND_VIRTUALENV=ONLY -DBUILD_TESTING=OFF \
         -DCMAKE_BUILD_TYPE=Release \
       && cmake --build "$build" -j "$(nproc 2>/dev/null || echo 2)" \
       && cmake --install "$build"; } >"$log" 2>&1; then
  tail -n 40 "$log" >&2
  echo "build_interfaces: building pathcoord_interfaces failed; full log: $log" >&2
  exit 1
fi
if ! (cd / && env -u AMENT_PREFIX_PATH -u LD_LIBRARY_PATH -u PYTHONPATH "$py" -c \
      "from pathcoord_interfaces.srv import PlanTour; from pathcoord_interfaces.msg import RobotTour
from pathcoord_interfaces.action import ComputeTour, ComputeFleetTour"); then
  echo "build_interfaces: pathcoord_interfaces was built but does not import; log: $log" >&2
  exit 1
fi
echo "$sum" >"$stamp"
echo "pathcoord_interfaces built and installed"

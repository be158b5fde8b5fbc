#!/usr/bin/env bash
# The demo: start the path_coordinator node, let pathcoord_demo publish the demo scene,
# plan a tour over it and draw it, then stop the node.
# Usage: scripts/demo.sh [SCENE.yaml] [--png OUT.png]   (default: config/demo_scene.yaml, demo_tour.png)
# Exit status: the demo client's (0 = the round trip worked).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/venv.sh"  # creates/updates .venv only when missing or stale
cd "$root"

# A private ROS domain and localhost-only discovery, so the demo neither hears nor
# disturbs other ROS programs on this machine or network.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 88) + 10 ))}"  # 10..97: within the safe 0..101
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND=Agg

args=("$@")
have_png=0
for a in "${args[@]+"${args[@]}"}"; do [ "$a" = "--png" ] && have_png=1; done
[ "$have_png" = 1 ] || args+=(--png demo_tour.png)

log="$(mktemp -t path_coordinator.XXXXXX.log)"
.venv/bin/path_coordinator --ros-args --params-file config/path_coordinator.yaml >"$log" 2>&1 &
node_pid=$!

stop_node() {
  if kill -0 "$node_pid" 2>/dev/null; then
    kill -INT "$node_pid" 2>/dev/null || true
    for _ in $(seq 1 50); do kill -0 "$node_pid" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$node_pid" 2>/dev/null; then
      echo "demo.sh: node did not stop on SIGINT; sending SIGTERM" >&2
      kill -TERM "$node_pid" 2>/dev/null || true
    fi
  fi
  wait "$node_pid" 2>/dev/null || true
}
trap stop_node EXIT

echo "demo.sh: path_coordinator started (pid $node_pid, ROS_DOMAIN_ID $ROS_DOMAIN_ID, log $log)"
status=0
.venv/bin/pathcoord_demo --timeout 60 "${args[@]}" || status=$?
stop_node
trap - EXIT
echo "demo.sh: node log:"
sed 's/^/  | /' "$log"
# The demo sends its obstacles' stamp (min_obstacles_stamp): its first tour must be planned
# among its obstacles, never in the world before them.
first_plan="$(grep -m1 'planning .* goals among' "$log" || true)"
if [ -n "$first_plan" ] && grep -q 'among 0 obstacles' <<<"$first_plan"; then
  echo "demo.sh: the first tour was planned among 0 obstacles" >&2
  [ "$status" = 0 ] && status=1
fi
rm -f "$log"
exit "$status"

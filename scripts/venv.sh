#!/usr/bin/env bash
# Create (if missing) and update the project's virtual environment at .venv in the repo root.
# Usage: scripts/venv.sh [requirements-file]   (default: requirements-dev.txt)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
req="${1:-requirements-dev.txt}"
py="${PYTHON:-python3}"
if [ ! -x "$root/.venv/bin/python" ]; then
  "$py" -m venv "$root/.venv"
fi
stamp="$root/.venv/.installed-$(basename "$req")"
if [ ! -f "$stamp" ] || [ "$root/$req" -nt "$stamp" ] || [ "$root/requirements.txt" -nt "$stamp" ] || [ "$root/requirements-interfaces.txt" -nt "$stamp" ] || [ "$root/setup.py" -nt "$stamp" ]; then
  "$root/.venv/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
  "$root/.venv/bin/python" -m pip install -q -r "$root/$req" -r "$root/requirements-interfaces.txt"
  "$root/.venv/bin/python" -m pip install -q --no-deps --no-build-isolation -e "$root"
  # Compile the numba kernels now (cache=True keeps them next to the sources), so that the
  # first plan does not pay the compilation (tens of seconds on a loaded 2-core machine).
  "$root/.venv/bin/python" "$root/scripts/warm_kernels.py" || echo "venv.sh: kernel warm-up failed (they compile at first use)" >&2
  touch "$stamp"
fi
# The typed interfaces (pathcoord_interfaces), built into .venv when they changed.
"$root/scripts/build_interfaces.sh"
# The editable install must see the package from anywhere (not only from the repo root).
if ! (cd / && "$root/.venv/bin/python" -c "import pathcoord_ros.core.coordinator.planner" >/dev/null 2>&1); then
  "$root/.venv/bin/python" -m pip install -q --no-deps --no-build-isolation -e "$root"
fi
# Compile the compiled TSP kernels once (numba caches them beside the sources), so that the
# first plan does not pay the compilation; a few seconds when the cache is already there.
"$root/.venv/bin/python" -c "from pathcoord_ros.core.tour.localsearch import warm_up; warm_up()"

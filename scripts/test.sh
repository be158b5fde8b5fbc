#!/usr/bin/env bash
# The project's test command: creates .venv if missing, then lint + the whole test suite.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/venv.sh" requirements-dev.txt
# Ray is optional for the product; the tests install it so that its executor is tested too.
"$root/scripts/venv.sh" requirements-ray.txt
cd "$root"
.venv/bin/ruff check pathcoord_ros test bench
# A private ROS domain, so that parallel runs on one machine do not hear each other.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 88) + 10 ))}"  # 10..97; test modules add 0..4 (<= 101)
export MPLBACKEND=Agg
exec .venv/bin/python -m pytest -q "$@"

#!/usr/bin/env bash
# The project's test command: creates .venv if missing, then lint + the whole test suite.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/venv.sh" requirements-dev.txt
# Ray is optional for the product; the tests install it so that its executor is tested too.
"$root/scripts/venv.sh" requirements-ray.txt
cd "$root"
.venv/bin/ruff check pathcoord_ros test bench
# ROS: the tests take domains of their own (domain_coordinator: never one another run holds)
# and keep the in-process node tests' discovery within the process (test/conftest.py), so
# runs at once on one machine, or beside a robot stack, never hear each other.
export MPLBACKEND=Agg
exec .venv/bin/python -m pytest -q "$@"

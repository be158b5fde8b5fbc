"""Compile (or load from numba's cache) every compiled kernel of pathcoord_ros once.

Run by scripts/venv.sh after installing, so that the first plan, CLI call or node start
does not pay the compilation (:func:`pathcoord_ros.core.coordinator.warmup.load_kernels`). Prints the
time it took.
"""

from __future__ import annotations

from pathcoord_ros.core.coordinator.warmup import load_kernels


def main() -> None:
    print(f"pathcoord_ros kernels ready in {load_kernels():.1f} s")


if __name__ == "__main__":
    main()

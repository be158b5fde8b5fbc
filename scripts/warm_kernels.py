"""Compile (or load from numba's cache) every compiled kernel of pathcoord_ros once.

Run by scripts/venv.sh after installing, so that the first plan, CLI call or node start
does not pay the compilation (:func:`pathcoord_ros.core.coordinator.warmup.load_kernels`). Prints the
time it took.
"""

from __future__ import annotations

from pathcoord_ros.core.coordinator.warmup import load_kernels


def main() -> None:
    import time

    from pathcoord_ros.core.tour.fleet_moves import warm_up as warm_fleet

    t = load_kernels()
    t0 = time.perf_counter()
    warm_fleet()  # the fleet search's moves: compiled here too, loaded on a fleet plan's first use
    print(f"pathcoord_ros kernels ready in {t + time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()

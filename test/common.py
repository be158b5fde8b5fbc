"""Paths the tests share: the repository's own data, never anything outside the tree."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Example scenes with their best-known pairwise lengths (``*.ref.json``).
SCENES = REPO / "data" / "scenes"
#: TSPLIB instances with their optimal tours.
TSPLIB = REPO / "data" / "tsplib"



def load_reference(name: str, package: str = "bench.reference"):
    """The pre-compilation numpy implementation ``bench/reference/<name>.py`` (kept to
    measure the compiled kernels against, in the benches and in the agreement tests), or
    another module of the repository's ``bench`` tree (``package="bench"``)."""
    import importlib
    import sys

    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    return importlib.import_module(f"{package}.{name}")

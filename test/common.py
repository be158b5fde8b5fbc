"""Paths the tests share: the repository's own data, never anything outside the tree."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Example scenes with their best-known pairwise lengths (``*.ref.json``).
SCENES = REPO / "data" / "scenes"
#: TSPLIB instances with their optimal tours.
TSPLIB = REPO / "data" / "tsplib"


def load_reference(name: str):
    """The pre-compilation numpy implementation ``bench/reference/<name>.py`` (kept to
    measure the compiled kernels against, in the benches and in the agreement tests)."""
    import importlib.util

    path = REPO / "bench" / "reference" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"pathcoord_reference_{name}", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod

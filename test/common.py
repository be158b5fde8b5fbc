"""Paths the tests share: the repository's own data, never anything outside the tree."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Example scenes with their best-known pairwise lengths (``*.ref.json``).
SCENES = REPO / "data" / "scenes"
#: TSPLIB instances with their optimal tours.
TSPLIB = REPO / "data" / "tsplib"

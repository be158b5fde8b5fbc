"""The tour search of an earlier commit, importable beside today's (hand-run benchmarks only).

``load(rev)`` writes ``pathcoord_ros/core/tour/{localsearch,tsp}.py`` (``load(rev, "fleet")``:
also ``fleet_moves.py`` and ``fleet.py``) as they were at git revision ``rev`` into
``bench/results/cache/prev_tour_<sha>/`` (git-ignored), with their package-relative imports
of the rest of the core made absolute, and imports them as one package:
``load(rev).polish(D, order, 'lk')`` is the earlier polish, compiled by numba beside the
current one, so that a benchmark measures both in ONE process, alternated.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "bench" / "results" / "cache"
FILES = ("localsearch.py", "tsp.py")
FLEET_FILES = (*FILES, "fleet_moves.py", "fleet.py")
BASE = "73a2107"
"""The commit whose tour search the lk branch replaced (main at the branch point)."""


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout


def load(rev: str = BASE, module: str = "tsp") -> ModuleType:
    """The ``tsp`` module of revision ``rev`` (its ``polish``, ``solve_tsp``, ...), or with
    ``module="fleet"`` its ``fleet`` module (``solve_fleet``, over that revision's tour
    search)."""
    files = FLEET_FILES if module == "fleet" else FILES
    sha = _git("rev-parse", "--short=12", rev).strip()
    name = f"prev_tour_{sha}"
    folder = CACHE / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "__init__.py").write_text("")
    for f in files:
        src = _git("show", f"{sha}:pathcoord_ros/core/tour/{f}")
        src = re.sub(r"^from \.\.(\w)", r"from pathcoord_ros.core.\1", src, flags=re.M)
        src = re.sub(r"^from \.hopfield", "from pathcoord_ros.core.tour.hopfield", src, flags=re.M)
        path = folder / f
        if not path.exists() or path.read_text() != src:
            path.write_text(src)
    if str(CACHE) not in sys.path:
        sys.path.insert(0, str(CACHE))
    return importlib.import_module(f"{name}.{module}")

"""What one plan produced (:class:`PlanResult`), as the CLI's JSON and summary.

The node and ``pathcoord plan`` both get a :class:`PlanResult` from
:func:`.planner.plan`; ``to_json`` is the ``pathcoord plan --json`` object of
docs/INTERFACE.md, ``summary`` the lines the CLI prints. ``records`` are the plan's stages
as typed records (:class:`StageRecord`), ``timing`` the seconds per stage as the JSON has
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..legs.leg import PairwiseResult
from ..tour.tour import Tour


@dataclass(frozen=True)
class StageRecord:
    """One stage of a plan: its name and the wall-clock seconds it took."""

    name: str
    seconds: float


@dataclass
class PlanResult:
    """Everything one plan produced; ``to_json`` gives the INTERFACE.md object."""

    goals: np.ndarray
    start: np.ndarray | None
    pair_lengths: np.ndarray
    pair_paths: dict[tuple[int, int], np.ndarray]
    tour: Tour
    timing: dict[str, float]
    pairwise: PairwiseResult
    verified: bool
    warnings: list[str] = field(default_factory=list)
    budget_hit: bool = False
    pair_computed: np.ndarray | None = None
    reuse: dict[str, Any] | None = None
    records: list[StageRecord] = field(default_factory=list)

    @property
    def computed(self) -> np.ndarray:
        """(n, n) bool: which goal pairs were planned (all of them unless the search was lazy)."""
        if self.pair_computed is not None:
            return self.pair_computed
        return np.ones(self.pair_lengths.shape, dtype=bool)

    @property
    def order(self) -> list[int]:
        """Visiting order of the goals (a permutation of 0..n-1)."""
        return list(self.tour.order)

    @property
    def tour_length(self) -> float:
        """Length of the tour (closed, or open without the return leg: ``tour.open``)."""
        return float(self.tour.length)

    @property
    def tour_path(self) -> np.ndarray:
        """The tour as points: first equal to last when closed, ending at the last goal
        visited when open."""
        return self.tour.path

    @property
    def open(self) -> bool:
        """The tour is open (no return leg)."""
        return bool(self.tour.open)

    def to_json(self) -> dict[str, Any]:
        """The ``pathcoord plan --json`` object (keys of docs/INTERFACE.md, plus details)."""
        n = len(self.goals)
        comp = self.computed
        L = self.pair_lengths
        lengths = [
            [float(L[i, j]) if comp[i, j] and math.isfinite(float(L[i, j])) else None for j in range(n)]
            for i in range(n)
        ]
        paths: dict[str, Any] = {}
        for i, j in zip(*np.nonzero(np.triu(comp, 1))):
            i, j = int(i), int(j)
            p = self.pair_paths.get((i, j))
            if p is not None:
                paths[f"{i}-{j}"] = np.asarray(p).tolist()
            elif math.isfinite(float(L[i, j])):  # a visible pair: the straight segment
                paths[f"{i}-{j}"] = [self.goals[i].tolist(), self.goals[j].tolist()]
        out: dict[str, Any] = {
            "goals": self.goals.tolist(),
            "pair_lengths": lengths,
            "pair_computed": comp.astype(bool).tolist(),
            "pair_paths": paths,
            "order": self.order,
            "tour_length": self.tour_length,
            "tour_path": np.asarray(self.tour_path).tolist(),
            "open": self.open,
            "leg_lengths": [float(x) for x in self.tour.leg_lengths],
            "timing": {k: round(float(v), 6) for k, v in self.timing.items()},
            "start": None if self.start is None else np.asarray(self.start).tolist(),
            "tsp": _jsonable(self.tour.stages),
            "pairwise": _jsonable(self.pairwise.stats),
            "verified": self.verified,
            "budget_hit": self.budget_hit,
            "warnings": list(self.warnings),
        }
        if self.reuse is not None:
            out["reuse"] = self.reuse
        return out

    def summary(self) -> str:
        """A short human-readable summary (what the CLI prints)."""
        st = self.tour.stages
        ps = self.pairwise.stats
        lz = ps.get("lazy")
        lines = [
            f"goals: {len(self.goals)}" + (("  (tour starts at the start position)" if self.open
                                            else "  (tour starts and ends at the start position)")
                                           if self.start is not None else ""),
            f"legs planned: {ps.get('pairs', 0)} of {ps.get('pairs_total', ps.get('pairs', 0))} pairs"
            f"  straight: {ps.get('straight', 0)}"
            f"  bent (MGA+RCA): {ps.get('bent', 0)}"
            f"  unreachable: {ps.get('unreachable', 0)}",
            f"search: {ps.get('mode', 'all')}"
            + (f" ({lz['rounds']} rounds, {lz['bent_planned']} of {ps.get('blocked', 0)} blocked legs planned)"
               if lz else "")
            + f", legs on {ps.get('executor', 'in-process')}",
            *([f"legs reused: {ps['reused']}  planned: {ps['planned']}  (blocked legs through the leg cache)"]
              if ps.get("reused") else []),
            f"order: {' '.join(str(i) for i in self.order)}",
            f"tour length: {self.tour_length:.9g}" + ("  (open: no return leg)" if self.open else ""),
        ]
        if st:
            raw = st.get("raw_length")
            parts = [f"solver {st.get('solver')}"]
            if raw is not None:
                parts.append(f"raw Hopfield {raw:.6g} ({'valid' if st.get('raw_valid') else 'invalid'})")
            elif st.get("raw_valid") is False:
                frac = st.get("raw_valid_fraction")
                parts.append("raw Hopfield state not a valid tour"
                             + (f" ({frac:.0%} of restarts valid)" if isinstance(frac, int | float) else ""))
            if isinstance(st.get("hopfield"), str) and st["hopfield"] != "ran":
                parts.append(f"hopfield {st['hopfield']}")
            if st.get("repaired_length") is not None:
                kind = st.get("initial", "hopfield")
                label = "repaired" if kind == "hopfield" else f"{kind} first tour"
                parts.append(f"{label} {st['repaired_length']:.6g}")
            if st.get("polished_length") is not None:
                parts.append(f"polished {st['polished_length']:.6g}")
            lines.append("tsp: " + ", ".join(parts))
        lines.append("timing: " + ", ".join(f"{k} {v:.3f}s" for k, v in self.timing.items()))
        lines.append(f"verified with python-fcl: {'yes' if self.verified else 'skipped'}")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def _jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (and nested containers) to plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj

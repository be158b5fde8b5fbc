"""What one plan produced (:class:`PlanResult`), as the CLI's JSON and summary.

The node and ``pathcoord plan`` both get a :class:`PlanResult` from
:func:`.planner.plan`; ``to_json`` is the ``pathcoord plan --json`` object of
docs/INTERFACE.md, ``summary`` the lines the CLI prints. ``records`` are the plan's stages
as typed records (:class:`StageRecord`), ``timing`` the seconds per stage as the JSON has
them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np

from ..legs.avoidance import PairPath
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
    legs: dict[tuple[int, int], PairPath] = field(default_factory=dict)   # the planned blocked goal legs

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

    def _pair_mask(self) -> np.ndarray:
        """(n, n) bool: the pairs whose length is reported (computed and reachable)."""
        return self.computed & np.isfinite(self.pair_lengths)

    def _small(self) -> dict[str, Any]:
        """Every key of the JSON object but the (n, n) matrices and the pair paths, JSON-ready."""
        out: dict[str, Any] = {
            "goals": self.goals.tolist(),
            "order": self.order,
            "tour_length": self.tour_length,
            "tour_path": np.asarray(self.tour_path).tolist(),
            "open": self.open,
            "leg_lengths": [float(x) for x in self.tour.leg_lengths],
            "timing": {k: round(float(v), 6) for k, v in self.timing.items()},
            "start": None if self.start is None else np.asarray(self.start).tolist(),
            "tsp": jsonable(self.tour.stages),
            "pairwise": jsonable(self.pairwise.stats),
            "verified": self.verified,
            "budget_hit": self.budget_hit,
            "warnings": list(self.warnings),
            "legs": self.leg_records(),
        }
        if self.reuse is not None:
            out["reuse"] = jsonable(self.reuse)
        return out

    def leg_records(self) -> dict[str, Any]:
        """``{"i-j": record}`` of every planned blocked leg between goals: its length,
        method, bends and certificate (``lower_bound``, ``gap_bound``; null where none
        was certified). Straight legs have no record (exact, ``gap_bound`` 0)."""
        return {f"{i}-{j}": jsonable(pp.record()) for (i, j), pp in sorted(self.legs.items())}

    def details(self) -> dict[str, Any]:
        """The small part of the result (what a ROS answer's ``details_json`` carries):
        timing, the TSP's stages, the pair statistics and the leg records, without the
        (n, n) matrices and paths."""
        small = self._small()
        return {k: small[k] for k in ("timing", "tsp", "pairwise", "legs", "verified", "open", "start",
                                      "budget_hit", "warnings")}

    def _paths(self) -> dict[str, np.ndarray]:
        """The pair paths the JSON carries: the computed pairs' paths, except straight
        legs (a computed pair without a path is the segment between its goals)."""
        comp = self.computed
        return {f"{i}-{j}": p for (i, j), p in sorted(self.pair_paths.items())
                if comp[i, j] and p is not None and len(p) > 2}

    def to_json(self) -> dict[str, Any]:
        """The ``pathcoord plan --json`` object (keys of docs/INTERFACE.md, plus details),
        as plain Python objects (:meth:`write_json` writes the same object, faster)."""
        L = np.where(self._pair_mask(), self.pair_lengths, np.nan)
        out = self._small()
        lengths = [[x if x == x else None for x in row] for row in L.tolist()]
        return {"goals": out.pop("goals"), "pair_lengths": lengths,
                "pair_computed": self.computed.astype(bool).tolist(),
                "pair_paths": {k: np.asarray(p).tolist() for k, p in self._paths().items()}, **out}

    def write_json(self, fh: TextIO, extra: dict[str, Any] | None = None,
                   timing: dict[str, float] | None = None) -> None:
        """Write :meth:`to_json`'s object (strict JSON, no NaN) to ``fh``, the (n, n)
        matrices row by row from their arrays (one C-encoded list per row), so that
        thousands of goals cost seconds and no Python object per pair; ``extra`` keys are
        added at the end (unless the object has them), ``timing`` entries into ``timing``."""
        small = add_extras(self._small(), extra, timing)
        L = np.where(self._pair_mask(), self.pair_lengths, np.nan)
        comp = self.computed.astype(bool)
        dumps = json.dumps
        fh.write('{"goals": ' + dumps(small.pop("goals"), allow_nan=False))
        fh.write(', "pair_lengths": [')
        for i in range(len(L)):
            fh.write((", " if i else "") + dumps(L[i].tolist()).replace("NaN", "null"))
        fh.write('], "pair_computed": [')
        for i in range(len(comp)):
            fh.write((", " if i else "") + dumps(comp[i].tolist()))
        fh.write('], "pair_paths": {')
        for k, (key, p) in enumerate(self._paths().items()):
            fh.write((", " if k else "") + dumps(key) + ": " + dumps(np.asarray(p).tolist(), allow_nan=False))
        fh.write("}")
        for key, v in small.items():
            fh.write(", " + dumps(key) + ": " + dumps(v, allow_nan=False))
        fh.write("}")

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


def add_extras(out: dict[str, Any], extra: dict[str, Any] | None, timing: dict[str, float] | None) -> dict[str, Any]:
    """``out`` (a result's JSON object) with the ``extra`` keys it lacks added (made
    :func:`jsonable`) and the ``timing`` entries merged into its ``timing``: what a
    ``write_json`` adds to its object."""
    if timing:
        out["timing"] = {**out.get("timing", {}), **{k: float(v) for k, v in timing.items()}}
    for k, v in (extra or {}).items():
        out.setdefault(k, jsonable(v))
    return out


def jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (and nested containers) to plain JSON types, non-finite
    floats to None (so that ``json.dump(..., allow_nan=False)`` writes strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj

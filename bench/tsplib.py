"""A small TSPLIB reader: .tsp instances, .opt.tour tours and bestSolutions.txt.

Distances follow TSPLIB's own definitions (Reinelt, "TSPLIB 95"), so that the published
optima apply: EUC_2D/EUC_3D nint(Euclidean), CEIL_2D ceil(Euclidean), ATT pseudo-Euclidean
(r = sqrt((dx^2 + dy^2)/10), t = nint(r), d = t + 1 if t < r else t), GEO (degrees.minutes
to radians with PI = 3.141592, RRR = 6378.388, d = (int)(RRR acos(...) + 1)) and EXPLICIT
matrices (FULL_MATRIX, UPPER_ROW, LOWER_ROW, UPPER_DIAG_ROW, LOWER_DIAG_ROW).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Instance", "distance_matrix", "read_best_solutions", "read_tour", "read_tsp"]


@dataclass
class Instance:
    """One TSPLIB instance: its header fields, coordinates (if any) and distance matrix."""

    name: str
    dimension: int
    edge_weight_type: str
    coords: np.ndarray | None
    D: np.ndarray
    header: dict[str, str] = field(default_factory=dict)


def _nint(x: np.ndarray) -> np.ndarray:
    """TSPLIB's nint: (int)(x + 0.5) for x >= 0."""
    return np.floor(x + 0.5)


def _geo_radians(x: np.ndarray) -> np.ndarray:
    """DDD.MM (degrees and minutes) to radians as TSPLIB does it (PI = 3.141592, truncation)."""
    pi = 3.141592
    deg = np.trunc(x)
    minutes = x - deg
    return pi * (deg + 5.0 * minutes / 3.0) / 180.0


def distance_matrix(coords: np.ndarray, edge_weight_type: str) -> np.ndarray:
    """Integer-valued (as float) TSPLIB distance matrix of ``coords`` for the given type."""
    c = np.asarray(coords, dtype=float)
    kind = edge_weight_type.upper()
    if kind in ("EUC_2D", "EUC_3D", "CEIL_2D"):
        diff = c[:, None, :] - c[None, :, :]
        r = np.sqrt((diff ** 2).sum(axis=2))
        D = np.ceil(r) if kind == "CEIL_2D" else _nint(r)
    elif kind == "ATT":
        diff = c[:, None, :2] - c[None, :, :2]
        r = np.sqrt((diff ** 2).sum(axis=2) / 10.0)
        t = _nint(r)
        D = np.where(t < r, t + 1.0, t)
    elif kind == "GEO":
        lat = _geo_radians(c[:, 0])
        lon = _geo_radians(c[:, 1])
        rrr = 6378.388
        q1 = np.cos(lon[:, None] - lon[None, :])
        q2 = np.cos(lat[:, None] - lat[None, :])
        q3 = np.cos(lat[:, None] + lat[None, :])
        arg = np.clip(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3), -1.0, 1.0)
        D = np.trunc(rrr * np.arccos(arg) + 1.0)
    else:
        raise ValueError(f"unsupported EDGE_WEIGHT_TYPE {edge_weight_type!r}")
    np.fill_diagonal(D, 0.0)
    return D


def _explicit(values: list[float], n: int, fmt: str) -> np.ndarray:
    fmt = fmt.upper()
    D = np.zeros((n, n))
    it = iter(values)
    if fmt == "FULL_MATRIX":
        return np.array(values[: n * n], dtype=float).reshape(n, n)
    for i in range(n):
        if fmt == "UPPER_ROW":
            js = range(i + 1, n)
        elif fmt == "LOWER_ROW":
            js = range(0, i)
        elif fmt == "UPPER_DIAG_ROW":
            js = range(i, n)
        elif fmt == "LOWER_DIAG_ROW":
            js = range(0, i + 1)
        else:
            raise ValueError(f"unsupported EDGE_WEIGHT_FORMAT {fmt!r}")
        for j in js:
            D[i, j] = D[j, i] = next(it)
    return D


def read_tsp(path: str | Path) -> Instance:
    """Read a symmetric TSPLIB .tsp file (coordinates or an explicit matrix)."""
    header: dict[str, str] = {}
    coords: list[list[float]] = []
    weights: list[float] = []
    section = None
    for raw in Path(path).read_text().splitlines():
        line = raw.strip()
        if not line:
            continue
        if line == "EOF":
            break
        first = line.split(":")[0].strip().upper()
        if first.endswith("_SECTION"):
            section = first
            continue
        if section is None or (":" in line and first.replace("_", "").isalpha()):
            if ":" in line:
                key, value = line.split(":", 1)
                header[key.strip().upper()] = value.strip()
                section = None
            continue
        parts = line.split()
        if section == "NODE_COORD_SECTION":
            coords.append([float(v) for v in parts[1:]])
        elif section == "EDGE_WEIGHT_SECTION":
            weights.extend(float(v) for v in parts)
    n = int(header["DIMENSION"])
    kind = header.get("EDGE_WEIGHT_TYPE", "EXPLICIT").upper()
    if kind == "EXPLICIT":
        D = _explicit(weights, n, header.get("EDGE_WEIGHT_FORMAT", "FULL_MATRIX"))
        xy = np.array(coords) if coords else None
    else:
        xy = np.array(coords, dtype=float)
        if xy.shape[0] != n:
            raise ValueError(f"{path}: DIMENSION {n} but {xy.shape[0]} coordinates")
        D = distance_matrix(xy, kind)
    name = header.get("NAME", Path(path).stem).removesuffix(".tsp")
    return Instance(name=name, dimension=n, edge_weight_type=kind,
                    coords=xy, D=D, header=header)


def read_tour(path: str | Path) -> list[int]:
    """Read a TSPLIB .tour file; returns 0-based node indices."""
    order: list[int] = []
    in_tour = False
    for raw in Path(path).read_text().splitlines():
        line = raw.strip()
        if line.startswith("TOUR_SECTION"):
            in_tour = True
            continue
        if not in_tour or not line:
            continue
        for tok in line.split():
            v = int(tok)
            if v == -1:
                return order
            order.append(v - 1)
    return order


def read_best_solutions(path: str | Path) -> dict[str, float]:
    """Parse 'name : value' lines of bestSolutions.txt."""
    out: dict[str, float] = {}
    for line in Path(path).read_text().splitlines():
        if ":" in line:
            name, value = line.split(":", 1)
            try:
                out[name.strip()] = float(value.split()[0])
            except (ValueError, IndexError):
                continue
    return out


def _selfcheck(folder: str | Path) -> None:  # pragma: no cover - hand-run
    """Print the length of every .opt.tour next to the known optimum."""
    folder = Path(folder)
    best = read_best_solutions(folder / "bestSolutions.txt")
    for tsp in sorted(folder.glob("*.tsp")):
        inst = read_tsp(tsp)
        tour_file = folder / (tsp.stem + ".opt.tour")
        line = f"{inst.name:12s} n={inst.dimension:4d} {inst.edge_weight_type:7s} best={best.get(inst.name)}"
        if tour_file.exists():
            o = read_tour(tour_file)
            ln = inst.D[o, np.roll(o, -1)].sum()
            line += f" opt.tour={ln:.0f}"
        print(line)


if __name__ == "__main__":  # pragma: no cover
    import sys

    _selfcheck(sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).resolve().parents[1] / "data" / "tsplib"))

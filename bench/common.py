"""Shared helpers of the hand-run benchmarks (never imported by the product or its tests).

* :func:`machine_stamp` / :func:`stamp_line`: which machine, when, which Python and numpy
  produced a table (every section of BENCHMARKS.md carries one);
* :func:`md_table`: a GitHub markdown table from rows of cells;
* :func:`run_isolated`: call ``module:function(**kwargs)`` in a fresh interpreter and get
  back its JSON result together with the child's peak resident memory (its own VmHWM)
  and CPU time (``wait4``), with a wall-clock timeout; that is how memory figures
  stay clean (one process per measurement, no allocator reuse between cases);
* :func:`timed`: wall and CPU time of a call, :func:`median`, JSON load/save under
  ``bench/results/``.

Matplotlib is configured for the Agg backend (no display needed) by :func:`pyplot`.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
SCENES = ROOT / "data" / "scenes"
TSPLIB = ROOT / "data" / "tsplib"

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


# ----------------------------------------------------------------------------- stamps
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _ram_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 1024 ** 2
    except OSError:
        pass
    return None


def core_fingerprint() -> str:
    """Short SHA-256 over the planning core's sources (every ``pathcoord_ros/core/**/*.py``,
    named by their path in the core): which code version a section measured (the tree may
    change between sections)."""
    import hashlib

    core = ROOT / "pathcoord_ros" / "core"
    h = hashlib.sha256()
    for p in sorted(core.rglob("*.py")):
        h.update(p.relative_to(core).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def machine_stamp() -> dict[str, Any]:
    """Machine (CPU model, logical cores usable by this process, RAM), UTC date, load
    average and the Python / numpy versions, as a JSON-able dict."""
    import numpy as np

    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 1
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    ram = _ram_gib()
    return {
        "core_sha": core_fingerprint(),
        "cpu": _cpu_model(),
        "cores": usable,
        "ram_gib": None if ram is None else round(ram, 1),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(terse=True),
        "load_avg": load,
    }


def stamp_line(stamp: dict[str, Any]) -> str:
    """One markdown line naming the machine and date of a section's measurements."""
    ram = "?" if stamp.get("ram_gib") is None else f"{stamp['ram_gib']:.0f} GiB RAM"
    load = stamp.get("load_avg")
    load_s = "" if not load else f", load average at start {load[0]:.2f}"
    return (f"*Measured {stamp['date']} on {stamp['cpu']}, {stamp['cores']} cores, {ram}; "
            f"Python {stamp['python']}, numpy {stamp['numpy']}, {stamp['platform']}{load_s}; "
            f"core sources sha256 {stamp.get('core_sha', '?')}"
            + (f" at the start, **{stamp['core_sha_end']} at the end: the core changed during this section**"
               if stamp.get("core_sha_end") not in (None, stamp.get("core_sha")) else "")
            + (f"; the section took {stamp['section_seconds'] / 60:.1f} min" if stamp.get("section_seconds") else "")
            + ".*")


# ----------------------------------------------------------------------------- tables
def md_table(headers: Sequence[str], rows: Iterable[Sequence[Any]], align: str | None = None) -> str:
    """A GitHub markdown table; ``align`` is one letter per column ('l', 'r', 'c')."""
    headers = [str(h) for h in headers]
    align = align or ("l" + "r" * (len(headers) - 1))
    sep = {"l": ":---", "r": "---:", "c": ":---:"}
    out = ["| " + " | ".join(headers) + " |",
           "|" + "|".join(sep.get(a, "---") for a in align) + "|"]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(out)


def fmt(x: Any, digits: int = 3, unit: str = "") -> str:
    """Compact number formatting for tables ('-' for None / NaN)."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x}{unit}"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "-")
    if v != 0 and (abs(v) >= 10 ** 5 or abs(v) < 10 ** -(digits)):
        return f"{v:.{digits - 1}e}{unit}"
    return f"{v:.{digits}g}{unit}" if abs(v) >= 1 else f"{v:.{digits}f}".rstrip("0").rstrip(".") + unit


def seconds(x: float | None) -> str:
    """Seconds with a unit that suits the magnitude."""
    if x is None or not math.isfinite(x):
        return "-"
    if x < 1e-3:
        return f"{x * 1e6:.0f} µs"
    if x < 1:
        return f"{x * 1e3:.1f} ms"
    return f"{x:.2f} s"


def mib(x: float | None) -> str:
    return "-" if x is None else f"{x:.0f} MiB"


# ----------------------------------------------------------------------------- timing
def median(xs: Iterable[float]) -> float:
    xs = [float(x) for x in xs]
    return statistics.median(xs) if xs else float("nan")


def timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """``(result, wall s, cpu s)`` of one call (CPU time of this process, all threads)."""
    w0, c0 = time.perf_counter(), time.process_time()
    res = fn()
    return res, time.perf_counter() - w0, time.process_time() - c0


def self_max_rss_mib() -> float:
    """Peak resident set size of this process so far [MiB] (Linux: ru_maxrss is KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class WarningLog:
    """Context manager that records warnings (message and place) instead of printing them."""

    def __enter__(self) -> WarningLog:
        self._cm = warnings.catch_warnings(record=True)
        self.records = self._cm.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc: Any) -> None:
        self._cm.__exit__(*exc)

    def summary(self) -> list[str]:
        seen: dict[str, int] = {}
        for w in self.records:
            key = f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})"
            seen[key] = seen.get(key, 0) + 1
        return [f"{k} x{n}" for k, n in seen.items()]


# ----------------------------------------------------------------------------- older trees
#: Where the modules of the core's rooms (issue 18) were before: a benchmark's child that
#: imports the new names can run an older tree (``git archive`` of an earlier commit).
OLD_LAYOUT: dict[str, tuple[str, ...]] = {
    "pathcoord_ros.core.base.errors": ("pathcoord_ros.core.errors",),
    "pathcoord_ros.core.base.params": ("pathcoord_ros.core.params",),
    "pathcoord_ros.core.base.progress": ("pathcoord_ros.core.progress",),
    "pathcoord_ros.core.world.geometry": ("pathcoord_ros.core.geometry",),
    "pathcoord_ros.core.world.world": ("pathcoord_ros.core.world",),
    "pathcoord_ros.core.world.spatial": ("pathcoord_ros.core.spatial",),
    "pathcoord_ros.core.world.seams": ("pathcoord_ros.core.seams",),
    "pathcoord_ros.core.world.mesh": ("pathcoord_ros.core.mesh",),
    "pathcoord_ros.core.world.scene": ("pathcoord_ros.core.scene",),
    "pathcoord_ros.core.legs.vgraph": ("pathcoord_ros.core.vgraph",),
    "pathcoord_ros.core.legs.rca": ("pathcoord_ros.core.rca",),
    "pathcoord_ros.core.legs.mga": ("pathcoord_ros.core.mga",),
    "pathcoord_ros.core.legs.avoidance": ("pathcoord_ros.core.pairwise",),
    "pathcoord_ros.core.legs.leg": ("pathcoord_ros.core.legs", "pathcoord_ros.core.pairwise"),
    "pathcoord_ros.core.legs.cache": ("pathcoord_ros.core.legcache",),
    "pathcoord_ros.core.legs.executor": ("pathcoord_ros.core.executor",),
    "pathcoord_ros.core.tour.hopfield": ("pathcoord_ros.core.hopfield",),
    "pathcoord_ros.core.tour.tsp": ("pathcoord_ros.core.tsp",),
    "pathcoord_ros.core.tour.localsearch": ("pathcoord_ros.core.localsearch",),
    "pathcoord_ros.core.tour.tour": ("pathcoord_ros.core.tour",),
    "pathcoord_ros.core.coordinator.lazy": ("pathcoord_ros.core.lazy",),
    "pathcoord_ros.core.coordinator.planner": ("pathcoord_ros.core.planner",),
    "pathcoord_ros.core.coordinator.verify": ("pathcoord_ros.core.verify",),
    "pathcoord_ros.core.coordinator.warmup": ("pathcoord_ros.core.warmup",),
}

#: Source that, run first in a child interpreter whose ``pathcoord_ros`` is an older tree
#: (no ``core.base``), makes the new module names lead to the old modules; in a tree with
#: the rooms it does nothing.
LAYOUT_SHIM = r"""
import importlib as _il, importlib.util as _ilu, sys as _sys, types as _types
if _ilu.find_spec("pathcoord_ros") is not None and _ilu.find_spec("pathcoord_ros.core.base") is None:
    _olds = {old}
    for _n in sorted({{o for v in _olds.values() for o in v}}):
        try:
            _il.import_module(_n)                # the old package, its imports bound
        except ModuleNotFoundError as _e:        # a module the older tree does not have yet
            if _e.name != _n:
                raise
    def _alias(name, olds):
        m = _types.ModuleType(name)
        m.__path__ = []
        srcs = [_sys.modules[o] for o in olds if o in _sys.modules]
        def _ga(attr, _name=name, _srcs=srcs):
            if _name + "." + attr in _sys.modules:
                return _sys.modules[_name + "." + attr]
            for s in _srcs:
                if hasattr(s, attr):
                    return getattr(s, attr)
            raise AttributeError(attr)
        m.__getattr__ = _ga
        return m
    _rooms = {{n.rsplit(".", 1)[0] for n in _olds}}
    for _r in sorted(_rooms):
        _sys.modules[_r] = _alias(_r, [_r] if _r in _sys.modules else [])
    for _new, _o in _olds.items():
        if any(o in _sys.modules for o in _o):   # else its import fails, as in that tree
            _sys.modules[_new] = _alias(_new, _o)
"""


def layout_shim() -> str:
    """:data:`LAYOUT_SHIM` with :data:`OLD_LAYOUT` filled in (ready to prepend to a child's source)."""
    return LAYOUT_SHIM.format(old=repr(OLD_LAYOUT))


# ----------------------------------------------------------------------------- isolation
def run_child_script(source: str, root: str, job: dict[str, Any], timeout: float) -> dict[str, Any]:
    """Run the Python ``source`` (with ``{root}`` formatted in) in a fresh interpreter in
    ``root`` with the JSON ``job`` as its argument; returns the object it prints after
    ``RESULT``, or ``{"error": ...}`` (the timeout, or the last line of its stderr). The
    side-by-side benchmarks' way to import the package from another tree (a ``git
    archive`` of an earlier commit) as from this one."""
    try:
        r = subprocess.run([sys.executable, "-c", layout_shim() + source.format(root=root), json.dumps(job)], cwd=root,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    for line in r.stdout.splitlines():
        if line.startswith("RESULT"):
            return json.loads(line[6:])
    return {"error": (r.stderr.strip().splitlines() or ["no output"])[-1][:300]}


_CHILD = r"""
import importlib, json, resource, sys, time
sys.path.insert(0, {root!r})
mod, fn = {target!r}.split(":")
kwargs = json.loads(open(sys.argv[1]).read())
w0, c0 = time.perf_counter(), time.process_time()
res = getattr(importlib.import_module(mod), fn)(**kwargs)
hwm = None
for line in open("/proc/self/status"):
    if line.startswith("VmHWM:"):
        hwm = int(line.split()[1]) / 1024.0
out = {{"result": res, "child_wall_s": time.perf_counter() - w0, "child_cpu_s": time.process_time() - c0,
        "vm_hwm_mib": hwm}}
with open(sys.argv[2], "w") as f:
    json.dump(out, f, default=float)
"""


def run_isolated(target: str, kwargs: dict[str, Any] | None = None, timeout: float | None = None,
                 quiet_stderr: bool = True) -> dict[str, Any]:
    """Run ``target`` ("package.module:function") with ``kwargs`` in a fresh interpreter.

    Returns ``{"ok", "result", "max_rss_mib", "wall_s", "cpu_s", "returncode", "timed_out",
    "stderr_tail"}``. ``max_rss_mib`` is the child's own peak resident set, ``VmHWM`` of
    /proc/self/status read by the child at its end: unlike ``ru_maxrss`` (kept as
    ``rusage_max_rss_mib``) it does not include the parent's RSS at fork time, which Linux
    carries over into the child's ``ru_maxrss`` across ``exec``. ``cpu_s`` (user + system)
    comes from ``wait4`` on the child, so it is the child's own, whatever else runs.
    The function's return value must be JSON-serialisable. A child still running after
    ``timeout`` seconds is killed (its process group) and reported ``timed_out``.
    """
    with tempfile.TemporaryDirectory(prefix="pcbench_") as tmp:
        kin, kout, kerr = Path(tmp, "in.json"), Path(tmp, "out.json"), Path(tmp, "err.txt")
        kin.write_text(json.dumps(kwargs or {}))
        code = _CHILD.format(root=str(ROOT), target=target)
        env = dict(os.environ, MPLBACKEND="Agg", PYTHONHASHSEED="0")
        with open(kerr, "w") as ferr:
            t0 = time.perf_counter()
            proc = subprocess.Popen([sys.executable, "-c", code, str(kin), str(kout)], cwd=str(ROOT),
                                    stdout=subprocess.DEVNULL, stderr=ferr, env=env, start_new_session=True)
            timed_out = False
            while True:
                pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
                if pid:
                    break
                if timeout is not None and time.perf_counter() - t0 > timeout:
                    timed_out = True
                    try:
                        os.killpg(proc.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    pid, status, ru = os.wait4(proc.pid, 0)
                    break
                time.sleep(0.02)
            wall = time.perf_counter() - t0
            proc.returncode = os.waitstatus_to_exitcode(status)
        err = kerr.read_text(errors="replace")
        err_lines = [ln for ln in err.splitlines() if "nanobind" not in ln and "leaked" not in ln]
        out: dict[str, Any] = {
            "ok": False, "result": None, "returncode": proc.returncode, "timed_out": timed_out,
            "max_rss_mib": None, "rusage_max_rss_mib": ru.ru_maxrss / 1024.0, "wall_s": wall,
            "cpu_s": ru.ru_utime + ru.ru_stime,
            "stderr_tail": "\n".join(err_lines[-15:]),
        }
        if kout.exists() and not timed_out:
            data = json.loads(kout.read_text())
            out.update(ok=True, result=data["result"], child_wall_s=data["child_wall_s"],
                       child_cpu_s=data["child_cpu_s"],
                       max_rss_mib=data["vm_hwm_mib"] if data["vm_hwm_mib"] is not None else out["rusage_max_rss_mib"])
        if not quiet_stderr and out["stderr_tail"]:
            print(out["stderr_tail"], file=sys.stderr)
        return out


def baseline_rss_mib() -> float:
    """Peak RSS of a child that only imports numpy, scipy and the planning core: the floor
    under every per-process memory figure."""
    r = run_isolated("bench.common:_import_core", {})
    return r["max_rss_mib"]


def _import_core() -> int:
    import numpy  # noqa: F401
    import scipy.sparse.csgraph  # noqa: F401

    import pathcoord_ros.core.coordinator.planner  # noqa: F401
    import pathcoord_ros.core.legs.avoidance  # noqa: F401
    return 0


# ----------------------------------------------------------------------------- results
def results_path(name: str) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    return RESULTS / name


def save_json(name: str, data: Any) -> Path:
    """Write ``data`` to ``bench/results/<name>`` (non-finite floats become null)."""
    p = results_path(name)
    p.write_text(json.dumps(_clean(data), indent=1))
    return p


def load_json(name: str) -> Any | None:
    p = RESULTS / name
    return json.loads(p.read_text()) if p.exists() else None


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if hasattr(x, "tolist"):
        return _clean(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def log(msg: str) -> None:
    """Progress line on stderr (keeps stdout for tables)."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def ompl_length_problem(lo: Sequence[float], hi: Sequence[float], p: Sequence[float], q: Sequence[float],
                        valid: Callable[[Any], bool], planner: str,
                        motion_validator: Callable[[Any], Any] | None = None) -> tuple[Any, list[Any]]:
    """An OMPL ``SimpleSetup`` in the box ``[lo, hi]`` of R^3 from ``p`` to ``q``, minimising
    path length with the planner class ``planner`` (``ompl.geometric``'s name): state
    validity ``valid(state)``, and ``motion_validator(si)`` (a ``MotionValidator`` subclass)
    in place of OMPL's discrete checker when given. Returns ``(ss, keep)``: ``keep`` holds
    every object C++ refers to, which must outlive the solve. OMPL's seed must be set by the
    caller before this (it must precede every other OMPL object)."""
    from ompl import base as ob
    from ompl import geometric as og

    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for d in range(3):
        bounds.setLow(d, float(lo[d]))
        bounds.setHigh(d, float(hi[d]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    ss.setStateValidityChecker(valid)
    keep: list[Any] = [space, bounds, ss]
    if motion_validator is not None:
        mv = motion_validator(si)
        si.setMotionValidator(mv)
        keep.append(mv)
    st, gl = space.allocState(), space.allocState()
    for d in range(3):
        st[d], gl[d] = float(p[d]), float(q[d])
    ss.setStartAndGoalStates(st, gl)
    obj = ob.PathLengthOptimizationObjective(si)
    ss.setOptimizationObjective(obj)
    pl = getattr(og, planner)(si)
    ss.setPlanner(pl)
    keep += [st, gl, obj, pl]
    return ss, keep


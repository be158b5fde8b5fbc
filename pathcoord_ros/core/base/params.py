"""One table of the planner's parameters, shared by the ROS node and the command line.

Each parameter has a dotted name (the node declares it under that name, so a
``--params-file`` YAML may nest it: ``mga: {population: 20}``), a type, a default, a
range and a description. The defaults are the paper's wherever the paper gives one
(MGA: population 20, 10 generations, p_c 0.7, p_m 0.02; Hopfield: A=B=50, C=20, D=50,
u0=0.02, n=15, tau=1). ``Params`` is an immutable, validated mapping over the table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from .errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from .config import Config

C = TypeVar("C", bound="Config")


@dataclass(frozen=True)
class ParamSpec:
    """Definition of one parameter: name, type, default, range and meaning."""

    name: str
    type: type
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    node_only: bool = False

    def validate(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type, or raise ParameterError."""
        v = value
        if self.type is bool:
            if isinstance(v, str):
                low = v.strip().lower()
                if low in ("true", "1", "yes", "on"):
                    v = True
                elif low in ("false", "0", "no", "off"):
                    v = False
            if not isinstance(v, bool):
                raise ParameterError(f"parameter {self.name!r} must be true or false, got {value!r}")
            return v
        if self.type is int:
            if isinstance(v, str):
                try:
                    v = int(v.strip())
                except ValueError:
                    raise ParameterError(f"parameter {self.name!r} must be an integer, got {value!r}") from None
            if isinstance(v, bool) or not isinstance(v, int):
                if isinstance(v, float) and v.is_integer():
                    v = int(v)
                else:
                    raise ParameterError(f"parameter {self.name!r} must be an integer, got {value!r}")
        elif self.type is float:
            if isinstance(v, str):
                try:
                    v = float(v.strip())
                except ValueError:
                    raise ParameterError(f"parameter {self.name!r} must be a number, got {value!r}") from None
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ParameterError(f"parameter {self.name!r} must be a number, got {value!r}")
            v = float(v)
            if not math.isfinite(v):
                raise ParameterError(f"parameter {self.name!r} must be finite, got {value!r}")
        elif self.type is str:
            if not isinstance(v, str):
                raise ParameterError(f"parameter {self.name!r} must be a string, got {value!r}")
            if self.choices is not None and v not in self.choices:
                raise ParameterError(
                    f"parameter {self.name!r} must be one of {', '.join(self.choices)}; got {value!r}"
                )
            if self.name == "frame_id" and not v:
                raise ParameterError("parameter 'frame_id' must not be empty")
            return v
        if self.low is not None and v < self.low:
            raise ParameterError(f"parameter {self.name!r} = {v!r} is below its minimum {self.low!r}")
        if self.high is not None and v > self.high:
            raise ParameterError(f"parameter {self.name!r} = {v!r} is above its maximum {self.high!r}")
        return v


_I = int
_F = float

PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("frame_id", str, "map", "Frame of obstacles, goals and the published tour "
              "(read-only in the node: fixed at start-up)."),
    ParamSpec("robot_radius", _F, 0.0,
              "Configuration-space growth [m]: obstacles are grown so that they contain their "
              "Minkowski sum with a ball of this radius.", 0.0, 100.0),
    # --- modified Genetic Algorithm (paper, section 3) ---
    ParamSpec("mga.population", _I, 20, "MGA population size (paper: 20).", 2, 2000),
    ParamSpec("mga.generations", _I, 10, "MGA maximum number of generations (paper: 10).", 0, 100000),
    ParamSpec("mga.crossover_probability", _F, 0.7, "MGA one-point crossover probability (paper: 0.7).",
              0.0, 1.0),
    ParamSpec("mga.mutation_probability", _F, 0.02, "MGA per-bit mutation probability (paper: 0.02).",
              0.0, 1.0),
    ParamSpec("mga.seed", _I, 0, "Seed of the MGA's random generator (reproducible runs).", 0, 2**31 - 1),
    ParamSpec("mga.elitism", _I, 1,
              "Number of best chromosomes copied unchanged into the next generation; >= 1 is the "
              "modification that makes the MGA converge in probability to the global optimum.", 0, 100),
    ParamSpec("mga.d_fitness", _F, 0.0,
              "D_fitness of fitness = D_fitness / D_RCA x 100 %; 0 means the straight-line distance "
              "between the two goals (a lower bound, so fitness <= 100 %).", 0.0, 1e12),
    ParamSpec("mga.seed_from_vgraph", bool, True,
              "Seed the first generation from a visibility-graph search over edge sample points "
              "(false: the paper's plain random first generation)."),
    ParamSpec("mga.prune_ellipsoid", bool, True,
              "Keep as candidate edges only those that can lie on a path shorter than the best "
              "known feasible one (the ellipsoid with the two goals as foci)."),
    ParamSpec("mga.local_search", bool, True,
              "Repair operators on the elite: swap an edge clamped at a vertex for its neighbours, "
              "drop edges whose node is slack, add edges the path cuts."),
    ParamSpec("mga.decoding", str, "best",
              "How a chromosome's edges are ordered: 'guide' (the paper's: by their position along "
              "the guide path, the best seed's, so only in the seed's order) or 'best' (also by cheapest "
              "insertion of each edge's one-bend point between the two goals, which no seed decides; "
              "the shorter collision-free of the two orders is kept).", choices=("guide", "best")),
    ParamSpec("mga.initial_density", _F, 0.25,
              "Probability of a 1-bit in a random first-generation chromosome (the paper's "
              "Table 1 has about 2.6 of 12 bits set).", 0.0, 1.0),
    ParamSpec("pairwise.method", str, "mga",
              "Edge selection per blocked pair: 'mga' (the paper's), or 'exhaustive' (all edge "
              "subsets up to pairwise.exhaustive_max_edges; small scenes only).",
              choices=("mga", "exhaustive")),
    ParamSpec("pairwise.exhaustive_max_edges", _I, 3,
              "Largest number of edges per path tried by the exhaustive search.", 1, 6),
    ParamSpec("pairwise.repair_rounds", _I, 4,
              "Where a seed's RCA path cuts an obstacle, that obstacle's edge with the shortest "
              "detour is inserted into the seed's edge sequence and the sequence compensated again, "
              "up to this many times (0: colliding seeds are dropped, as before).", 0, 50),
    ParamSpec("pairwise.certify", bool, False,
              "Certify every bent leg: a lower bound of its shortest path from a relaxed graph over "
              "the edges inside its ellipsoid, refined where the bound's path goes (lower_bound and "
              "gap_bound in the leg records; a shorter route it finds becomes the leg). Costs about "
              "as much as the leg again, or more."),
    ParamSpec("pairwise.certify_gap", _F, 1e-3,
              "The certificate stops refining once the leg is within this fraction of its bound.",
              0.0, 1.0),
    ParamSpec("pairwise.certify_rounds", _I, 8,
              "Most refinement rounds of a leg's certificate.", 0, 100),
    ParamSpec("pairwise.exact_clearance", bool, True,
              "With a robot radius: each bent leg found among the grown obstacles is tightened against "
              "the TRUE rounded obstacles (exact segment-to-piece distance >= robot_radius), so that "
              "no corner bevel of the growth keeps it farther than it needs (core/world/clearance.py)."),
    ParamSpec("vgraph.samples_per_edge", _I, 7,
              "Interior sample points per obstacle edge in each leg's seeding visibility graph (the "
              "graph covers only the edges inside the leg's ellipsoid).", 0, 50),
    ParamSpec("vgraph.min_spacing", _F, 0.005,
              "Interior samples on an edge stay at least this fraction of the scene's diagonal apart "
              "(short edges get fewer: the growth's bevel edges none); 0: every edge gets "
              "vgraph.samples_per_edge. 0.02 made the graph rank the wrong homotopy class first on "
              "dense clutter; 0.005 keeps every dense leg within 0.1 % at a third of 0's time "
              "among mesh walls.", 0.0, 1.0),
    ParamSpec("vgraph.max_nodes", _I, 4000,
              "Most obstacle nodes of one leg's seeding graph: its samples are thinned above this "
              "(the vertices kept; its cost grows with the square of the node count).", 10, 10**6),
    ParamSpec("vgraph.via_slack", _F, 0.1,
              "Seed the MGA also with the best graph path through every node whose detour is "
              "within this fraction of the best graph path (other homotopy classes).", 0.0, 10.0),
    ParamSpec("vgraph.via_paths", _I, 48, "Most distinct via-node graph paths compensated as seeds.",
              1, 10000),
    ParamSpec("vgraph.prepare_min_legs", _I, 3,
              "No effect since every leg has its own seeding graph (link tests shared between the "
              "legs of a scene); kept so that parameter files that set it stay valid.",
              0, 10**6),
    # --- Recursive Compensation Algorithm (paper, section 2) ---
    ParamSpec("rca.tolerance", _F, 1e-12,
              "RCA stops when no node moves more than this (relative to the scene size).", 0.0, 1.0),
    ParamSpec("rca.max_iterations", _I, 2000, "Maximum number of RCA compensation sweeps.", 1, 10**7),
    ParamSpec("rca.accelerate", bool, True,
              "Accelerate RCA with safeguarded Newton steps on the same objective (same limit, "
              "quadratic instead of linear convergence)."),
    # --- Hopfield-Tank TSP (paper, ref. [9]) ---
    ParamSpec("hopfield.A", _F, 50.0, "Hopfield row penalty A (paper: 50).", 0.0, 1e6),
    ParamSpec("hopfield.B", _F, 50.0, "Hopfield column penalty B (paper: 50).", 0.0, 1e6),
    ParamSpec("hopfield.C", _F, 20.0, "Hopfield global count penalty C (paper: 20).", 0.0, 1e6),
    ParamSpec("hopfield.D", _F, 50.0, "Hopfield tour length weight D (paper: 50).", 0.0, 1e6),
    ParamSpec("hopfield.u0", _F, 0.02, "Hopfield gain u0 of V = (1 + tanh(u/u0))/2 (paper: 0.02).",
              1e-9, 1e3),
    ParamSpec("hopfield.n", _F, 15.0, "Hopfield 'n' of the C term (paper: 15).", 0.0, 1e6),
    ParamSpec("hopfield.tau", _F, 1.0, "Hopfield time constant tau (paper: 1).", 1e-9, 1e6),
    ParamSpec("hopfield.dt", _F, 1e-5, "Hopfield Euler integration step.", 1e-12, 1.0),
    ParamSpec("hopfield.steps", _I, 1000, "Maximum Hopfield integration steps per run.", 1, 10**7),
    ParamSpec("hopfield.restarts", _I, 8, "Hopfield runs in one batch (different initial states).", 1, 1000),
    ParamSpec("hopfield.seed", _I, 0, "Seed of the Hopfield initial noise.", 0, 2**31 - 1),
    ParamSpec("tsp.solver", str, "hopfield",
              "TSP strategy: 'hopfield' (the paper's), 'held_karp' (exact, n <= 13), 'nearest' "
              "(nearest neighbour).", choices=("hopfield", "held_karp", "nearest")),
    ParamSpec("tsp.polish", str, "lk",
              "Local search after decoding: 'none', '2opt', 'oropt' (2-opt + Or-opt), 'or3' "
              "(2-opt + Or-opt + double-bridge kicks, iterated), 'lk' ('or3' with a Lin-Kernighan "
              "move).", choices=("none", "2opt", "oropt", "or3", "lk")),
    ParamSpec("tsp.exact_below", _I, 0,
              "Solve tours with at most this many nodes exactly (Held-Karp) instead; 0 = never.", 0, 13),
    ParamSpec("tsp.hopfield_max_goals", _I, 400,
              "Run the Hopfield network (m^2 neurons, m^3 work per step) only up to this many "
              "tour nodes; above, the first tour is the greedy-edge one (the answer's tsp stages "
              "say so). Measured: the network's capped run stays under ~0.5 s up to ~400.",
              0, 5000),
    ParamSpec("tsp.hopfield_max_time", _F, 1.0,
              "Most seconds the Hopfield network may run; its state is then decoded as it is.",
              0.0, 1e6),
    ParamSpec("tsp.neighbours", _I, 10,
              "Neighbour-list length of the polish: moves try the k nearest nodes (under the "
              "pair lengths) of a node; a final sweep tries all.", 2, 200),
    ParamSpec("tsp.kicks", _I, 0,
              "Double-bridge kicks of the 'or3' iterated local search; 0 = by the tour's size "
              "(100 per node, 1000 to 100000; it also stops after 30 per node without a gain).",
              0, 10**7),
    ParamSpec("tsp.warm_start", bool, True,
              "Replanning (the node's next request, 'pathcoord plan --reuse'): start the tour "
              "search from the previous plan's tour (goals no longer there left out, new ones "
              "inserted where cheapest) and polish it, instead of a fresh Hopfield search. The "
              "tour then changes only where the change asks it to; false: every plan searches "
              "from scratch."),
    ParamSpec("tour.open", bool, False,
              "Open tour: no return leg. The TSP optimises the open path, from the start when "
              "there is one, else between two free end goals; tour, order and leg lengths end at "
              "the last goal visited."),
    ParamSpec("planning.time_budget", _F, 60.0, "Wall-clock budget of one plan [s]; 0 = unlimited.",
              0.0, 1e6),
    ParamSpec("planning.max_goals", _I, 3000,
              "Most goals one plan accepts; a longer goal list is refused at once (an input "
              "error naming the count) instead of running out of memory. Measured: the n x n "
              "pair-length JSON alone takes ~0.4 GB at 2000 goals and ~2 GB at 5000.", 1, 10**6),
    ParamSpec("planning.verify", bool, True,
              "Check every final path with python-fcl against the original (un-grown) obstacles."),
    # --- meshes (core/mesh.py) ---
    ParamSpec("mesh.decomposition", str, "auto",
              "How a mesh obstacle becomes convex pieces: 'auto' (connected components; convex ones "
              "exactly, non-convex solids decomposed by CoACD, flat polygons as thin walls), "
              "'components' (components only, non-convex ones as their hulls), 'hull' (the convex "
              "hull of the whole mesh).", choices=("auto", "components", "hull")),
    ParamSpec("mesh.decomposition_budget", _F, 300.0,
              "Wall-clock budget of decomposing one mesh obstacle [s] (its own, apart from "
              "planning.time_budget: it runs once per mesh, then the cache answers); past it the "
              "obstacle is refused with an error naming it; 0 = unlimited.", 0.0, 1e6),
    ParamSpec("mesh.cache_dir", str, "",
              "Directory of the on-disk cache of mesh pieces (keyed by the mesh's content and the "
              "settings); empty: the user's cache directory (~/.cache/pathcoord_ros/meshes)."),
    ParamSpec("planning.pairs", str, "lazy",
              "Which legs to plan: 'lazy' (lower bounds for every pair, exact legs only where the "
              "tour search needs them) or 'all' (every pair; CLI --all-pairs).", choices=("lazy", "all")),
    ParamSpec("planning.lazy_candidates", _I, 5,
              "Lazy search: the blocked legs to each goal's this many nearest goals (under the lower "
              "bound) are planned in the first round.", 0, 1000),
    ParamSpec("planning.workers", _I, 0,
              "Processes (or Ray actors) that plan legs in parallel; 0 = the machine's cores, "
              "1 = in this process. The answer does not depend on it.", 0, 4096),
    ParamSpec("planning.executor", str, "local",
              "Where legs are planned: 'local' (this machine) or 'ray' (a Ray cluster; needs the "
              "optional package ray, requirements-ray.txt).", choices=("local", "ray")),
    ParamSpec("planning.ray_address", str, "",
              "Ray cluster to join with planning.executor ray ('auto', 'ray://head:10001', ...); "
              "'' = start a local Ray instance (or reuse this process's)."),
    # --- node only ---
    ParamSpec("obstacles_transient_local", bool, True,
              "Subscribe to 'obstacles' with transient-local (latched) durability; a volatile publisher "
              "then does not match. Read-only in the node (fixed at start-up).", node_only=True),
    ParamSpec("failure_dir", str, "~/.ros/pathcoord_failures",
              "Directory where the node saves, as a scene YAML file, every plan whose tour failed "
              "the independent fcl check (a planner bug), for a regression test; '' = do not save.",
              node_only=True),
    ParamSpec("budget_grace", _F, 0.5,
              "Seconds past planning.time_budget after which the node stops an overrunning plan by "
              "force (should a planning stage not check the deadline in time); 0 = never.",
              0.0, 1e6, node_only=True),
    ParamSpec("start_timeout", _F, 0.0,
              "Seconds after its arrival after which a start (or a rejected start) is forgotten: "
              "plans are then made without a start until a new one arrives; 0 = never.",
              0.0, 1e9, node_only=True),
    ParamSpec("obstacles_wait", _F, 5.0,
              "Seconds a plan_tour / compute_tour request with a non-zero min_obstacles_stamp waits "
              "for an obstacles message stamped at or after it (then STALE_OBSTACLES); the wait ends "
              "as soon as such a message has been taken in.", 0.0, 3600.0, node_only=True),
    ParamSpec("preempt", bool, False,
              "A compute_tour goal that arrives while a plan runs replaces it (the running plan ends "
              "CANCELED) instead of being rejected at goal time (Nav2's preemption).", node_only=True),
)

SPECS: dict[str, ParamSpec] = {s.name: s for s in PARAM_SPECS}


class Params(Mapping[str, Any]):
    """An immutable, validated set of all parameters (defaults where not given)."""

    __slots__ = ("_values", "_configs")

    def __init__(self, values: Mapping[str, Any] | None = None) -> None:
        merged = {s.name: s.default for s in PARAM_SPECS}
        for key, value in (values or {}).items():
            spec = SPECS.get(key)
            if spec is None:
                raise ParameterError(f"unknown parameter {key!r}")
            merged[key] = spec.validate(value)
        self._values = merged
        self._configs: dict[type, Any] = {}

    def __getitem__(self, key: str) -> Any:
        return self._values[key]

    def __iter__(self):
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def config(self, cls: type[C]) -> C:
        """The typed config ``cls`` (a :class:`.config.Config`) of these values, built on
        first use and kept (the values never change)."""
        c = self._configs.get(cls)
        if c is None:
            c = self._configs[cls] = cls.from_values(self)
        return c

    def replace(self, **changes: Any) -> Params:
        """A copy with some values changed; keys may use ``__`` for ``.`` (``mga__seed=3``)."""
        vals = dict(self._values)
        vals.update({k.replace("__", "."): v for k, v in changes.items()})
        return Params(vals)

    def with_values(self, changes: Mapping[str, Any]) -> Params:
        """A copy with the dotted-name values of ``changes`` applied (validated)."""
        vals = dict(self._values)
        vals.update(changes)
        return Params(vals)

    def group(self, prefix: str) -> dict[str, Any]:
        """The values under ``prefix.`` with the prefix stripped (``group('mga')['population']``)."""
        p = prefix + "."
        return {k[len(p):]: v for k, v in self._values.items() if k.startswith(p)}

    def __repr__(self) -> str:
        return f"Params({self._values!r})"


def parse_set_options(items: Iterable[str]) -> dict[str, Any]:
    """Parse ``key=value`` strings (the CLI's ``--set``) into validated values."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ParameterError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        key = key.strip()
        spec = SPECS.get(key)
        if spec is None:
            raise ParameterError(f"unknown parameter {key!r} in --set {item!r}")
        out[key] = spec.validate(value)
    return out

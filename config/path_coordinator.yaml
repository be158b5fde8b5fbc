# Parameters of the path_coordinator node (ROS 2 params-file format).
# Usage: ros2 run pathcoord_ros path_coordinator --ros-args --params-file config/path_coordinator.yaml
# The key '/**/path_coordinator' matches the node in any namespace (-r __ns:=/robot1 too);
# a plain 'path_coordinator:' key would match only the node in the root namespace.
# Dotted names nest: 'mga.population' is mga: {population: ...}. Every value here is the
# default (the paper's wherever it gives one); doubles are written with a decimal point,
# since ROS refuses an integer for a double parameter. List: 'pathcoord params'.
/**/path_coordinator:
  ros__parameters:
    # Frame of obstacles, goals and the published tour (read-only in the node: fixed at start-up).
    frame_id: map
    # Configuration-space growth [m]: obstacles are grown so that they contain their Minkowski sum
    # with a ball of this radius. [0 .. 100]
    robot_radius: 0.0
    # Subscribe to 'obstacles' with transient-local (latched) durability; a volatile publisher then
    # does not match. Read-only in the node (fixed at start-up).
    obstacles_transient_local: true
    # Directory where the node saves, as a scene YAML file, every plan whose tour failed the
    # independent fcl check (a planner bug), for a regression test; '' = do not save.
    failure_dir: "~/.ros/pathcoord_failures"
    # Seconds past planning.time_budget after which the node stops an overrunning plan by force
    # (should a planning stage not check the deadline in time); 0 = never. [0 .. 1e+06]
    budget_grace: 0.5
    # Seconds after its arrival after which a start (or a rejected start) is forgotten: plans are
    # then made without a start until a new one arrives; 0 = never. [0 .. 1e+09]
    start_timeout: 0.0
    # Seconds a plan_tour / compute_tour request with a non-zero min_obstacles_stamp waits for an
    # obstacles message stamped at or after it (then STALE_OBSTACLES); the wait ends as soon as
    # such a message has been taken in. [0 .. 3600]
    obstacles_wait: 5.0
    # A compute_tour goal that arrives while a plan runs replaces it (the running plan ends
    # CANCELED) instead of being rejected at goal time (Nav2's preemption).
    preempt: false
    mga:
      # MGA population size (paper: 20). [2 .. 2000]
      population: 20
      # MGA maximum number of generations (paper: 10). [0 .. 100000]
      generations: 10
      # MGA one-point crossover probability (paper: 0.7). [0 .. 1]
      crossover_probability: 0.7
      # MGA per-bit mutation probability (paper: 0.02). [0 .. 1]
      mutation_probability: 0.02
      # Seed of the MGA's random generator (reproducible runs). [0 .. 2147483647]
      seed: 0
      # Number of best chromosomes copied unchanged into the next generation; >= 1 is the
      # modification that makes the MGA converge in probability to the global optimum. [0 .. 100]
      elitism: 1
      # D_fitness of fitness = D_fitness / D_RCA x 100 %; 0 means the straight-line distance between
      # the two goals (a lower bound, so fitness <= 100 %). [0 .. 1e+12]
      d_fitness: 0.0
      # Seed the first generation from a visibility-graph search over edge sample points (false: the
      # paper's plain random first generation).
      seed_from_vgraph: true
      # Keep as candidate edges only those that can lie on a path shorter than the best known
      # feasible one (the ellipsoid with the two goals as foci).
      prune_ellipsoid: true
      # Repair operators on the elite: swap an edge clamped at a vertex for its neighbours, drop
      # edges whose node is slack, add edges the path cuts.
      local_search: true
      # Probability of a 1-bit in a random first-generation chromosome. [0 .. 1]
      initial_density: 0.25
      # How a chromosome's edges are ordered: 'guide' (the paper's: along the guide path, the best
      # seed's) or 'best' (also by cheapest insertion of each edge's one-bend point between the two
      # goals, which no seed decides; the shorter collision-free order kept). [guide | best]
      decoding: best
    pairwise:
      # Edge selection per blocked pair: 'mga' (the paper's), or 'exhaustive' (all edge subsets up
      # to pairwise.exhaustive_max_edges; small scenes only). [mga | exhaustive]
      method: mga
      # Largest number of edges per path tried by the exhaustive search. [1 .. 6]
      exhaustive_max_edges: 3
      # Where a seed's compensated path cuts an obstacle, that obstacle's edge with the shortest
      # detour is inserted and the sequence compensated again, up to this many times (0: colliding
      # seeds are dropped). [0 .. 50]
      repair_rounds: 4
      # Certify every bent leg: a lower bound of its shortest path (lower_bound, gap_bound in the leg
      # records); costs as much as the leg again or more.
      certify: false
      # The certificate stops refining once the leg is within this fraction of its bound. [0 .. 1]
      certify_gap: 0.001
      # Most refinement rounds of a leg's certificate. [0 .. 100]
      certify_rounds: 8
      # With a robot radius: each bent leg found among the grown obstacles is tightened against
      # the TRUE rounded obstacles (exact segment-to-piece distance >= robot_radius), so that no
      # corner bevel of the growth keeps it farther than it needs (core/world/clearance.py).
      exact_clearance: true
    vgraph:
      # Interior sample points per obstacle edge in each leg's seeding visibility graph (the graph
      # covers only the edges inside the leg's ellipsoid). [0 .. 50]
      samples_per_edge: 7
      # Interior samples on an edge stay at least this fraction of the scene's diagonal apart (short
      # edges get fewer: the growth's bevel edges none); 0: every edge gets vgraph.samples_per_edge.
      # [0 .. 1]
      min_spacing: 0.005
      # Most obstacle nodes of the seeding graph: fewer samples per edge above this (its cost grows
      # with the square of the node count). [10 .. 1000000]
      max_nodes: 4000
      # Seed the MGA also with the best graph path through every node whose detour is within this
      # fraction of the best graph path (other homotopy classes). [0 .. 10]
      via_slack: 0.1
      # Most distinct via-node graph paths compensated as seeds. [1 .. 10000]
      via_paths: 48
      # No effect since every leg has its own seeding graph (link tests shared between the legs of
      # a scene); kept so that parameter files that set it stay valid. [0 .. 1000000]
      prepare_min_legs: 3
    rca:
      # RCA stops when no node moves more than this (relative to the scene size). [0 .. 1]
      tolerance: 1.0e-12
      # Maximum number of RCA compensation sweeps. [1 .. 10000000]
      max_iterations: 2000
      # Accelerate RCA with safeguarded Newton steps on the same objective (same limit, quadratic
      # instead of linear convergence).
      accelerate: true
    hopfield:
      # Hopfield row penalty A (paper: 50). [0 .. 1e+06]
      A: 50.0
      # Hopfield column penalty B (paper: 50). [0 .. 1e+06]
      B: 50.0
      # Hopfield global count penalty C (paper: 20). [0 .. 1e+06]
      C: 20.0
      # Hopfield tour length weight D (paper: 50). [0 .. 1e+06]
      D: 50.0
      # Hopfield gain u0 of V = (1 + tanh(u/u0))/2 (paper: 0.02). [1e-09 .. 1000]
      u0: 0.02
      # Hopfield 'n' of the C term (paper: 15). [0 .. 1e+06]
      n: 15.0
      # Hopfield time constant tau (paper: 1). [1e-09 .. 1e+06]
      tau: 1.0
      # Hopfield Euler integration step. [1e-12 .. 1]
      dt: 1.0e-05
      # Maximum Hopfield integration steps per run. [1 .. 10000000]
      steps: 1000
      # Hopfield runs in one batch (different initial states). [1 .. 1000]
      restarts: 8
      # Seed of the Hopfield initial noise. [0 .. 2147483647]
      seed: 0
    tsp:
      # TSP strategy: 'hopfield' (the paper's), 'held_karp' (exact, n <= 13), 'nearest' (nearest
      # neighbour). [hopfield | held_karp | nearest]
      solver: hopfield
      # Local search after decoding: 'none', '2opt', 'oropt' (2-opt + Or-opt), 'or3' (2-opt + Or-opt
      # + double-bridge kicks, iterated), 'lk' ('or3' with a Lin-Kernighan move).
      # [none | 2opt | oropt | or3 | lk]
      polish: lk
      # Solve tours with at most this many nodes exactly (Held-Karp) instead; 0 = never. [0 .. 13]
      exact_below: 0
      # Run the Hopfield network (m^2 neurons, m^3 work per step) only up to this many tour nodes;
      # above, the first tour is the greedy-edge one (the answer's tsp stages say so). [0 .. 5000]
      hopfield_max_goals: 400
      # Most seconds the Hopfield network may run; its state is then decoded as it is. [0 .. 1e+06]
      hopfield_max_time: 1.0
      # Neighbour-list length of the polish: moves try the k nearest nodes of a node. [2 .. 200]
      neighbours: 10
      # Double-bridge kicks of the 'or3' iterated local search; 0 = by the tour's size. [0 .. 1e+07]
      kicks: 0
      # Replanning: start the tour search from the previous plan's tour (new goals inserted where
      # cheapest) and polish it, instead of a fresh Hopfield search; false: always from scratch.
      warm_start: true
    tour:
      # Open tour: no return leg. The TSP optimises the open path, from the start when there is
      # one, else between two free end goals; tour, order and leg lengths end at the last goal.
      open: false
    planning:
      # Wall-clock budget of one plan [s]; 0 = unlimited. [0 .. 1e+06]
      time_budget: 60.0
      # Most goals one plan accepts; a longer goal list is refused at once (an input error naming
      # the count) instead of running out of memory. [1 .. 1000000]
      max_goals: 3000
      # Check every final path with python-fcl against the original (un-grown) obstacles.
      verify: true
      # Which legs to plan: 'lazy' (lower bounds for every pair, exact legs only where the tour
      # search needs them) or 'all' (every pair). [lazy, all]
      pairs: "lazy"
      # Lazy search: the blocked legs to each goal's this many nearest goals (under the lower
      # bound) are planned in the first round. [0 .. 1000]
      lazy_candidates: 5
      # Processes (or Ray actors) that plan legs in parallel; 0 = the machine's cores, 1 = in this
      # process. The answer does not depend on it. [0 .. 4096]
      workers: 0
      # Where legs are planned: 'local' (this machine) or 'ray' (a Ray cluster; needs the optional
      # package ray, requirements-ray.txt). [local, ray]
      executor: "local"
      # Ray cluster to join with planning.executor ray ('auto', 'ray://head:10001', ...); '' = start a
      # local Ray instance (or reuse this process's).
      ray_address: ""
    mesh:
      # How a mesh obstacle becomes convex pieces: 'auto' (connected components; convex ones
      # exactly, non-convex solids decomposed by CoACD, flat polygons as thin walls), 'components'
      # (components only, non-convex ones as their hulls), 'hull' (the convex hull of the whole
      # mesh). [auto | components | hull]
      decomposition: auto
      # Wall-clock budget of decomposing one mesh obstacle [s] (its own, apart from
      # planning.time_budget: it runs once per mesh, then the cache answers); past it the obstacle
      # is refused with an error naming it; 0 = unlimited. [0 .. 1e+06]
      decomposition_budget: 300.0
      # Directory of the on-disk cache of mesh pieces (keyed by the mesh's content and the
      # settings); empty: the user's cache directory (~/.cache/pathcoord_ros/meshes).
      cache_dir: ""

"""The pure planning core of the Path Coordinator: knows nothing of ROS.

Its rooms follow the data, lower rooms never import higher ones:

- :mod:`.base`: what every room uses (errors, the parameter table and the typed configs
  built from it, the termination condition, progress events);
- :mod:`.world`: the obstacles in configuration space (convex shapes grown by the robot's
  radius, the stacked world and its exact segment tests, seams, meshes, scene files);
- :mod:`.legs`: the obstacle-avoidance strategy, one leg at a time (visibility graph, the
  Recursive Compensation Algorithm, the modified Genetic Algorithm, one leg's pipeline, the
  leg cache, executors);
- :mod:`.tour`: the TSP strategy over leg lengths (Hopfield-Tank network, decoding and
  polish, the compiled local search, the tour);
- :mod:`.coordinator`: the Path Coordinator on top: the plan as named stages, the lazy tour
  search between legs and tour, the independent verification, kernel loading.
"""

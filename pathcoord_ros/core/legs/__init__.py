"""Legs: the paper's obstacle-avoidance strategy, the shortest path between two points.

A leg is straight when its ends see each other; otherwise it bends over obstacle edges,
selected by the modified Genetic Algorithm (:mod:`.mga`) and placed by the Recursive
Compensation Algorithm (:mod:`.rca`), seeded from a visibility graph (:mod:`.vgraph`).
:mod:`.avoidance` is that pipeline for a batch of pairs, :mod:`.leg` the one-leg function
over a scene prepared once; :mod:`.cache` and :mod:`.executor` are layers around it.
"""

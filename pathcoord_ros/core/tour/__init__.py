"""The tour: the paper's TSP strategy over the leg lengths (Hopfield-Tank network, repaired
and polished by a compiled local search) and the tour expanded into its legs' paths."""

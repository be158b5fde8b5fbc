"""The world: obstacles in configuration space (the paper's grown polyhedra) and scene files."""

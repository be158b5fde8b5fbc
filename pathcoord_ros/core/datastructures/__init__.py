"""Data structures the rooms share, compiled where they are hot (like OMPL's datastructures)."""

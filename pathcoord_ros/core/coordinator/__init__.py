"""The Path Coordinator: the plan (prepare, legs, closure, tour, verify, answer) on top of
the world, the legs and the tour; the lazy tour search that alternates legs and tours."""

# A table (top on four legs): goals under it, above it and beside it.
frame_id: map
robot_radius: 0.0
obstacles:
- name: table
  mesh: meshes/table.stl
goals:
- [1.0, 0.5, 0.4]
- [1.0, 0.5, 1.5]
- [3.0, 0.5, 0.5]
- [1.0, -1.0, 0.2]

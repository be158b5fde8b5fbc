# A shelving unit with two open bays (one STL of six touching boxes); a goal in each bay.
frame_id: map
robot_radius: 0.0
obstacles:
- name: shelf
  mesh: meshes/shelf.stl
goals:
- [1.0, 0.6, 0.5]
- [1.0, 0.6, 1.5]
- [1.0, 2.5, 1.0]
- [-1.0, 0.5, 1.0]
- [2.8, 1.5, 2.3]

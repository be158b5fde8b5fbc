# An L-shaped wall (one closed surface): goals inside the corner and around it.
frame_id: map
robot_radius: 0.0
obstacles:
- name: lwall
  mesh: meshes/lwall.stl
goals:
- [1.5, 1.5, 1.0]
- [-1.0, -1.0, 1.0]
- [4.0, 1.0, 0.5]
- [1.0, 4.0, 1.5]

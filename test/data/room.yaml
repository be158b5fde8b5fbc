# A surface mesh (COLLADA): a room of single-quad walls (zero thickness) with a door gap
# in the south wall (x in [1.5, 2.5], up to z = 2), a floor and a table top. The straight
# line from goal 0 (outside) to goal 1 (inside) hits the wall left of the door: the leg
# bends around the door jamb.
frame_id: map
robot_radius: 0.1
obstacles:
- name: room
  mesh: meshes/room.dae
goals:
- [0.3, -2.0, 1.0]
- [3.0, 3.0, 1.2]
- [1.0, 3.0, 0.5]

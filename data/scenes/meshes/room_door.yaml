# A room 4 x 4 x 2.5 m of zero-thickness walls, floor and ceiling; its south wall (y = 0)
# is ONE U-shaped polygon (a door x 1.5-2.5, z 0-2) triangulated as a whole. Goal 0 is
# outside: every leg to it goes through the door.
frame_id: map
robot_radius: 0.0
obstacles:
- {name: room, mesh: room_door.obj}
goals:
- [1.0, -1.5, 1.0]
- [3.0, 3.0, 1.2]
- [0.5, 2.0, 0.5]

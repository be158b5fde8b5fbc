# The room of room_door.yaml with a window instead of the door: the south wall is ONE
# polygon with a hole (x 1.5-2.5, z 1-2). Goal 0 is outside: every leg to it goes
# through the window.
frame_id: map
robot_radius: 0.0
obstacles:
- {name: room, mesh: room_window.obj}
goals:
- [0.2, -1.0, 1.0]
- [3.5, 3.0, 1.5]
- [0.5, 2.0, 0.5]

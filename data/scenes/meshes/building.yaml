# One building floor (bench/meshes.py, test/meshgen.py building_floor): 30 x 16 x 3 m,
# six rooms south and six north of a corridor, doors 1.0 x 2.1 m to the corridor and
# between some rooms; zero-thickness walls, a floor and a ceiling, as a soup of single
# triangles (no shared vertices). A robot of radius 0.4 m passes the doors with 0.1 m
# to spare.
frame_id: map
robot_radius: 0.4
obstacles:
- {name: building, mesh: building.obj}
goals:
- [2.5, 3.5, 1.0]
- [13.0, 5.0, 1.0]
- [23.0, 3.0, 1.0]
- [28.0, 5.5, 1.2]
- [4.0, 8.0, 1.0]
- [15.0, 8.2, 1.8]
- [2.0, 13.0, 1.2]
- [12.5, 11.0, 1.5]
- [18.0, 13.5, 1.0]
- [27.5, 14.0, 1.0]

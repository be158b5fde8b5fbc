# Demo scene for `pathcoord_demo` and scripts/demo.sh: a small warehouse aisle.
# Format: shared/INTERFACE.md "Scene files". Lengths in metres, frame 'map'.
# A drone (or any free-flying robot) starts at the dock, visits 7 pick/inspection
# points between three shelf rows, a pallet stack and a rock-like pile, and returns.
frame_id: map
robot_radius: 0.0
obstacles:
  - name: shelf_west
    box: {min: [2.0, 1.0, 0.0], max: [3.0, 7.0, 3.0]}
  - name: shelf_middle
    box: {min: [5.0, 2.0, 0.0], max: [6.0, 9.0, 3.5]}
  - name: shelf_east
    box: {min: [8.0, 1.0, 0.0], max: [9.0, 7.0, 3.0]}
  - name: pallets
    box: {min: [10.2, 7.5, 0.0], max: [11.8, 9.2, 1.6]}
  - name: rock_pile
    vertices:
      - [3.6, 8.0, 0.0]
      - [4.6, 7.8, 0.0]
      - [4.3, 9.2, 0.0]
      - [3.4, 9.0, 0.1]
      - [4.0, 8.5, 1.4]
goals:
  - [1.5, 4.0, 1.5]    # west face of the west shelf
  - [4.0, 4.5, 2.0]    # aisle between west and middle shelves
  - [7.0, 3.0, 1.0]    # aisle between middle and east shelves
  - [9.8, 4.0, 2.5]    # east face of the east shelf
  - [11.0, 8.4, 2.4]   # above the pallet stack
  - [7.0, 9.5, 3.0]    # north end of the middle aisle
  - [4.0, 8.4, 2.2]    # above the rock pile
start: [0.5, 0.5, 1.0]  # the dock

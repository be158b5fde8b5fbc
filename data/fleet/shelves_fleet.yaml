# The shelves scene shared by three robots (a fleet scene: robots and tour objective).
frame_id: map
obstacles:
- name: shelf_00
  box:
    min: [0.0, 0.0, 0.0]
    max: [1.2, 4.0, 3.0]
- name: shelf_01
  box:
    min: [0.0, 5.0, 0.0]
    max: [1.2, 9.0, 3.0]
- name: shelf_10
  box:
    min: [4.0, 0.0, 0.0]
    max: [5.2, 4.0, 3.0]
- name: shelf_11
  box:
    min: [4.0, 5.0, 0.0]
    max: [5.2, 9.0, 3.0]
- name: shelf_20
  box:
    min: [8.0, 0.0, 0.0]
    max: [9.2, 4.0, 3.0]
- name: shelf_21
  box:
    min: [8.0, 5.0, 0.0]
    max: [9.2, 9.0, 3.0]
goals:
- [7.5304, 0.0065, 2.0317]
- [5.8791, -0.3482, 1.5404]
- [2.7149, 0.6522, 2.9123]
- [3.3636, 9.7662, 2.188]
- [5.9581, 6.018, 2.4646]
- [3.6287, 0.0637, 3.397]
- [1.4725, 6.3894, 1.2613]
- [8.7184, 9.3944, 3.1925]
- [5.5518, 0.6001, 0.9159]
- [9.6709, 5.0756, 0.8778]
- [3.3273, 3.5205, 1.0664]
- [-0.5623, 8.6384, 1.7967]
robots:
- name: r1
  start: [-1.0, -1.0, 0.5]
- name: r2
  start: [10.5, 10.0, 0.5]
- name: r3
  start: [-1.0, 10.0, 0.5]
tour: {objective: makespan, return_to_start: true}

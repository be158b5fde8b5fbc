# An arch (two legs and a lintel, one STL of three touching boxes): a goal beneath it,
# goals in front, behind and above. test/test_meshes.py compares every leg with the
# same scene built from the exact boxes (test/meshgen.py ARCH_PARTS).
frame_id: map
robot_radius: 0.0
obstacles:
- name: arch
  mesh: meshes/arch.stl
goals:
- [0.0, -3.0, 1.0]
- [0.0, 0.0, 1.0]
- [0.0, 3.0, 1.2]
- [0.3, 0.0, 3.5]
- [-3.0, 0.2, 1.0]

# The rack of rack.yaml tessellated finely: rack_200k.stl is rack.stl subdivided five
# times (215 040 triangles, the same solid). The file is not tracked: `python
# test/meshgen.py` (or test/meshgen.py ensure_big_meshes) writes it.
frame_id: map
obstacles:
- {name: rack, mesh: rack_200k.stl}
goals:
- [1.0, 0.5, 0.4]
- [3.0, 0.55, 1.2]
- [5.0, 0.45, 2.0]
- [1.0, 0.6, 2.0]
- [3.0, -2.0, 1.0]
- [-1.5, 0.6, 1.5]
- [7.5, 1.0, 0.5]
- [3.0, 3.0, 2.0]
- [3.0, 0.6, 3.2]

# A scanned boulder (test/meshgen.py noisy_scan): 5114 noisy triangles, an ellipsoid of
# semi-axes 2.0 x 1.4 x 1.0 m standing on z = 0, with bumps, noise and 6 holes where the
# scanner saw nothing. Goals around it: the legs bend over or around it.
frame_id: map
robot_radius: 0.1
obstacles:
- {name: boulder, mesh: scan.ply}
goals:
- [-3.0, 0.0, 1.0]
- [3.0, 0.3, 1.2]
- [0.0, -2.5, 0.8]
- [0.5, 2.5, 1.5]
